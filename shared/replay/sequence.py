"""A BOP dataset folder as the frame sequence a camera would send: one split or some of its scenes, in order.

The folder is one that ``fsnet dataset`` or ``fsnet convert nocs`` wrote (the fsnet sidecar names each
object's category) or a public BOP dataset read with a category map, or a split folder inside either.
Frames come in (split, scene, image) order, the order of :func:`fsnet.shared.bop.reader.bop_readers` (a
REAL275 scene is one recorded sequence, its images numbered in time order), or the given scenes' in the
order given. Each is read from disk when asked for, so a sequence of any length costs its readers' indexes.

Labels are the dataset's (annotations and the instance mask) or none: a frame without them is a camera's
(no objects, mask 0), which ``fsnet serve --subscribe`` hands to its detector (shared/inference/stream.py).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fsnet.shared.bop.reader import BopReader, ObjectMapping, bop_readers
from fsnet.shared.messages import Frame, make_frame

#: What a frame's files can raise when one is missing or malformed (a JSON entry missing or of the wrong type
#: included): the frame is unreadable, the replay goes on.
_READ_ERRORS = (OSError, ValueError, KeyError, IndexError, TypeError)


class FrameReadError(ValueError):
    """A frame of the sequence cannot be read; the message names the frame, its folder and the problem."""


class ReplaySequence:
    """The frames of ``folder`` to replay.

    Args:
        folder: a BOP dataset folder, or one split folder inside it.
        scenes: scene ids to replay, in this order (a scene given twice is replayed once); empty: every
            scene. Scene ids are per split, so a folder of several splits needs its split folder.
        labels: keep the dataset's annotations and instance mask; False: frames as a camera's, without.
        category_map: obj_id -> :class:`ObjectMapping`, for a public dataset without the fsnet sidecar.

    Raises:
        FileNotFoundError, ValueError: naming ``folder`` when it is missing, not a BOP dataset, lacks the sidecar
            without a category map, lacks a scene of ``scenes``, or its first frame cannot be read.
    """

    def __init__(self, folder: Path, scenes: Sequence[int] = (), labels: bool = True,
                 category_map: Mapping[int, ObjectMapping] | None = None):
        self.folder = Path(folder)
        self.labels = labels
        readers = bop_readers(self.folder, category_map=category_map)
        if scenes:
            if len(readers) > 1:
                splits = [r.split for r in readers]
                raise ValueError(f"{self.folder} holds the splits {', '.join(splits)}, and scene ids are per split: "
                                 f"give one split folder (e.g. {self.folder / splits[0]}) to pick scenes")
            reader = readers[0]
            frames = reader.scene_frames()
            missing = [s for s in scenes if s not in frames]
            if missing:
                raise ValueError(f"{reader.root / reader.split} has no scene {', '.join(map(str, missing))} "
                                 f"(it holds {_scene_list(list(frames))})")
            self._parts = [(reader, frames[s]) for s in dict.fromkeys(scenes)]
        else:
            self._parts = [(r, range(len(r))) for r in readers]
        self._starts = np.cumsum([0] + [len(frames) for _, frames in self._parts])
        if len(self) == 0:
            raise ValueError(f"{self.folder}: the scenes picked hold no image")
        try:
            self[0]
        except FrameReadError as e:
            raise ValueError(f"{self.folder}: the first frame cannot be read: {e}") from None

    def __len__(self) -> int:
        return int(self._starts[-1])

    def _locate(self, index: int) -> tuple[BopReader, int]:
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} of a {len(self)}-frame replay")
        part = int(np.searchsorted(self._starts, index, side="right")) - 1
        reader, frames = self._parts[part]
        return reader, frames[index - int(self._starts[part])]

    def describe(self, index: int) -> str:
        """Frame ``index`` in words: its image id and scene folder."""
        reader, i = self._locate(index)
        scene, im_id = reader.locate(i)
        return f"image {im_id} of scene {scene}"

    def __getitem__(self, index: int) -> Frame:
        """Frame ``index`` as the dataset holds it (``source_id``, ``seq`` and ``stamp_ns`` are the reader's),
        its labels stripped unless ``labels``.

        Raises:
            FrameReadError: naming the frame, when a file of it is missing or malformed.
        """
        reader, i = self._locate(index)
        try:
            frame = reader[i]
        except _READ_ERRORS as e:
            detail = f"its scene's JSON files lack the entry {e}" if isinstance(e, KeyError) else str(e)
            raise FrameReadError(f"{self.describe(index)}: {detail}") from None
        if self.labels:
            return frame
        return make_frame(frame.meta.model_copy(update={"objects": []}), frame.rgb, frame.depth,
                          np.zeros(frame.mask.shape, np.uint8))


def _scene_list(ids: list[int], shown: int = 8) -> str:
    more = f", ... ({len(ids)} scenes)" if len(ids) > shown else ""
    return ("scene " if len(ids) == 1 else "scenes ") + ", ".join(map(str, ids[:shown])) + more


__all__ = ["FrameReadError", "ReplaySequence"]
