"""The paper's studies (tools/experiments, `fsnet experiment`): plans, figures, resume, devices, end to end.

End-to-end runs train a couple of steps on a two-scene BOP folder written by `fsnet dataset` at 160x120.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fsnet.shared.geometry.rotations import axis_angle_to_matrix
from fsnet.tools.experiments import ablation, data_size, fvr_search, publish, rotations
from fsnet.tools.experiments.config import DataPaths, ExperimentSettings, RunSpec
from fsnet.tools.experiments.data import load_training_frames, scene_subset
from fsnet.tools.experiments.figures import compact_figures, mean_std
from fsnet.tools.experiments.runner import (
    RESULT_JSON,
    TIMING_JSON,
    ExperimentInterrupted,
    RunResult,
    SpecMismatchError,
    execute_run,
    run_dir,
    run_specs,
)
from fsnet.tools.results_doc import write_results_doc

ROOT = Path(__file__).resolve().parents[2]
CAMERA = ["--width", "160", "--height", "120", "--fx", "150", "--fy", "150", "--cx", "79.5", "--cy", "59.5"]
SMOKE = rotations.BUDGETS["smoke"]


@pytest.fixture(scope="module")
def bop(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bop") / "data"
    result = subprocess.run([sys.executable, "-m", "fsnet.services", "dataset", "--out", str(out), "--split", "train",
                             "--scenes", "2", "--frames-per-scene", "1", "--seed", "3", *CAMERA],
                            capture_output=True, text=True, timeout=120, env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
    assert result.returncode == 0, result.stderr[-2000:]
    return out


def settings_for(experiment: str, budget, bop: Path, out: Path, **kw) -> ExperimentSettings:
    return ExperimentSettings(experiment, budget, DataPaths(bop, bop, bop), out=out, devices=("cpu",), **kw)


# --- plans: what the budgets train ------------------------------------------------------------

def test_the_rotations_plan_is_the_papers_table_with_seeds_for_fvr_and_r6d():
    specs = rotations.plan(rotations.BUDGETS["small"])
    rows = {}
    for s in specs:
        rows.setdefault(s.tags["row"], []).append(s)
    joint = ["corners", "matrix", "euler", "quaternion", "axis_angle", "r6d", "fvr"]
    decoupled = ["axis_angle", "euler", "quaternion", "r6d", "fvr"]
    assert set(rows) == {f"{n}-joint" for n in joint} | {f"{n}-dec" for n in decoupled} | {"r6d-dec-sl1",
                                                                                          "fvr-dec-sl1"}
    for key, runs in rows.items():
        seeds = sorted(s.train.seed for s in runs)
        assert seeds == ([0, 1, 2] if key in ("fvr-dec", "r6d-dec", "fvr-joint", "r6d-joint") else [0]), key
        for s in runs:
            assert s.model.rotation.decoupled == ("-dec" in key) and s.model.preset == "cpu"
            assert s.model.loss.rotation_loss == ("smooth_l1" if key.endswith("sl1") else "mse")
    # The same data stream, schedule and budget for every representation: only the model differs.
    trains = {json.dumps({**s.train.to_dict(), "seed": None}, sort_keys=True) for s in specs}
    assert len(trains) == 1 and specs[0].train.steps == 400 and specs[0].train.batch_size == 32
    assert len(specs) == 22 and len({s.name for s in specs}) == 22


def test_the_fvr_search_follows_the_papers_grids_and_stages():
    budget = fvr_search.BUDGETS["small"]
    lengths = fvr_search.stage_specs(budget, "length")
    assert [s.model.rotation.length_g for s in lengths] == [1, 10, 50, 100, 200, 500, 1000]
    assert all(s.model.rotation.length_r == s.model.rotation.length_g and s.model.rotation.theta_g_deg == 0
               and s.model.rotation.theta_r_deg == 0 and s.eval_splits == ("val", "test") for s in lengths)
    theta_g = fvr_search.stage_specs(budget, "theta_g_deg", length=50.0)
    assert [s.model.rotation.theta_g_deg for s in theta_g] == list(range(0, 360, 30))
    assert {s.model.rotation.length_g for s in theta_g} == {50.0}
    theta_r = fvr_search.stage_specs(budget, "theta_r_deg", length=50.0, theta_g_deg=120.0)
    assert [s.model.rotation.theta_r_deg for s in theta_r] == list(range(0, 360, 30))
    assert {s.model.rotation.theta_g_deg for s in theta_r} == {120.0}
    # A stage's theta = 0 run is the previous stage's selected run: trained once.
    assert theta_g[0].name == fvr_search.run_name(50.0, 0, 0, 0) and theta_r[0].name == theta_g[4].name


def test_the_ablation_rows_switch_exactly_one_thing_each():
    specs = {s.tags["row"]: s for s in ablation.plan(ablation.BUDGETS["small"])}
    full = specs["med5"]
    assert full.model.encoder.kind == "3dgc" and full.model.heads.residual and full.model.loss.rec > 0
    assert full.train.augment.deform.probability > 0 and full.model.rotation.name == "fvr"

    def differences(a: RunSpec, b: RunSpec) -> set[str]:
        da = {**a.model.to_dict(), **{f"train.{k}": v for k, v in a.train.to_dict().items()}}
        db = {**b.model.to_dict(), **{f"train.{k}": v for k, v in b.train.to_dict().items()}}
        return {k for k in da if da[k] != db[k]}

    assert differences(full, specs["med4"]) == {"train.augment"}
    assert specs["med4"].train.augment.deform.probability == 0
    assert differences(full, specs["med3"]) == {"loss"} and specs["med3"].model.loss.rec == 0
    assert differences(full, specs["no-residual"]) == {"heads"} and not specs["no-residual"].model.heads.residual
    assert differences(full, specs["pointnet"]) == {"encoder"} and specs["pointnet"].model.encoder.kind == "pointnet"
    assert differences(full, specs["med2"]) == {"rotation"} and specs["med2"].model.rotation.name == "corners"
    assert len(specs) == 9


def test_data_size_trains_every_share_with_and_without_def():
    specs = data_size.plan(data_size.BUDGETS["small"])
    pairs = {(s.train_fraction, s.train.augment.deform.probability > 0) for s in specs}
    assert pairs == {(f, d) for f in (0.05, 0.1, 0.2, 0.5, 1.0) for d in (True, False)}
    assert {s.train.steps for s in specs} == {500}


def test_docs_state_the_step_counts_of_every_budget():
    text = (ROOT / "docs" / "experiments.md").read_text()
    plans = {"rotations": rotations.plan, "ablation": ablation.plan, "data-size": data_size.plan,
             "fvr-search": lambda b: [s for st in fvr_search.STAGES for s in fvr_search.stage_specs(b, st)]}
    budgets = {"rotations": rotations.BUDGETS, "ablation": ablation.BUDGETS, "data-size": data_size.BUDGETS,
               "fvr-search": fvr_search.BUDGETS}
    for name, plan in plans.items():
        for budget_name in ("small", "paper"):
            budget = budgets[name][budget_name]
            runs = len({s.name for s in plan(budget)})
            line = f"| `{name}` | `{budget_name}` | {runs} | {budget.steps:,} | {runs * budget.steps:,} |"
            assert line in text, line


# --- pieces: subsets, figures, selection, statistics ----------------------------------------

def test_scene_subsets_are_sized_nested_and_seeded():
    scenes = [("train", i) for i in range(600)]
    sizes = {f: scene_subset(scenes, f, seed=0) for f in (0.05, 0.1, 0.2, 0.5, 1.0)}
    assert [len(v) for v in sizes.values()] == [30, 60, 120, 300, 600]
    assert set(sizes[0.05]) <= set(sizes[0.1]) <= set(sizes[0.2]) <= set(sizes[0.5])
    assert scene_subset(scenes, 0.1, seed=0) == sizes[0.1] and scene_subset(scenes, 0.1, seed=1) != sizes[0.1]
    assert len(scene_subset(scenes[:3], 0.01, seed=0)) == 1


def test_compact_figures_recompute_the_papers_extra_thresholds_from_the_objects():
    from fsnet.shared.evaluation import PoseEvaluator

    ev = PoseEvaluator()
    size = np.array([0.1, 0.1, 0.1])
    t = np.array([0.0, 0.0, 1.0])
    # camera (asymmetric): rotation errors 1°, 3°, 1°; translation errors 1 cm, 1 cm, 3 cm; one missing.
    for deg, dt in ((1.0, 0.01), (3.0, 0.01), (1.0, 0.03)):
        ev.add("camera", axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(deg)])), t + [dt, 0, 0], size,
               np.eye(3), t, size)
    ev.add_missing("camera")
    # laptop: a perfect pose (IoU 1) and one shifted 1.5 cm along a 10 cm box (IoU 8.5/11.5 < 0.9).
    ev.add("laptop", np.eye(3), t, size, np.eye(3), t, size)
    ev.add("laptop", np.eye(3), t + [0.015, 0, 0], size, np.eye(3), t, size)
    f = compact_figures(ev.summary())
    camera, laptop = f["per_category"]["camera"]["accuracy"], f["per_category"]["laptop"]["accuracy"]
    assert camera["2deg2cm"] == pytest.approx(1 / 4) and camera["5deg2cm"] == pytest.approx(2 / 4)
    assert laptop["iou90"] == pytest.approx(1 / 2) and laptop["2deg2cm"] == pytest.approx(2 / 2)
    assert f["mean"]["accuracy"]["2deg2cm"] == pytest.approx((1 / 4 + 1) / 2)
    assert f["mean"]["accuracy"]["iou50"] == pytest.approx(ev.summary()["mean"]["accuracy"]["iou50"])
    assert len(f["rot_curve"]["accuracy"]) == len(f["rot_curve"]["thresholds_deg"]) == 61


def _fake(name: str, val: float | None, test: float, **tags) -> RunResult:
    def figures(v):
        return {"mean": {"errors": {"rot_err_deg_mean": v}, "accuracy": {}}, "per_category": {}}
    return RunResult(name=name, tags=tags, step=1, train_wall_s=0, eval_wall_s=0, samples_per_s=1, train_frames=1,
                     checkpoint="-", figures={"val": figures(val), "test": figures(test)})


def test_the_search_selects_on_validation_not_test_and_keeps_the_first_of_ties():
    runs = [_fake("a", 12.0, 1.0), _fake("b", 9.0, 30.0), _fake("c", 9.0, 2.0), _fake("d", None, 0.5)]
    assert fvr_search.select(runs).name == "b"


def test_fvr_minus_r6d_comes_with_its_standard_error():
    fvr = [_fake(f"f{i}", None, v, row="fvr-dec") for i, v in enumerate((10.0, 11.0, 12.0))]
    r6d = [_fake(f"r{i}", None, v, row="r6d-dec") for i, v in enumerate((14.0, 15.0, 16.0))]
    c = rotations.comparison(fvr, r6d)
    assert c["difference_deg"] == pytest.approx(-4.0)
    assert c["standard_error_deg"] == pytest.approx(np.sqrt(2 / 3))
    assert c["ratio"] == pytest.approx(-4.0 / np.sqrt(2 / 3))
    assert mean_std([1.0, None, 3.0]) == (2.0, pytest.approx(np.sqrt(2)), 2)
    # The report states FVR − R6D and decoupled − joint for every pair of rows it has, with a verdict.
    joint = [_fake(f"j{i}", None, v, row="fvr-joint") for i, v in enumerate((10.5, 11.0, 11.5))]
    text, saved = rotations.render_comparisons({r.name: r for r in (*fvr, *r6d, *joint)})
    assert set(saved) == {"decoupled", "fvr decoupled - joint"}
    assert "| FVR − R6D, decoupled | -4.00 | 0.82 | -4.90 | 3 / 3 | first lower, beyond 2 standard errors |" in text
    assert "| FVR decoupled − FVR w/o decoupled | +0.00 |" in text and "within 2 standard errors (noise)" in text


# --- running: end to end, resume, refusal, devices -----------------------------------------

@pytest.mark.slow
def test_rotations_end_to_end_then_a_rerun_skips_every_finished_run(bop, tmp_path):
    budget = dataclasses.replace(SMOKE, rows=("fvr-dec", "r6d-dec"), seeds=(0, 1), eval_max_frames=1)
    settings = settings_for("rotations", budget, bop, tmp_path / "rot")
    report = rotations.run_rotations(settings)
    assert set(report.results) == {"fvr-dec-s0", "fvr-dec-s1", "r6d-dec-s0", "r6d-dec-s1"}
    text = report.markdown.read_text()
    assert "| decoupled | FS-Net+FVR |" in text and "| decoupled | FS-Net+R6D |" in text and " ± " in text
    assert "Bottle | Bowl | Can | Camera | Laptop | Mug | Average" in text and "FVR − R6D" in text
    assert report.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads(report.json.read_text())
    assert saved["comparisons"]["decoupled"]["n_a"] == 2
    for name in report.results:
        folder = tmp_path / "rot" / "runs" / name
        for path in ("spec.json", "train/model_config.json", "train/train_config.json", "train/metrics.csv",
                     "eval-test/metrics.json", RESULT_JSON):
            assert (folder / path).is_file(), f"{name}: {path}"
    # Seeds 0 and 1 differ; a representation's seed-0 data stream is the other's too (same train config).
    r0, r1 = report.results["fvr-dec-s0"], report.results["fvr-dec-s1"]
    assert r0.figures["test"]["mean"]["errors"] != r1.figures["test"]["mean"]["errors"]
    stamps = {n: (tmp_path / "rot" / "runs" / n / RESULT_JSON).stat().st_mtime_ns for n in report.results}
    again = rotations.run_rotations(settings)
    assert {n: (tmp_path / "rot" / "runs" / n / RESULT_JSON).stat().st_mtime_ns for n in again.results} == stamps
    # A run folder planned with other settings is refused, not mixed in.
    longer = dataclasses.replace(budget, steps=3)
    with pytest.raises(SpecMismatchError, match="was planned with another train"):
        rotations.run_rotations(settings_for("rotations", longer, bop, tmp_path / "rot"))


class StopAfter(threading.Event):
    """A stop event that reads as set from the (n+1)-th look: stops a trainer after n steps."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.looks = 0
        self.n = n

    def is_set(self) -> bool:
        self.looks += 1
        return self.looks > self.n or super().is_set()


