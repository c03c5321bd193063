"""``fsnet up``: the whole pipeline on this machine, as child processes, the same topology as docker compose.

    router (zenoh, tcp/127.0.0.1:7447) <- render-0..N-1 (frames) -> train (checkpoints, announcements)
                                        -> serve (HTTP :8000, streaming inference, poses)

Like cli.py this module is composition, not a service: it knows every service's command line and
imports none of them. Children run under fsnet.shared.pipeline.supervisor (none outlives ``fsnet up``).
"""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import SettingsConfigDict

from fsnet.shared.default_model import DEFAULT_DETECTOR_DIR, DEFAULT_MODEL_DIR
from fsnet.shared.messages.frame import decode_frame
from fsnet.shared.messages.keys import FRAMES_ALL, MODELS_ALL, POSES_ALL
from fsnet.shared.messages.model import decode_model_announcement
from fsnet.shared.messages.pose import decode_pose_estimate
from fsnet.shared.pipeline.signals import stop_event_on_signals
from fsnet.shared.pipeline.status import PipelineStatus
from fsnet.shared.pipeline.supervisor import Supervisor
from fsnet.shared.security import generate_keypair
from fsnet.shared.settings import FsnetSettings
from fsnet.shared.train.promotion_log import PROMOTED_DIR
from fsnet.shared.transport.session import open_session
from fsnet.shared.transport.settings import ROUTER_ENDPOINT, ZenohSettings, check_endpoint
from fsnet.shared.transport.subscribers import DecodingSubscriber

log = logging.getLogger(__name__)

MAX_RESTARTS = 3


class UpSettings(FsnetSettings):
    """What ``fsnet up`` starts (its flags, services/settings_cli.py); :func:`child_commands` turns it into
    command lines."""

    zenoh_listen: str = Field(default=ROUTER_ENDPOINT, description="endpoint of the zenoh router")
    workers: int = Field(default=2, ge=1, le=16, description="render workers")
    fps: float = Field(default=2.0, ge=0.1, le=1000.0, description="frames per second per render worker")
    run_dir: Path = Field(default=Path("runs/up"), description="run folder of the trainer")
    preset: Literal["cpu", "paper"] = Field(default="cpu", description="network preset")
    steps: int | None = Field(default=None, ge=1, description="train this many more steps, then stop")
    minutes: float | None = Field(default=None, ge=0.1, description="stop after this many minutes")
    host: str = Field(default="127.0.0.1", min_length=1, description="address of the inference service")
    port: int = Field(default=8000, ge=1, le=65535, description="port of the inference service")
    from_scratch: bool = Field(default=False, description="train from random weights, not the default model")
    checkpoint_every: int = Field(default=50, ge=1, description="trainer steps between checkpoints")
    batch_size: int | None = Field(default=None, ge=1, description="trainer batch (default: the preset's)")
    width: int | None = Field(default=None, ge=16, le=4096,
                              description="render width, intrinsics scaled (default: the renderers')")
    height: int | None = Field(default=None, ge=16, le=4096, description="render height (default: the renderers')")
    seed: int = Field(default=0, ge=0, lt=2 ** 32, description="master seed of the render workers and the trainer")
    gate_scenes: int = Field(default=16, ge=0, le=1000, description=(
        "scenes (2 views each) of the fixed validation set rendered at start for gated promotion "
        "(docs/training.md); 0: no gate, every checkpoint is served"))

    # Its own variables (FSNET_UP_STEPS, ...): the children inherit the environment, and FSNET_STEPS or
    # FSNET_ZENOH_LISTEN mean something else to them.
    model_config = SettingsConfigDict(env_prefix="FSNET_UP_")

    @property
    def gate_dir(self) -> Path:
        return self.run_dir / "gate-data"

    @property
    def promoted_dir(self) -> Path:
        return self.run_dir / PROMOTED_DIR

    @field_validator("zenoh_listen")
    @classmethod
    def _router_endpoint(cls, value: str) -> str:
        return check_endpoint(value)

    def fsnet(self) -> list[str]:
        return [sys.executable, "-m", "fsnet.services"]

    def resolution(self) -> list[str]:
        """The render flags of the resolution, when one is set (the renderers' default otherwise)."""
        return [*(["--width", str(self.width)] if self.width else []),
                *(["--height", str(self.height)] if self.height else [])]

    def zenoh_client(self) -> list[str]:
        return ["--zenoh-mode", "client", "--zenoh-connect", self.zenoh_listen]


