"""The ``fsnet`` command: the composition root, the one place that knows every service."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from fsnet.services.convert import cli as convert_cli
from fsnet.services.convert.settings import NocsConvertSettings
from fsnet.services.errors import fail, settings_or_exit
from fsnet.services.export import cli as export_cli
from fsnet.services.export.settings import ExportSettings
from fsnet.services.infer import cli as infer_cli
from fsnet.services.infer.settings import InferSettings
from fsnet.services.render import cli as render_cli
from fsnet.services.render.settings import DatasetSettings, RenderSettings
from fsnet.services.replay import cli as replay_cli
from fsnet.services.replay.settings import ReplaySettings
from fsnet.services.settings_cli import settings_command
from fsnet.services.train import cli as train_cli
from fsnet.services.train.detector_settings import DetectorTrainSettings
from fsnet.services.train.settings import TrainSettings
from fsnet.services.up import UpSettings
from fsnet.shared.bop.settings import CategoryMapSettings
from fsnet.shared.messages.pose import DEFAULT_MIN_SCORE
from fsnet.shared.transport.settings import RouterSettings, ZenohSettings

app = typer.Typer(name="fsnet", no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="FS-Net with flexible vector rotation: render, train and serve category-level 6D pose.")
bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks: print figures, --json PATH writes them.")
app.add_typer(bench_app, name="bench")
convert_app = typer.Typer(no_args_is_help=True, help="Public datasets into this project's BOP layout and sidecars.")
app.add_typer(convert_app, name="convert")


def router(settings: ZenohSettings) -> None:
    """Run a zenoh router (the hub that render, train and infer connect to)."""
    from fsnet.shared.pipeline.signals import stop_event_on_signals
    from fsnet.shared.transport.router import run_router

    try:
        run_router(settings, stop_event_on_signals())
    except RuntimeError as e:
        raise fail(str(e)) from None


def up(settings: UpSettings) -> None:
    """Run the whole pipeline locally: zenoh router, render workers, trainer and inference service."""
    from fsnet.services.up import run_up

    raise typer.Exit(run_up(settings, echo=typer.echo))


# The commands whose flags are their settings' fields (services/settings_cli.py).
settings_command(app, "render", RenderSettings, render_cli.render)
settings_command(app, "train", TrainSettings, train_cli.train)
settings_command(app, "train-detector", DetectorTrainSettings, train_cli.train_detector)
settings_command(app, "dataset", DatasetSettings, render_cli.dataset)
settings_command(app, "serve", InferSettings, infer_cli.serve)
settings_command(app, "watch", ZenohSettings, infer_cli.watch)
settings_command(app, "replay", ReplaySettings, replay_cli.replay)
settings_command(app, "router", RouterSettings, router, fixed={"zenoh_mode": "router"})
settings_command(app, "up", UpSettings, up)
settings_command(app, "export", ExportSettings, export_cli.export)
settings_command(convert_app, "nocs", NocsConvertSettings, convert_cli.convert_nocs)
bench_app.command("render")(render_cli.bench_render)
bench_app.command("serve")(infer_cli.bench_serve)
bench_app.command("hostile")(infer_cli.bench_hostile)

JsonOpt = Annotated[Path | None, typer.Option("--json", help="also write the figures to PATH as flat JSON")]
DetectorOpt = Annotated[str, typer.Option(help="detector folder; 'default': the shipped one")]
ServedCheckpointOpt = Annotated[Path | None, typer.Option(help="pose model the started server serves (default: as "
                                                          "fsnet serve)")]


def _serve_command(checkpoint: Path | None, *flags: str) -> list[str]:
    """``fsnet serve`` as a benchmark starts it: no checkpoint watch, ``checkpoint`` when given, ``flags``."""
    import sys

    command = [sys.executable, "-m", "fsnet.services", "serve", "--no-watch", *flags]
    return command + (["--checkpoint", str(checkpoint)] if checkpoint is not None else [])

experiment_app = typer.Typer(no_args_is_help=True, help="The paper's studies: resumable trainings, a markdown table "
                             "and a PNG plot each (docs/experiments.md).")
app.add_typer(experiment_app, name="experiment")
BudgetOpt = Annotated[str, typer.Option(help="smoke (seconds, wiring only), small (cpu preset, hours on 2 CPU cores) "
                                             "or paper (paper preset, GPUs)")]
TrainDirOpt = Annotated[Path, typer.Option("--train", help="BOP folder of the training frames")]
ValDirOpt = Annotated[Path, typer.Option("--val", help="BOP folder of the validation split (selection)")]
TestDirOpt = Annotated[Path, typer.Option("--test", help="BOP folder of the test split (reported)")]
ExpOutOpt = Annotated[Path | None, typer.Option(help="experiment folder (default: runs/experiments/NAME-BUDGET)")]
BoxesOpt = Annotated[str, typer.Option(help="2D boxes at evaluation: gt or jitter")]
DevicesOpt = Annotated[str | None, typer.Option(help="comma-separated, e.g. cuda:0,cuda:1 (default: every CUDA "
                                                     "device, one process each, else cpu)")]
ThreadsOpt = Annotated[int, typer.Option(min=0, help="torch threads of CPU runs (0: torch's default)")]


def _experiment(name: str, budget: str, train: Path, val: Path | None, test: Path, out: Path | None, boxes: str,
                devices: str | None, torch_threads: int, **options: object) -> None:
    from fsnet.shared.pipeline.signals import stop_event_on_signals
    from fsnet.tools.experiments import (
        EXPERIMENTS,
        DataPaths,
        ExperimentInterrupted,
        ExperimentSettings,
        SpecMismatchError,
    )
    from fsnet.tools.experiments import budget as budget_of

    if boxes not in ("gt", "jitter", "detector"):
        raise fail(f"--boxes {boxes!r}: use gt, jitter or detector")
    for flag, path in (("--train", train), ("--val", val), ("--test", test)):
        if path is not None and not path.is_dir():
            raise fail(f"{flag} {str(path)!r} is not a folder (docs/experiments.md gives the fsnet dataset recipe)")
    try:
        settings = ExperimentSettings(name, budget_of(name, budget), DataPaths(train, val, test),
                                      out=out or Path("runs/experiments") / f"{name}-{budget}", boxes=boxes,
                                      torch_threads=torch_threads or None,
                                      devices=tuple(d.strip() for d in devices.split(",")) if devices else None)
        report = EXPERIMENTS[name][1](settings, stop_event_on_signals(), **options)
    except (SpecMismatchError, ExperimentInterrupted, ValueError, FileNotFoundError) as e:
        raise fail(str(e), code=3) from None
    typer.echo(report.markdown.read_text())
    typer.echo(f"wrote {report.markdown}, {report.plot} and {report.json}")


@experiment_app.command("rotations")
def experiment_rotations(budget: BudgetOpt = "small", train: TrainDirOpt = Path("data/train"),
                         test: TestDirOpt = Path("data/test"), out: ExpOutOpt = None, boxes: BoxesOpt = "gt",
                         devices: DevicesOpt = None, torch_threads: ThreadsOpt = 1,
                         tuned: Annotated[Path | None, typer.Option(help="an fvr-search folder: add its tuned FVR row")]
                         = None) -> None:
    """Every rotation representation, joint and decoupled, same data, seeds and steps: the rotation error table."""
    from fsnet.tools.experiments.rotations import load_tuned

    try:
        options = {"tuned": load_tuned(tuned)} if tuned else {}
    except (OSError, KeyError, ValueError) as e:
        raise fail(f"--tuned {str(tuned)!r}: no fvr-search selection there ({e})") from None
    _experiment("rotations", budget, train, None, test, out, boxes, devices, torch_threads, **options)


@experiment_app.command("fvr-search")
def experiment_fvr_search(budget: BudgetOpt = "small", train: TrainDirOpt = Path("data/train"),
                          val: ValDirOpt = Path("data/val"), test: TestDirOpt = Path("data/test"),
                          out: ExpOutOpt = None, boxes: BoxesOpt = "gt", devices: DevicesOpt = None,
                          torch_threads: ThreadsOpt = 1) -> None:
    """The paper's FVR search: L, then theta_g, then theta_r; selected on --val, reported on --test."""
    _experiment("fvr-search", budget, train, val, test, out, boxes, devices, torch_threads)


