"""The paper's studies as resumable experiments (docs/experiments.md).

Each experiment plans its runs (:class:`~fsnet.tools.experiments.config.RunSpec`) for a budget, trains and
evaluates them with :func:`~fsnet.tools.experiments.runner.run_specs` (resumable; one process per CUDA
device), and writes ``results.md`` (tables in the paper's layout), a PNG plot and ``results.json``.

- :mod:`fsnet.tools.experiments.rotations`: rotation representations ("Rotation error comparison").
- :mod:`fsnet.tools.experiments.fvr_search`: the FVR length / angle search (validation selects, test reports).
- :mod:`fsnet.tools.experiments.ablation`: DEF, OPR, residual network, 3DGC vs PointNet ("Ablation studies").
- :mod:`fsnet.tools.experiments.data_size`: accuracy vs training-set share, with and without DEF.
- :mod:`fsnet.tools.experiments.recipe`: the training recipe's changes, each alone and together (issue 14).
"""

from __future__ import annotations

from collections.abc import Callable

from fsnet.tools.experiments import ablation, data_size, fvr_search, recipe, rotations
from fsnet.tools.experiments.config import Budget, DataPaths, ExperimentSettings, RunSpec
from fsnet.tools.experiments.report import ExperimentReport
from fsnet.tools.experiments.runner import ExperimentInterrupted, RunResult, SpecMismatchError, run_specs

#: name -> (budgets, runner(settings, stop, **options))
EXPERIMENTS: dict[str, tuple[dict[str, Budget], Callable[..., ExperimentReport]]] = {
    rotations.EXPERIMENT: (rotations.BUDGETS, rotations.run_rotations),
    fvr_search.EXPERIMENT: (fvr_search.BUDGETS, fvr_search.run_fvr_search),
    ablation.EXPERIMENT: (ablation.BUDGETS, ablation.run_ablation),
    data_size.EXPERIMENT: (data_size.BUDGETS, data_size.run_data_size),
    recipe.EXPERIMENT: (recipe.BUDGETS, recipe.run_recipe),
}


def budget(experiment: str, name: str) -> Budget:
    """The budget ``name`` (smoke, small, paper) of ``experiment``."""
    if experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; one of {sorted(EXPERIMENTS)}")
    budgets = EXPERIMENTS[experiment][0]
    if name not in budgets:
        raise ValueError(f"unknown budget {name!r}; one of {list(budgets)}")
    return budgets[name]


__all__ = [
    "EXPERIMENTS", "Budget", "DataPaths", "ExperimentInterrupted", "ExperimentReport", "ExperimentSettings",
    "RunResult", "RunSpec", "SpecMismatchError", "budget", "run_specs",
]