def test_an_interrupted_run_resumes_from_its_checkpoint_and_reports_all_its_time(bop, tmp_path):
    budget = dataclasses.replace(data_size.BUDGETS["smoke"], steps=4, checkpoint_every=2, eval_max_frames=1)
    settings = settings_for("data-size", budget, bop, tmp_path / "ds")
    spec = next(s for s in data_size.plan(budget) if s.train_fraction == 0.5 and s.tags["def"])
    spec = dataclasses.replace(spec, train=dataclasses.replace(spec.train, log_every=1))
    assert execute_run(settings, spec, "cpu", StopAfter(2)) is None
    folder = run_dir(settings, spec)
    assert not (folder / RESULT_JSON).exists()
    with pytest.raises(ExperimentInterrupted, match="1 of 1 runs of data-size are not finished"):
        run_specs(settings, [spec], stop=StopAfter(0))
    result = execute_run(settings, spec, "cpu", threading.Event())
    segments = json.loads((folder / TIMING_JSON).read_text())["segments"]
    assert [(s["from_step"], s["to_step"]) for s in segments] == [(0, 2), (2, 4)]
    assert result.step == 4 and result.train_wall_s == pytest.approx(sum(s["wall_s"] for s in segments))
    steps = [int(line.split(",")[0]) for line in (folder / "train" / "metrics.csv").read_text().splitlines()[1:]]
    assert steps == [1, 2, 3, 4]  # resumed at step 2, not restarted
    # Half of the two scenes: one frame.
    assert result.train_frames == 1 == len(load_training_frames(bop).subset(0.5, spec.subset_seed))


