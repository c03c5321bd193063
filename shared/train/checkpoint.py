"""Training checkpoints: safetensors + JSON only, written atomically, the last K kept.

Layout of a run folder::

    runs/<name>/checkpoints/
        step-000500/
            model.safetensors        network weights (what inference loads)
            model.json               the model config that rebuilds the network, plus metadata
            optimizer.safetensors    optimizer tensors, keys "state.<param index>.<name>"
            train_state.json         step, optimizer param groups, scheduler, RNG states, train config
        step-001000/ ...
        LATEST                       name of the newest complete checkpoint directory

A checkpoint directory is written under a temporary name and renamed into place only once
every file is on disk (fsync'd), then ``LATEST`` is replaced atomically. A kill -9 at any
moment therefore leaves a complete checkpoint that ``LATEST`` points at: re-saving a step that
exists (a resumed run) points ``LATEST`` at the new copy, then at the old one moved aside, while
the new one is renamed into place (``LATEST`` may name such a hidden ``.step-*`` folder for that
moment). A failed write (disk full) removes its temporary folder and raises ``OSError``; the
previous checkpoint stays. Step folders are ordered by their parsed step number, never by name
(``step-1000000`` is newer than ``step-999000``). Nothing is ever unpickled: tensors come from
safetensors, everything else from JSON.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from fsnet.shared.files import fsync_dir, temp_path, write_atomic
from fsnet.shared.model.checkpoint import MODEL_JSON, MODEL_WEIGHTS  # a checkpoint holds a model folder

CHECKPOINTS_DIR = "checkpoints"
LATEST = "LATEST"
OPTIMIZER_WEIGHTS = "optimizer.safetensors"
TRAIN_STATE = "train_state.json"


class CheckpointError(ValueError):
    """A checkpoint that is missing, incomplete, or does not match what is asked of it."""


_STEP_DIR = re.compile(r"step-([0-9]+)")


def step_dir_name(step: int) -> str:
    return f"step-{step:06d}"


def checkpoint_step(path: Path) -> int | None:
    """The step a ``step-N`` folder name stands for, or None for any other name."""
    match = _STEP_DIR.fullmatch(Path(path).name)
    return int(match.group(1)) if match else None


def recorded_step(checkpoint: Path | None) -> int:
    """The step a checkpoint folder's ``train_state.json`` records; 0 for no checkpoint (a new run)."""
    if checkpoint is None:
        return 0
    return _state_step(json.loads((Path(checkpoint) / TRAIN_STATE).read_text()))


def _state_step(train_state: dict[str, Any]) -> int:
    return int(train_state["step"])  # save_checkpoint writes it there


def step_dirs(run_dir: Path) -> list[Path]:
    """A run's ``step-N`` folders (complete or not), oldest step first."""
    root = Path(run_dir) / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    steps = [(step, p) for p in root.iterdir() if (step := checkpoint_step(p)) is not None and p.is_dir()]
    return [p for _, p in sorted(steps)]


def _write_json(path: Path, obj: Any) -> None:
    with open(path, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())


def _save_tensors(path: Path, tensors: dict[str, torch.Tensor]) -> None:
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(path))
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