@experiment_app.command("ablation")
def experiment_ablation(budget: BudgetOpt = "small", train: TrainDirOpt = Path("data/train"),
                        test: TestDirOpt = Path("data/test"), out: ExpOutOpt = None, boxes: BoxesOpt = "gt",
                        devices: DevicesOpt = None, torch_threads: ThreadsOpt = 1) -> None:
    """DEF, OPR, residual network and 3DGC vs PointNet on/off: IoU50, IoU90, 10°10cm, 10°5cm, 5°5cm, 2°2cm."""
    _experiment("ablation", budget, train, None, test, out, boxes, devices, torch_threads)


@experiment_app.command("data-size")
def experiment_data_size(budget: BudgetOpt = "small", train: TrainDirOpt = Path("data/train"),
                         test: TestDirOpt = Path("data/test"), out: ExpOutOpt = None, boxes: BoxesOpt = "gt",
                         devices: DevicesOpt = None, torch_threads: ThreadsOpt = 1) -> None:
    """Accuracy vs the share of the training scenes, with and without the 3D deformation (DEF)."""
    _experiment("data-size", budget, train, None, test, out, boxes, devices, torch_threads)


@experiment_app.command("recipe")
def experiment_recipe(budget: BudgetOpt = "small", train: TrainDirOpt = Path("data/train"),
                      test: TestDirOpt = Path("data/test"), out: ExpOutOpt = None, boxes: BoxesOpt = "gt",
                      devices: DevicesOpt = None, torch_threads: ThreadsOpt = 1) -> None:
    """The training recipe's changes (pooling, mask labels, predicted-mask heads, head rates, schedule, points)."""
    _experiment("recipe", budget, train, None, test, out, boxes, devices, torch_threads)