def test_a_failing_run_is_reported_and_does_not_stop_the_others(bop, tmp_path):
    budget = dataclasses.replace(ablation.BUDGETS["smoke"], steps=1, rows=("med5",), eval_max_frames=1)
    settings = dataclasses.replace(settings_for("ablation", budget, bop, tmp_path / "fail"),
                                   data=DataPaths(bop, None, bop))
    good = ablation.plan(budget)[0]
    bad = dataclasses.replace(good, name="needs-val", eval_splits=("val",))  # no val split: fails after training
    with pytest.raises(ExperimentInterrupted, match="needs-val on cpu: ValueError: this experiment needs a val"):
        run_specs(settings, [bad, good])
    assert (run_dir(settings, good) / RESULT_JSON).is_file() and not (run_dir(settings, bad) / RESULT_JSON).exists()


@pytest.mark.slow
def test_several_devices_get_one_worker_process_each(bop, tmp_path):
    budget = dataclasses.replace(ablation.BUDGETS["smoke"], rows=("med5", "pointnet"), eval_max_frames=1)
    settings = dataclasses.replace(settings_for("ablation", budget, bop, tmp_path / "par"), devices=("cpu", "cpu"))
    results = run_specs(settings, ablation.plan(budget))
    pids = {json.loads((run_dir(settings, s) / TIMING_JSON).read_text())["segments"][0]["pid"]
            for s in ablation.plan(budget)}
    assert set(results) == {"med5-s0", "pointnet-s0"} and len(pids) == 2 and os.getpid() not in pids


