"""BOP datasets: the writer of rendered scenes and a reader of any BOP dataset as Frame messages.

Layout and units: shared/bop/layout.py and docs/rendering.md.
"""

from fsnet.shared.bop.reader import BopReader, ObjectMapping, bop_readers, load_category_map, read_bop_frames

__all__ = ["BopReader", "ObjectMapping", "bop_readers", "load_category_map", "read_bop_frames"]
