"""The frames of several BOP folders as one random-access sequence, read from disk on access.

Frame ``i`` is frame ``i - starts[k]`` of the k-th reader, readers in folder order and, inside a
folder, in split-name order (:func:`fsnet.shared.bop.reader.bop_readers`). Nothing but the readers'
image indexes is held, so a sequence of 300 000 frames costs a few megabytes, and it is cheap to
copy into DataLoader worker processes. ``len`` and ``[i]`` make it a map-style dataset that
``torch.utils.data.DataLoader`` reads as it is.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from fsnet.shared.bop.reader import BopReader, ObjectMapping, bop_readers
from fsnet.shared.messages.frame import Frame


class BopFrames:
    """Every frame of ``folders`` (datasets or split folders), read one at a time.

    Args:
        folders: BOP dataset folders, or split folders inside them.
        category_map: obj_id -> :class:`ObjectMapping` for public datasets without our sidecar.
        colour: False reads no colour image (see :class:`BopReader`).
    """

    def __init__(self, folders: Sequence[Path], category_map: Mapping[int, ObjectMapping] | None = None,
                 colour: bool = True):
        if not folders:
            raise ValueError("BopFrames needs at least one BOP dataset folder")
        self.folders = tuple(Path(f) for f in folders)
        self._readers: list[BopReader] = [r for folder in self.folders
                                          for r in bop_readers(folder, None, category_map, colour)]
        self._starts = np.cumsum([0] + [len(r) for r in self._readers])

    def __len__(self) -> int:
        return int(self._starts[-1])

    def __getitem__(self, index: int) -> Frame:
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} of {len(self)}")
        reader = int(np.searchsorted(self._starts, index, side="right")) - 1
        return self._readers[reader][int(index - self._starts[reader])]

    @property
    def splits(self) -> list[str]:
        """The split folder name of each reader, in frame order (a name may repeat across folders)."""
        return [r.split for r in self._readers]

    def image_key(self, index: int) -> tuple[str, int, int]:
        """``(split, scene_id, im_id)`` of frame ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} of {len(self)}")
        reader = int(np.searchsorted(self._starts, index, side="right")) - 1
        return (self._readers[reader].split, *self._readers[reader].image_key(int(index - self._starts[reader])))

    def __iter__(self) -> Iterator[Frame]:
        for index in range(len(self)):
            yield self[index]


__all__ = ["BopFrames"]