@pytest.mark.slow
def test_fvr_search_selects_stage_by_stage_and_writes_its_selection(bop, tmp_path):
    budget = dataclasses.replace(fvr_search.BUDGETS["smoke"], lengths=(1.0,), angles_deg=(0.0, 180.0))
    settings = settings_for("fvr-search", budget, bop, tmp_path / "fvr")
    report = fvr_search.run_fvr_search(settings)
    selection = json.loads((tmp_path / "fvr" / "selection.json").read_text())
    assert len(report.results) == 3  # L = 1; theta_g = 180 (0 is stage 1's run); theta_r = 180 (0 is stage 2's)
    val = {n: r.figures["val"]["mean"]["errors"]["rot_err_deg_mean"] for n, r in report.results.items()}
    theta_g = min((fvr_search.run_name(1.0, g, 0, 0) for g in (0.0, 180.0)), key=lambda n: val[n])
    assert selection["per_stage"]["theta_g_deg"] == report.results[theta_g].tags["theta_g_deg"]
    assert fvr_search.run_name(1.0, selection["per_stage"]["theta_g_deg"], 180.0, 0) in report.results
    assert selection["run"] in report.results and "FS-Net+FVR+θg*+θr*+L*" in report.markdown.read_text()
    tuned = rotations.load_tuned(tmp_path / "fvr")
    assert (tuned.length_g, tuned.theta_g_deg, tuned.theta_r_deg) == tuple(
        selection["selected"][k] for k in ("length", "theta_g_deg", "theta_r_deg"))