def newest_checkpoint(run_dir: Path) -> Path | None:
    # Imported here: the checkpoint module loads torch, and `fsnet --help` loads this module for UpSettings.
    from fsnet.shared.train.checkpoint import latest_checkpoint

    return latest_checkpoint(run_dir)


def trained_steps(run_dir: Path) -> int:
    """The step of a run's newest checkpoint, 0 for a new run."""
    from fsnet.shared.train.checkpoint import recorded_step

    return recorded_step(newest_checkpoint(run_dir))


def child_commands(plan: UpSettings, target_steps: int) -> dict[str, list[str]]:
    """The command line of every child, by name, in start order."""
    from fsnet.shared.model.checkpoint import MODEL_WEIGHTS  # torch: not at `fsnet --help`

    fsnet = plan.fsnet()
    commands = {"router": [*fsnet, "router", "--zenoh-listen", plan.zenoh_listen]}
    for i in range(plan.workers):
        # One master seed, a distinct worker index each: distinct frame streams by construction.
        commands[f"render-{i}"] = [*fsnet, "render", "--source", f"render-{i}", "--seed", str(plan.seed),
                                   "--worker", str(i), "--fps", str(plan.fps), *plan.resolution(),
                                   *plan.zenoh_client()]
    train = [*fsnet, "train", "--preset", plan.preset, "--out", str(plan.run_dir), "--subscribe", FRAMES_ALL,
             "--steps", str(target_steps), "--checkpoint-every", str(plan.checkpoint_every), "--resume",
             "--seed", str(plan.seed), "--torch-threads", "1", "--announce-grace-s", "2", *plan.zenoh_client()]
    if plan.batch_size:
        train += ["--batch-size", str(plan.batch_size)]
    if not plan.from_scratch and (DEFAULT_MODEL_DIR / MODEL_WEIGHTS).is_file():
        train += ["--init-from", str(DEFAULT_MODEL_DIR)]
    serve = [*fsnet, "serve", "--host", plan.host, "--port", str(plan.port), "--subscribe", FRAMES_ALL,
             "--torch-threads", "1", *plan.zenoh_client()]
    if (DEFAULT_DETECTOR_DIR / MODEL_WEIGHTS).is_file():  # the rendered frames are then posed as a camera's are
        serve += ["--stream-boxes", "detector"]
    if plan.gate_scenes:
        # The server serves <run>/promoted only (the default model until a checkpoint beats it), and that
        # model is the gate's bar, from scratch or not; with no model yet, the first checkpoint is promoted.
        train += ["--gate-data", str(plan.gate_dir)]
        if any((d / MODEL_WEIGHTS).is_file() for d in (plan.promoted_dir, DEFAULT_MODEL_DIR)):
            train += ["--gate-baseline", str(plan.promoted_dir)]
        serve += ["--checkpoint", str(plan.promoted_dir)]
    commands["train"] = train
    commands["serve"] = serve
    return commands


def seed_promoted(plan: UpSettings) -> None:
    """``<run>/promoted`` starts as the default model, the one servers serve before any promotion."""
    from fsnet.shared.model.checkpoint import MODEL_WEIGHTS
    from fsnet.shared.train.promotion import copy_model

    plan.promoted_dir.mkdir(parents=True, exist_ok=True)
    if not (plan.promoted_dir / MODEL_WEIGHTS).is_file() and (DEFAULT_MODEL_DIR / MODEL_WEIGHTS).is_file():
        copy_model(DEFAULT_MODEL_DIR, plan.promoted_dir)


def gate_data_command(plan: UpSettings) -> list[str]:
    """Renders the gate's validation set: test-split instances, a seed of its own (resumable, so a rerun of
    ``fsnet up`` reuses it)."""
    return [*plan.fsnet(), "dataset", "--out", str(plan.gate_dir), "--split", "test", "--scenes",
            str(plan.gate_scenes), "--frames-per-scene", "2", "--seed", str((plan.seed + 7919) % 2**32),
            *plan.resolution()]


def wait_for_port(endpoint: str, timeout_s: float) -> bool:
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.1)
    return False