@app.callback()
def _main(verbose: Annotated[bool, typer.Option("--verbose", "-v", help="debug logging")] = False) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@app.command("eval")
def evaluate(
    data: Annotated[Path, typer.Option(help="BOP dataset folder: one that fsnet dataset wrote, or a public one "
                                       "with --category-map")],
    checkpoint: Annotated[str, typer.Option(help="'default' (the shipped model), a checkpoint or a run folder")]
    = "default",
    out: Annotated[Path, typer.Option(help="report folder")] = Path("out/eval"),
    boxes: Annotated[str, typer.Option(help="gt: ground-truth 2D boxes; jitter: boxes jittered like training; "
                                       "detector: the 2D detector's (--detector), with its AP; detections: those "
                                       "of --detections")] = "gt",
    detections: Annotated[Path | None, typer.Option(help="detections made elsewhere, with their masks: a folder of "
                                                    "NOCS Mask R-CNN result pickles or a BOP detections JSON file "
                                                    "(docs/evaluation.md); implies --boxes detections")] = None,
    detector: Annotated[str, typer.Option(help="detector folder for --boxes detector; 'default': the shipped one")]
    = "default",
    min_score: Annotated[float, typer.Option(min=0, max=1, help="--boxes detector: lowest score posed, as "
                                             "/estimate's min_score")] = DEFAULT_MIN_SCORE,
    seed: Annotated[int, typer.Option(min=0, help="seed of point sampling and box jitter")] = 0,
    max_frames: Annotated[int | None, typer.Option(min=1, help="evaluate only the first N frames")] = None,
    category_map: Annotated[Path | None, typer.Option(
        help=CategoryMapSettings.model_fields["category_map"].description)] = None,
    workers: Annotated[int, typer.Option(min=0, max=64, help="processes reading frames ahead of the model "
                                         "(0: in the evaluating thread)")] = 1,
    overlays: Annotated[int, typer.Option(min=0, help="qualitative overlay images to draw")] = 8,
    draws_per_object: Annotated[int, typer.Option(min=1, help="poses averaged per object, as fsnet serve's "
                                                  "--draws-per-object")] = InferSettings.model_fields[
                                                      "draws_per_object"].default,
) -> None:
    """Evaluate a checkpoint on a BOP dataset: NOCS metrics done right, tables, plots and overlays."""
    if detections is not None:
        if boxes not in ("gt", "detections"):
            raise fail(f"--detections gives the boxes: leave out --boxes {boxes}")
        boxes = "detections"
    if boxes not in ("gt", "jitter", "detector", "detections"):
        raise fail(f"--boxes {boxes!r}: use gt, jitter, detector or detections")
    if boxes == "detections" and detections is None:
        raise fail("--boxes detections needs --detections PATH")
    if not data.is_dir():
        raise fail(f"--data {str(data)!r} is not a folder")
    mappings = settings_or_exit(CategoryMapSettings, category_map=category_map).object_mappings()
    from fsnet.shared.default_model import DEFAULT_DETECTOR_DIR, DefaultModelSettings
    from fsnet.shared.evaluation.run import evaluate_checkpoint
    from fsnet.shared.inference.checkpoints import ModelLoadError

    model = settings_or_exit(DefaultModelSettings).models_dir if checkpoint == "default" else checkpoint
    detector_dir = DEFAULT_DETECTOR_DIR if detector == "default" else Path(detector)
    try:
        summary, files = evaluate_checkpoint(model, data, out, boxes=boxes, seed=seed, max_frames=max_frames,
                                             n_overlays=overlays, draws_per_object=draws_per_object,
                                             detector=detector_dir if boxes == "detector" else None,
                                             min_score=min_score, category_map=mappings, workers=workers,
                                             detections=detections)
    except (ModelLoadError, ValueError, FileNotFoundError) as e:
        raise fail(str(e)) from None
    typer.echo((out / "metrics.md").read_text())
    typer.echo(f"wrote {len(files)} files to {out}")


