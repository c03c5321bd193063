"""How wrong the box relabelling is: ``box_labels`` against the rendered instance mask, per category.

Every training sample of a BOP folder is drawn as training draws it (jittered box, crop, sampled points);
each sampled point is labelled by the ground-truth box plus the margin (what training uses) and by the
instance mask at its pixel (exact, where the frame has one). Figures are in % of the sampled points:
``box_only`` (object by the box, background by the mask: support plane under the bottom face, table inside
the footprint, the hole of a mug handle, a touching object) and ``mask_only`` (the reverse: depth noise
beyond the margin), per category and over all samples.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from fsnet.shared.bop.reader import read_bop_frames
from fsnet.shared.data.relabel import box_labels, mask_labels
from fsnet.shared.data.samples import SampleConfig, samples_from_frame


def run_labels_bench(data: Path, max_frames: int | None = None, seed: int = 0) -> dict[str, float]:
    config = SampleConfig()
    rng = np.random.default_rng(seed)
    counts: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(3))  # points, box only, mask only
    for index, frame in enumerate(read_bop_frames(data)):
        if max_frames is not None and index >= max_frames:
            break
        for sample in samples_from_frame(frame, config, rng):
            box = box_labels(sample.points_cam_m, sample.rotation, sample.translation_m, sample.size_m,
                             config.relabel_margin_m)
            mask = mask_labels(frame.mask, sample.pixels_vu, sample.instance_id)
            counts[sample.category] += (len(box), np.sum((box == 1) & (mask == 0)), np.sum((box == 0) & (mask == 1)))
    if not counts:
        raise ValueError(f"no training sample in {data}")
    figures: dict[str, float] = {}
    for category, (points, box_only, mask_only) in sorted(counts.items()):
        figures[f"box_only_pct_{category}"] = 100.0 * box_only / points
        figures[f"mask_only_pct_{category}"] = 100.0 * mask_only / points
    total = sum(counts.values())
    figures["box_only_pct"] = 100.0 * total[1] / total[0]
    figures["mask_only_pct"] = 100.0 * total[2] / total[0]
    figures["points"] = float(total[0])
    return figures