def run_up(plan: UpSettings, echo=print) -> int:
    """Start everything, print a status line every second, stop cleanly; returns the exit code."""
    stop = stop_event_on_signals()
    target = trained_steps(plan.run_dir) + plan.steps if plan.steps is not None else 10**9
    commands = child_commands(plan, target)
    logs = plan.run_dir / "logs"
    deadline = time.monotonic() + 60 * plan.minutes if plan.minutes is not None else None
    status = PipelineStatus(run_dir=plan.run_dir)
    echo(f"fsnet up: zenoh router {plan.zenoh_listen}, {plan.workers} render worker(s), trainer, inference")
    echo(f"  OpenAPI page   http://{plan.host}:{plan.port}/docs")
    echo(f"  pose stream    fsnet watch --zenoh-mode client --zenoh-connect {plan.zenoh_listen}")
    echo(f"  run folder     {plan.run_dir}  (logs in {logs})")
    code = 0
    # A signing key pair for this run only: the trainer signs its announcements, the server verifies them.
    signing, verify = generate_keypair()
    keys = {"train": {"FSNET_MODEL_SIGNING_KEY": signing.to_base64()},
            "serve": {"FSNET_MODEL_VERIFY_KEY": verify.to_base64()}}
    if plan.gate_scenes:
        if not render_gate_data(plan, logs, echo):
            return 2
        seed_promoted(plan)
    with Supervisor(log_dir=logs) as sup:
        sup.start("router", commands["router"])
        if not wait_for_port(plan.zenoh_listen, 20):
            echo(f"error: the zenoh router did not open {plan.zenoh_listen}; see {logs / 'router.log'}")
            return 2
        for name, argv in commands.items():
            if name != "router":
                sup.start(name, argv, keys.get(name))
        client = ZenohSettings(zenoh_mode="client", zenoh_connect=[plan.zenoh_listen])
        with open_session(client) as session, \
                DecodingSubscriber(session, FRAMES_ALL, decode_frame, lambda f, s: status.on_frame(f.meta)), \
                DecodingSubscriber(session, POSES_ALL, decode_pose_estimate, lambda p, s: status.on_pose(p)), \
                DecodingSubscriber(session, MODELS_ALL, decode_model_announcement, lambda m, s: status.on_model(m)):
            last_line = 0.0
            while not stop.wait(1.0):
                if deadline is not None and time.monotonic() > deadline:
                    echo(f"fsnet up: {plan.minutes:g} minute budget reached")
                    break
                exited = sup.exited()
                if exited.get("train") == 0:
                    echo(f"fsnet up: training reached step {target}")
                    break
                if "router" in exited:
                    echo(f"error: the zenoh router exited ({exited['router']}); see {logs / 'router.log'}")
                    code = 1
                    break
                if not _restart_failed(sup, commands, keys, exited, echo):
                    code = 1
                    break
                now = time.monotonic()
                if now - last_line >= (1.0 if sys.stdout.isatty() else 10.0):
                    echo(status.snapshot().line())
                    last_line = now
        echo("fsnet up: stopping ...")
        codes = sup.stop_all(timeout_s=15.0)
    echo("fsnet up: stopped " + ", ".join(f"{n} ({c})" for n, c in codes.items()))
    latest = newest_checkpoint(plan.run_dir)
    echo(f"fsnet up: last checkpoint {latest if latest else '-'}")
    return code


def render_gate_data(plan: UpSettings, logs: Path, echo) -> bool:
    echo(f"fsnet up: rendering the promotion gate's validation set ({plan.gate_scenes} scenes) in {plan.gate_dir}")
    logs.mkdir(parents=True, exist_ok=True)
    with open(logs / "gate-data.log", "w") as log_file:
        code = subprocess.run(gate_data_command(plan), stdout=log_file, stderr=subprocess.STDOUT).returncode
    if code != 0:
        echo(f"error: rendering the gate's validation set failed ({code}); see {logs / 'gate-data.log'}")
    return code == 0


def _restart_failed(sup: Supervisor, commands: dict[str, list[str]], keys: dict[str, dict[str, str]],
                    exited: dict[str, int], echo) -> bool:
    """Restart children that died (a trainer resumes from its last checkpoint); False once one gives up."""
    for name, code in exited.items():
        child = sup.children[name]
        if child.restarts >= MAX_RESTARTS:
            echo(f"error: {name} exited ({code}) {MAX_RESTARTS + 1} times; see {child.log_path}")
            return False
        echo(f"fsnet up: {name} exited ({code}); restarting it")
        sup.start(name, commands[name], keys.get(name))
    return True