@app.command()
def keygen() -> None:
    """Print a new model signing key pair as env-file lines: the trainer's private key, the servers' public key."""
    from fsnet.shared.security import generate_keypair

    signing, verify = generate_keypair()
    typer.echo(f"FSNET_MODEL_SIGNING_KEY={signing.to_base64()}")
    typer.echo(f"FSNET_MODEL_VERIFY_KEY={verify.to_base64()}")


@bench_app.command("model")
def bench_model(
    presets: Annotated[str, typer.Option(help="comma-separated presets")] = "cpu,paper",
    device: Annotated[str | None, typer.Option(help="cpu or cuda [default: cuda when available]")] = None,
    reference: Annotated[bool, typer.Option(help="also time the eager gcn3d-style reference")] = True,
    torch_threads: Annotated[int, typer.Option(min=1, help="torch intra-op threads (1: steady on a shared CPU)")] = 1,
    onnxruntime: Annotated[bool, typer.Option(help="also time the model exported to ONNX under ONNX Runtime at the "
                                              "serving batches (CPU; the export extra)")] = False,
    json_path: JsonOpt = None,
) -> None:
    """FS-Net inference latency (batch 1, 8, 10) and training throughput (batch 32) vs an eager reference."""
    import torch

    from fsnet.tools.bench.model import run_model_bench
    from fsnet.tools.bench.report import write_json

    torch.set_num_threads(torch_threads)

    figures = run_model_bench(tuple(p.strip() for p in presets.split(",") if p.strip()), device=device,
                              reference=reference, progress=typer.echo, onnxruntime=onnxruntime)
    write_json(json_path, figures)