@pytest.mark.slow
def test_fsnet_experiment_data_size_from_the_command_line(bop, tmp_path):
    from fsnet.services.cli import app

    budget_out = tmp_path / "data-size-smoke"
    result = CliRunner().invoke(app, ["experiment", "data-size", "--budget", "smoke", "--train", str(bop),
                                      "--test", str(bop), "--out", str(budget_out)])
    assert result.exit_code == 0, result.output
    assert "| 50% | 1 |" in result.output and "| 100% | 2 |" in result.output and "w/o DEF" in result.output
    assert (budget_out / "data-size.png").is_file() and (budget_out / "experiment.json").is_file()
    missing = CliRunner().invoke(app, ["experiment", "ablation", "--train", str(tmp_path / "nope")])
    assert missing.exit_code == 2 and "is not a folder" in missing.output
    other = CliRunner().invoke(app, ["experiment", "data-size", "--budget", "smoke", "--train", str(bop),
                                     "--test", str(bop), "--out", str(budget_out), "--boxes", "jitter"])
    assert other.exit_code == 3 and "boxes differ" in other.output

    # Published into the docs: the report, plot and numbers copied; the results page gets the tables.
    docs = tmp_path / "docs" / "studies"
    assert publish.publish_studies(tmp_path, "small", docs) == []
    assert publish.studies_section(docs, "studies") == []
    assert publish.publish_studies(tmp_path, "smoke", docs) == ["data-size"]
    assert {p.name for p in docs.iterdir()} == {"data-size.md", "data-size.png", "data-size.json"}
    (docs / "README.md").write_text("# Reading\n\nDEF helps, see [the plot](data-size.png).\n\n## Caveats\n")
    section = "\n".join(publish.studies_section(docs, "studies"))
    expected = "## The paper's studies\n\n### Reading\n\nDEF helps, see [the plot](studies/data-size.png)"
    assert section.startswith(expected), section[:200]
    assert "\n#### Caveats\n" in section and "\n### Training-set size" in section
    assert "\n#### Generalization" in section and "| 100% | 2 |" in section
    assert "](studies/data-size.png)" in section and "(studies/data-size.md)" in section
    assert "| run | seed | steps |" not in section and "| run | seed | steps |" in (docs / "data-size.md").read_text()
    # The results page: the default model's evaluation (here a smoke run's), then the studies.
    evals = tmp_path / "out"
    shutil.copytree(next((budget_out / "runs").iterdir()) / "eval-test", evals / "gt")
    page = write_results_doc(evals, tmp_path / "docs" / "results.md", None, docs).read_text()
    assert page.index("## Targets") < page.index("## The paper's studies") < page.index("#### Generalization")
    assert "](studies/data-size.png)" in page
    assert (tmp_path / "docs" / "images" / "results_accuracy_curves.png").is_file()
