"""ONNX: the captured network with its custom ops decomposed into standard operators, and its ONNX Runtime runner.

ONNX Runtime cannot call this project's C++ kernels, so the export replaces each custom op by the torch
kernel that computes the same function (:data:`DECOMPOSITIONS`, applied with ``run_decompositions``), then
``torch.onnx.export`` translates the standard ops. The replacements keep every discrete choice of the eager
network (which neighbours, which pooled subset, which head points) bit for bit, which is what parity rests
on: kNN squared distances are summed x, y, z in order with each operation rounded (the native kernel is
built without fused multiply-adds for that), and every ranking is a ``TopK``, whose order for equal keys
ONNX specifies as the lower index first, the order of the native kernel and of the stable sorts of eager
torch. The aggregation becomes the torch kernel's loop over the k neighbours with a running maximum
(k unrolled steps of a small matmul, a gather and a max), never the materialised B x N x k x S*C tensor, and
without the arg-max that only the backward reads (:func:`save_onnx` checks that nothing in the graph does).

``onnx``, ``onnxscript`` (the exporter) and ``onnxruntime`` are the optional ``export`` extra
(``pip install -e '.[export]'``); without them this module still imports, and using it says what to install.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch

from fsnet.shared.export.graph import BATCH, INPUT_NAMES, OUTPUT_NAMES
from fsnet.shared.model import gcn_ops
from fsnet.shared.model.ranking import stable_argsort_topk

EXTRA = "pip install -e '.[export]'"


def _knn(query, ref, k, exclude_self, backend):
    return gcn_ops.squared_distances(query, ref, exclude_self).topk(k, dim=-1, largest=False, sorted=True).indices


def _aggregate(dirs, nbr, support, linear_out, channels, backend):
    return gcn_ops.torch_aggregate_forward(dirs, nbr, support, linear_out, channels, argmax=False)


def _aggregate_inference(dirs, nbr, support, linear_out, channels, backend):
    return _aggregate(dirs, nbr, support, linear_out, channels, backend)[0]


def _argsort(keys, descending):
    return stable_argsort_topk(keys, descending)


#: Each custom op of the inference graph and the standard-op function that replaces it in an ONNX graph.
DECOMPOSITIONS = {
    torch.ops.fsnet.knn.default: _knn,
    torch.ops.fsnet.gcn_aggregate.default: _aggregate,
    torch.ops.fsnet.gcn_aggregate_inference.default: _aggregate_inference,
    torch.ops.fsnet.stable_argsort.default: _argsort,
}


class MissingExtraError(RuntimeError):
    """An ONNX export or ONNX Runtime session without the optional ``export`` extra installed."""


def require(*modules: str) -> None:
    """Raise :class:`MissingExtraError` naming the first of ``modules`` (default: the whole extra) not installed."""
    import importlib.util

    for module in modules or ("onnx", "onnxscript", "onnxruntime"):
        if importlib.util.find_spec(module) is None:
            raise MissingExtraError(f"{module} is not installed: ONNX export and ONNX Runtime need the export "
                                    f"extra ({EXTRA})")


def save_onnx(program: torch.export.ExportedProgram, inputs: tuple[torch.Tensor, ...], path: Path) -> int:
    """Write ``program`` (shared/export/graph.py ``capture``) as one self-contained ONNX file; returns its opset."""
    require("onnx", "onnxscript")
    import onnx

    for node in program.graph.nodes:
        if node.target is torch.ops.fsnet.gcn_aggregate.default and any(
                user.args[1] != 0 and user.users for user in node.users):
            raise ValueError("the graph reads the 3DGC arg-max, which the ONNX decomposition does not compute")
    decomposed = program.run_decompositions(DECOMPOSITIONS)
    quiet = [logging.getLogger(name) for name in ("onnx_ir", "onnxscript")]  # a line per rewrite at INFO
    levels = [logger.level for logger in quiet]
    for logger in quiet:
        logger.setLevel(logging.WARNING)
    try:
        exported = torch.onnx.export(decomposed, inputs, input_names=list(INPUT_NAMES),
                                     output_names=list(OUTPUT_NAMES), dynamo=True, verbose=False)
    finally:
        for logger, level in zip(quiet, levels, strict=True):
            logger.setLevel(level)
    proto = exported.model_proto
    for value in (*proto.graph.input, *proto.graph.output):  # the exporter names the batch after its symbol
        dim = value.type.tensor_type.shape.dim[0]
        dim.ClearField("dim_value")
        dim.dim_param = BATCH
    onnx.checker.check_model(proto)
    path.write_bytes(proto.SerializeToString())
    return next(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx"))


class OrtNetwork:
    """An ONNX file run by ONNX Runtime on the CPU: the five graph inputs in, the outputs as torch tensors.

    ``threads``: ONNX Runtime's intra-op threads (default: torch's, so both backends compete for the same cores).
    """

    def __init__(self, path: Path, threads: int | None = None) -> None:
        require("onnxruntime")
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads or torch.get_num_threads()
        options.inter_op_num_threads = 1
        self._session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self._inputs = [i.name for i in self._session.get_inputs()]  # an unused input may be left out

    def __call__(self, inputs: tuple[torch.Tensor, ...]) -> list[torch.Tensor]:
        given = dict(zip(INPUT_NAMES, inputs, strict=True))
        feeds = {name: given[name].detach().cpu().contiguous().numpy() for name in self._inputs}
        return [torch.from_numpy(v) for v in self._session.run(list(OUTPUT_NAMES), feeds)]