@bench_app.command("eval")
def bench_eval(
    objects: Annotated[int, typer.Option(min=6, help="synthetic objects, REAL275's six categories in turn")] = 300,
    repeats: Annotated[int, typer.Option(min=1, help="timed passes (best of)")] = 3,
    json_path: JsonOpt = None,
) -> None:
    """Exact 3D IoU (a box pair, a symmetric object's sweep about Y) and fsnet eval's whole per-object cost."""
    from fsnet.tools.bench.eval import run_eval_bench
    from fsnet.tools.bench.report import write_json

    write_json(json_path, run_eval_bench(objects, repeats, progress=typer.echo))


@bench_app.command("detect")
def bench_detect(
    detector: DetectorOpt = "default",
    checkpoint: ServedCheckpointOpt = None,
    requests: Annotated[int, typer.Option(min=5, help="timed detections and requests")] = 40,
    train_steps: Annotated[int, typer.Option(min=1, help="timed training steps")] = 10,
    json_path: JsonOpt = None,
) -> None:
    """2D detector: latency on a 640x480 frame, POST /estimate without boxes (5 objects), training images/s."""
    import logging

    from fsnet.shared.default_model import DEFAULT_DETECTOR_DIR
    from fsnet.shared.detection.checkpoint import DetectorCheckpointError
    from fsnet.tools.bench.detect import run_detect_bench
    from fsnet.tools.bench.report import write_json

    logging.getLogger("httpx").setLevel(logging.WARNING)  # a line per request would bury the figures
    try:
        f = run_detect_bench(DEFAULT_DETECTOR_DIR if detector == "default" else Path(detector),
                             _serve_command(checkpoint), requests, train_steps)
    except (DetectorCheckpointError, RuntimeError) as e:
        raise fail(str(e)) from None
    typer.echo(f"detect, one 640x480 frame ({f['serving_threads']} torch threads): p50 {f['detect_ms_p50']:.1f} ms  "
               f"p95 {f['detect_ms_p95']:.1f} ms")
    typer.echo(f"POST /estimate without boxes, 5 objects: p50 {f['estimate_nobox_ms_p50_5obj']:.1f} ms  "
               f"p95 {f['estimate_nobox_ms_p95_5obj']:.1f} ms ({f['estimate_nobox_mean_objects']:.1f} objects found)")
    server = {k.removeprefix("estimate_nobox_server_").removesuffix("_ms_p50"): v for k, v in f.items()
              if k.startswith("estimate_nobox_server_")}
    typer.echo("  in the server (p50): " + ", ".join(f"{part} {ms:.1f} ms" for part, ms in server.items()))
    typer.echo(f"training: {f['train_images_per_s']:.1f} images/s")
    write_json(json_path, f)


@bench_app.command("ros")
def bench_ros(
    detector: DetectorOpt = "default",
    checkpoint: ServedCheckpointOpt = None,
    seconds: Annotated[float, typer.Option(min=5.0, help="how long the camera streams")] = 30.0,
    rate_hz: Annotated[float, typer.Option(min=1.0, help="the camera's frame rate")] = 30.0,
    json_path: JsonOpt = None,
) -> None:
    """The streamed ROS 2 rate: a camera's frames through fsnet serve --subscribe-ros, Detection3DArrays back."""
    import logging

    from fsnet.tools.bench.report import write_json
    from fsnet.tools.bench.ros import run_ros_bench

    logging.getLogger("httpx").setLevel(logging.WARNING)  # its readiness polls would bury the figures
    try:
        f = run_ros_bench(_serve_command(checkpoint, "--detector", detector), seconds, rate_hz)
    except RuntimeError as e:
        raise fail(str(e)) from None
    typer.echo(f"{f['frames_sent']} frames at {f['camera_hz']:g} Hz: {f['detections_per_s']:.1f} Detection3DArrays/s "
               f"({f['objects_per_message']:.1f} objects each), latency p50 {f['latency_ms_p50']:.0f} ms  "
               f"p95 {f['latency_ms_p95']:.0f} ms")
    write_json(json_path, f)