def optimizer_to_flat(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split an optimizer state dict into tensors (for safetensors) and JSON-able rest."""
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for index, entries in state["state"].items():
        for name, value in entries.items():
            if torch.is_tensor(value):
                tensors[f"state.{index}.{name}"] = value
            else:
                scalars.setdefault(str(index), {})[name] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def optimizer_from_flat(tensors: dict[str, torch.Tensor], rest: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`optimizer_to_flat`: a state dict for ``optimizer.load_state_dict``."""
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        _, index, name = key.split(".", 2)
        state.setdefault(int(index), {})[name] = value
    for index, entries in rest.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(entries)
    return {"state": state, "param_groups": rest["param_groups"]}


def rng_state(generators: dict[str, np.random.Generator | torch.Generator]) -> dict[str, Any]:
    """Global torch RNG states plus the named generators' states, all as JSON-able values."""
    out: dict[str, Any] = {"torch_cpu": torch.get_rng_state().tolist()}
    if torch.cuda.is_available():
        out["torch_cuda"] = [s.tolist() for s in torch.cuda.get_rng_state_all()]
    for name, gen in generators.items():
        if isinstance(gen, np.random.Generator):
            out[f"numpy.{name}"] = gen.bit_generator.state
        else:
            out[f"torch.{name}"] = gen.get_state().tolist()
    return out


def set_rng_state(state: dict[str, Any], generators: dict[str, np.random.Generator | torch.Generator]) -> None:
    """Restore what :func:`rng_state` saved, into the global torch RNGs and the named generators."""
    torch.set_rng_state(torch.tensor(state["torch_cpu"], dtype=torch.uint8))
    if "torch_cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([torch.tensor(s, dtype=torch.uint8) for s in state["torch_cuda"]])
    for name, gen in generators.items():
        if isinstance(gen, np.random.Generator):
            gen.bit_generator.state = state[f"numpy.{name}"]
        else:
            gen.set_state(torch.tensor(state[f"torch.{name}"], dtype=torch.uint8))


@dataclass(frozen=True)
class SavedCheckpoint:
    path: Path
    step: int
    sha256: str
    nbytes: int


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_checkpoint(run_dir: Path, step: int, model_state: dict[str, torch.Tensor], model_json: dict[str, Any],
                    optimizer: torch.optim.Optimizer | None, train_state: dict[str, Any], keep_last: int = 3
                    ) -> SavedCheckpoint:
    """Write ``step-XXXXXX`` atomically under ``run_dir/checkpoints``, point LATEST at it, prune old ones.

    Raises:
        OSError: the write failed (disk full, permissions); its temporary folder is gone and the
            previous checkpoint is still the one LATEST points at.
    """
    root = Path(run_dir) / CHECKPOINTS_DIR
    root.mkdir(parents=True, exist_ok=True)
    final = root / step_dir_name(step)
    # A fresh name every time: a restarted process (pid 1 again in a container) never reuses a
    # temporary folder that LATEST may still point at.
    tmp = temp_path(final)
    try:
        tmp.mkdir()
        _write_files(tmp, step, model_state, model_json, optimizer, train_state)
        _move_into_place(root, tmp, final)
    except OSError:
        if _latest_name(root) != tmp.name:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    _prune(root, keep_last)
    weights = final / MODEL_WEIGHTS
    return SavedCheckpoint(path=final, step=step, sha256=file_sha256(weights), nbytes=weights.stat().st_size)


def _write_files(folder: Path, step: int, model_state: dict[str, torch.Tensor], model_json: dict[str, Any],
                 optimizer: torch.optim.Optimizer | None, train_state: dict[str, Any]) -> None:
    _save_tensors(folder / MODEL_WEIGHTS, model_state)
    _write_json(folder / MODEL_JSON, model_json)
    state = dict(train_state, step=step)
    if optimizer is not None:
        opt_tensors, opt_rest = optimizer_to_flat(optimizer)
        _save_tensors(folder / OPTIMIZER_WEIGHTS, opt_tensors)
        state["optimizer"] = opt_rest
    _write_json(folder / TRAIN_STATE, state)
    fsync_dir(folder)


def _move_into_place(root: Path, tmp: Path, final: Path) -> None:
    """Rename the complete ``tmp`` to ``final`` so that LATEST names a complete folder at every moment."""
    if final.exists():  # re-saving the same step (a resumed run): swap it whole
        aside = root / tmp.name.replace(".tmp-", ".old-", 1)
        _point_latest(root, tmp.name)
        os.replace(final, aside)
        _point_latest(root, aside.name)
        os.replace(tmp, final)
        _point_latest(root, final.name)
        shutil.rmtree(aside, ignore_errors=True)
    else:
        os.replace(tmp, final)
        _point_latest(root, final.name)


def _point_latest(root: Path, name: str) -> None:
    write_atomic(root / LATEST, name + "\n")


def _latest_name(root: Path) -> str | None:
    try:
        return (root / LATEST).read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None


def _prune(root: Path, keep_last: int) -> None:
    latest = _latest_name(root)
    dirs = step_dirs(root.parent)
    for old in dirs[:-keep_last] if keep_last > 0 else []:
        if old.name != latest:
            shutil.rmtree(old, ignore_errors=True)
    for stale in [*root.glob(".step-*.tmp-*"), *root.glob(".step-*.old-*")]:  # left by a killed process
        if stale.name != latest:
            shutil.rmtree(stale, ignore_errors=True)
    for stale_pointer in root.glob(f".{LATEST}.tmp-*"):  # a LATEST write cut short by a kill
        stale_pointer.unlink(missing_ok=True)


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run: the one LATEST names, else the highest complete step."""
    root = Path(run_dir) / CHECKPOINTS_DIR
    name = _latest_name(root)
    if name and name == Path(name).name:  # a folder of this run, never a path elsewhere
        candidate = root / name
        if is_complete(candidate):
            return candidate
    return next((p for p in reversed(step_dirs(run_dir)) if is_complete(p)), None)


def is_complete(path: Path) -> bool:
    return (path / MODEL_WEIGHTS).is_file() and (path / MODEL_JSON).is_file() and (path / TRAIN_STATE).is_file()


@dataclass
class LoadedCheckpoint:
    path: Path
    model_state: dict[str, torch.Tensor]
    model_json: dict[str, Any]
    train_state: dict[str, Any]
    optimizer_state: dict[str, Any] | None

    @property
    def step(self) -> int:
        """The step the checkpoint's train state records (what :func:`recorded_step` reads from a folder)."""
        return _state_step(self.train_state)


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu", weights_only: bool = False
                    ) -> LoadedCheckpoint:
    """Read a checkpoint directory (safetensors + JSON, no pickle).

    ``weights_only`` also accepts a model directory without training state (a shipped model,
    ``model.safetensors`` + ``model.json``) and a run folder (its newest checkpoint).
    """
    path = Path(path)
    if weights_only and (path / CHECKPOINTS_DIR).is_dir():
        path = latest_checkpoint(path) or path
    has_model = (path / MODEL_WEIGHTS).is_file() and (path / MODEL_JSON).is_file()
    if not (is_complete(path) or (weights_only and has_model)):
        raise CheckpointError(f"{path} is not a complete checkpoint (needs {MODEL_WEIGHTS}, {MODEL_JSON}"
                              f"{'' if weights_only else ', ' + TRAIN_STATE})")
    device = str(map_location)
    model_state = load_file(str(path / MODEL_WEIGHTS), device=device)
    model_json = json.loads((path / MODEL_JSON).read_text())
    state_file = path / TRAIN_STATE
    train_state = json.loads(state_file.read_text()) if state_file.is_file() else {}
    optimizer_state = None
    if (path / OPTIMIZER_WEIGHTS).is_file() and "optimizer" in train_state:
        optimizer_state = optimizer_from_flat(load_file(str(path / OPTIMIZER_WEIGHTS), device=device),
                                              train_state["optimizer"])
    return LoadedCheckpoint(path, model_state, model_json, train_state, optimizer_state)
