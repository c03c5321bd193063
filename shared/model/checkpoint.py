"""Model checkpoints: safetensors weights plus a JSON description; nothing is ever unpickled.

A model checkpoint is a directory with ``model.safetensors`` (the state dict) and ``model.json``
(the :class:`FSNetConfig` that rebuilds the network, the preset, the rotation representation's
parameters, the category list and mean sizes, the code version, and free-form metadata such as the
training step). These are the same two files, under the same names, that the trainer's checkpoint
directories hold (shared/train/checkpoint.py), so :func:`load_model` reads those directly.

Loading checks the format and the config (types and bounds, shared/model/config.py), refuses a
checkpoint of another preset than the one asked for with a message that says which one it is, and
then compares the weights with the network the config describes *before building it*: the
network's tensors (names, shapes, dtypes) are known from a build on the ``meta`` device, which
allocates nothing, so a config that describes a network over :data:`MAX_WEIGHTS_BYTES`, or weights
that are not exactly its tensors, are refused naming the first tensor that differs, whatever the
config asks for. From a file, the weights' safetensors header is compared before any tensor is read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save
from torch.overrides import TorchFunctionMode

import fsnet.shared
from fsnet.shared.files import write_atomic
from fsnet.shared.messages.model import MAX_WEIGHTS_BYTES  # one limit for the weights a model may have, everywhere
from fsnet.shared.model.config import FSNetConfig
from fsnet.shared.model.fsnet import FSNet
from fsnet.shared.model.gcn3d import Impl

MODEL_WEIGHTS = "model.safetensors"
MODEL_JSON = "model.json"
FORMAT = "fsnet-model"
FORMAT_VERSION = 1


#: A tensor as the weights file describes it: shape and safetensors dtype name (``F32``, ``I64``, ...).
TensorSpec = tuple[tuple[int, ...], str]
_DTYPE_NAMES = {torch.float64: "F64", torch.float32: "F32", torch.float16: "F16", torch.bfloat16: "BF16",
                torch.int64: "I64", torch.int32: "I32", torch.int16: "I16", torch.int8: "I8", torch.uint8: "U8",
                torch.bool: "BOOL"}
# The constructors torch makes a tensor *of a shape* with: the ones every layer's parameters and buffers come from.
_SHAPE_CONSTRUCTORS = frozenset({torch.empty, torch.empty_strided, torch.zeros, torch.ones, torch.full, torch.rand,
                                 torch.randn, torch.randint, torch.eye, torch.arange})


class ModelCheckpointError(ValueError):
    """A model checkpoint that is missing, malformed, or does not fit the network it describes."""


class PresetMismatchError(ModelCheckpointError):
    """A checkpoint trained with another preset than the one asked for."""


def model_json(model: FSNet, **metadata: Any) -> dict[str, Any]:
    """The JSON description of ``model`` (``metadata``: JSON-able extras, e.g. ``step``)."""
    cfg = model.config
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "preset": cfg.preset,
        "representation": cfg.to_dict()["rotation"],
        "categories": list(cfg.categories),
        "mean_size_m": {c: list(s) for c, s in zip(cfg.categories, cfg.mean_size_m, strict=True)},
        "code_version": fsnet.shared.__version__,
        "config": cfg.to_dict(),
        "metadata": metadata,
    }


def model_state(model: FSNet) -> dict[str, torch.Tensor]:
    """The state dict as contiguous CPU tensors, ready for safetensors."""
    return {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}


def config_from_json(description: dict[str, Any], expected_preset: str | None = None, source: str = "checkpoint"
                     ) -> FSNetConfig:
    """The config in a model JSON, checked; ``expected_preset`` refuses another preset."""
    if description.get("format") != FORMAT or description.get("format_version") != FORMAT_VERSION:
        raise ModelCheckpointError(f"{source} is not an {FORMAT} v{FORMAT_VERSION} checkpoint "
                                   f"(format={description.get('format')!r}, "
                                   f"version={description.get('format_version')!r})")
    try:
        config = FSNetConfig.from_dict(description["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelCheckpointError(f"{source}: malformed model config: {exc}") from exc
    if description.get("preset") != config.preset:
        raise ModelCheckpointError(f"{source}: preset {description.get('preset')!r} disagrees with its config "
                                   f"({config.preset!r})")
    if expected_preset is not None and config.preset != expected_preset:
        raise PresetMismatchError(f"{source} holds a {config.preset!r} model, not {expected_preset!r}: use "
                                  f"--preset {config.preset}, or a checkpoint trained with --preset {expected_preset}")
    return config


class _ShapesOnMeta(TorchFunctionMode):
    """Tensors made from a shape go on the ``meta`` device (no memory); tensors made from data stay real.

    Plain ``torch.device("meta")`` would also move the network's few data tensors (category flags, mean
    sizes: from the config, tiny), which its constructor copies to the CPU, and meta tensors hold no data.
    The mode is per thread: a model serving in another thread is not affected.
    """

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in _SHAPE_CONSTRUCTORS and kwargs.get("device") is None:
            kwargs = {**kwargs, "device": "meta"}
        return func(*args, **kwargs)


def _meta_state(config: FSNetConfig) -> dict[str, torch.Tensor]:
    """The state dict of the network ``config`` describes, on the meta device: shapes, no memory."""
    with _ShapesOnMeta():
        return FSNet(config).state_dict()


def _spec(tensor: torch.Tensor) -> TensorSpec:
    return tuple(tensor.shape), _DTYPE_NAMES.get(tensor.dtype, str(tensor.dtype))


def check_tensors(config: FSNetConfig, found: dict[str, TensorSpec], source: str = "checkpoint") -> None:
    """Refuse a network over :data:`MAX_WEIGHTS_BYTES`, and weights that are not exactly its tensors.

    Raises:
        ModelCheckpointError: naming the first tensor (in the network's order) that is missing or has
            another shape or dtype, or a tensor that is not the network's.
    """
    network = _meta_state(config)
    nbytes = sum(t.numel() * t.element_size() for t in network.values())
    if nbytes > MAX_WEIGHTS_BYTES:
        raise ModelCheckpointError(f"{source}: the config describes a {config.preset!r} network of {nbytes} bytes of "
                                   f"weights, over the {MAX_WEIGHTS_BYTES}-byte limit")
    unfit = f"{source}: weights do not fit the {config.preset!r} network"
    for name, tensor in network.items():
        (shape, dtype), got = _spec(tensor), found.get(name)
        if got is None:
            raise ModelCheckpointError(f"{unfit}: tensor {name!r} ({dtype} {list(shape)}) is missing")
        if got != (shape, dtype):
            raise ModelCheckpointError(f"{unfit}: tensor {name!r} is {got[1]} {list(got[0])} in the weights, "
                                       f"{dtype} {list(shape)} in the network")
    extra = [name for name in found if name not in network]
    if extra:
        raise ModelCheckpointError(f"{unfit}: tensor {extra[0]!r} is not the network's ({len(extra)} such)")


def build_model(description: dict[str, Any], state: dict[str, torch.Tensor], expected_preset: str | None = None,
                device: str | torch.device = "cpu", impl: Impl = "fast", source: str = "checkpoint") -> FSNet:
    """Rebuild the network from its JSON description and load ``state`` (train mode, as built).

    The config and ``state``'s tensors are checked (:func:`check_tensors`) before the network is built.
    """
    config = config_from_json(description, expected_preset, source)
    check_tensors(config, {name: _spec(t) for name, t in state.items()}, source)
    return _build(config, state, device, impl)


def _build(config: FSNetConfig, state: dict[str, torch.Tensor], device: str | torch.device, impl: Impl) -> FSNet:
    model = FSNet(config, impl=impl)
    model.load_state_dict(state, strict=True)
    return model.to(device)


def _header_specs(weights: Path) -> dict[str, TensorSpec]:
    """The tensors a safetensors file's header describes; no tensor is read."""
    size = weights.stat().st_size
    if size > MAX_WEIGHTS_BYTES:
        raise ModelCheckpointError(f"{weights}: {size} bytes, over the {MAX_WEIGHTS_BYTES}-byte limit")
    try:
        with safe_open(str(weights), framework="pt") as f:
            slices = {name: f.get_slice(name) for name in f.keys()}
            return {name: (tuple(s.get_shape()), s.get_dtype()) for name, s in slices.items()}
    except SafetensorError as exc:
        raise ModelCheckpointError(f"{weights}: not a valid safetensors file ({exc})") from exc


def save_model(directory: str | Path, model: FSNet, **metadata: Any) -> Path:
    """Write ``model.safetensors`` and ``model.json`` into ``directory`` (each file atomically); returns it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    text = json.dumps(model_json(model, **metadata), indent=2, sort_keys=True) + "\n"  # fails before any write
    write_atomic(directory / MODEL_WEIGHTS, save(model_state(model)))
    write_atomic(directory / MODEL_JSON, text)
    return directory


def load_model(path: str | Path, expected_preset: str | None = None, device: str | torch.device = "cpu",
               impl: Impl = "fast") -> FSNet:
    """Load a checkpoint directory (or its ``model.safetensors``); the model comes back in eval mode.

    Raises:
        ModelCheckpointError: missing files, another format, weights that do not fit.
        PresetMismatchError: ``expected_preset`` given and the checkpoint is of another preset.
    """
    path = Path(path)
    directory = path.parent if path.name == MODEL_WEIGHTS else path
    weights, description_path = directory / MODEL_WEIGHTS, directory / MODEL_JSON
    if not weights.is_file() or not description_path.is_file():
        raise ModelCheckpointError(f"{directory} is not a model checkpoint (needs {MODEL_WEIGHTS} and {MODEL_JSON})")
    try:
        description = json.loads(description_path.read_text())
    except json.JSONDecodeError as exc:
        raise ModelCheckpointError(f"{description_path}: not valid JSON: {exc}") from exc
    config = config_from_json(description, expected_preset, str(directory))
    check_tensors(config, _header_specs(weights), str(directory))  # refuse before reading the weights
    return _build(config, load_file(str(weights), device="cpu"), device, impl).eval()