@bench_app.command("labels")
def bench_labels(
    data: Annotated[Path, typer.Option(help="BOP folder with instance masks (one that fsnet dataset wrote)")],
    max_frames: Annotated[int | None, typer.Option(min=1, help="only the first N frames")] = None,
    json_path: JsonOpt = None,
) -> None:
    """Box relabelling (what training uses) against the instance masks: % of sampled points it gets wrong."""
    from fsnet.tools.bench.labels import run_labels_bench
    from fsnet.tools.bench.report import write_json

    if not data.is_dir():
        raise fail(f"--data {str(data)!r} is not a folder")
    try:
        figures = run_labels_bench(data, max_frames)
    except (ValueError, FileNotFoundError) as e:
        raise fail(str(e)) from None
    categories = sorted(k.removeprefix("box_only_pct_") for k in figures if k.startswith("box_only_pct_"))
    typer.echo(f"{int(figures['points'])} sampled points of {data}; % labelled object by the box but background by "
               "the mask (box only), and the reverse (mask only)")
    for category in categories:
        typer.echo(f"  {category:8s} box only {figures[f'box_only_pct_{category}']:5.2f}  "
                   f"mask only {figures[f'mask_only_pct_{category}']:5.2f}")
    typer.echo(f"  {'all':8s} box only {figures['box_only_pct']:5.2f}  mask only {figures['mask_only_pct']:5.2f}")
    write_json(json_path, figures)


@bench_app.command("all")
def bench_all(
    out: Annotated[Path, typer.Option(help="folder for bench.json and bench.md")] = Path("docs/bench"),
) -> None:
    """Run the transport, render, model, serve, eval and detect benchmarks; write bench.json and a markdown summary."""
    from fsnet.tools.bench.summary import run_all_benchmarks

    paths = run_all_benchmarks(out, echo=typer.echo)
    typer.echo(f"wrote {', '.join(str(p) for p in paths)}")


@bench_app.command("transport")
def bench_transport(
    frames: Annotated[int, typer.Option(min=10, help="frames in the throughput phase")] = 2000,
    latency_frames: Annotated[int, typer.Option(min=10, help="frames in the paced latency phase")] = 300,
    rate_hz: Annotated[float, typer.Option(min=1.0, help="rate of the latency phase")] = 200.0,
    json_path: JsonOpt = None,
) -> None:
    """Frame messages vs raw zenoh bytes of the same size, publisher and subscriber in two processes."""
    from fsnet.tools.bench.report import write_json
    from fsnet.tools.bench.transport import run_transport_bench

    figures = run_transport_bench(frames=frames, latency_frames=latency_frames, rate_hz=rate_hz)
    typer.echo(f"payload {figures['payload_bytes'] / 1e6:.2f} MB (640x480 RGB-D, 5 objects)")
    typer.echo(f"frame messages : {figures['frames_per_s']:8.0f} frames/s {figures['mb_per_s']:8.0f} MB/s  "
               f"p50 {figures['p50_ms']:.2f} ms  p99 {figures['p99_ms']:.2f} ms  "
               f"({figures['frames_received']}/{figures['frames_sent']} received)")
    typer.echo(f"raw zenoh bytes: {figures['raw_frames_per_s']:8.0f} frames/s {figures['raw_mb_per_s']:8.0f} MB/s  "
               f"p50 {figures['raw_p50_ms']:.2f} ms  p99 {figures['raw_p99_ms']:.2f} ms  "
               f"({figures['raw_received']}/{figures['raw_sent']} received)")
    typer.echo(f"ratio {figures['ratio']:.2f}")
    write_json(json_path, figures)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
