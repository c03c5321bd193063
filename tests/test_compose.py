"""docker-compose.yml cannot run here (no Docker engine): check what can be checked without one.

Every service command must be a valid ``fsnet`` invocation (parsed by the real CLI, not run),
zenoh endpoints must point at the router, ports and health checks must agree, images pinned.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import torch
import typer
import yaml

from fsnet.services.cli import app

ROOT = Path(__file__).resolve().parents[1]


class _Loader(yaml.SafeLoader):
    pass


# Compose's `!reset` tag (used by the CPU override) carries no data we check.
_Loader.add_constructor("!reset", lambda loader, node: None)


def load(name: str) -> dict:
    return yaml.load((ROOT / name).read_text(), Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def parse_fsnet(argv: list[str]):
    """Parse an fsnet command line with the real CLI (types, ranges, required flags), without running it."""
    assert argv[0] == "fsnet", argv
    command = typer.main.get_command(app)
    name, args, parent = "fsnet", list(argv[1:]), None
    while hasattr(command, "get_command"):  # a group (typer bundles its own click: no isinstance checks)
        parent = command.context_class(command, info_name=name, parent=parent)
        name, args = args[0], args[1:]
        sub = command.get_command(parent, name)
        assert sub is not None, f"fsnet has no subcommand {name!r}"
        command = sub
    return command.make_context(name, args, parent=parent)


def test_parse_fsnet_rejects_bad_invocations():
    with pytest.raises(Exception, match="No such option"):
        parse_fsnet(["fsnet", "render", "--no-such-flag"])
    with pytest.raises(Exception, match="valid integer"):
        parse_fsnet(["fsnet", "train", "--steps", "many"])
    with pytest.raises(AssertionError):
        parse_fsnet(["fsnet", "teleport"])


COMPOSE = load("docker-compose.yml")
CPU = load("docker-compose.cpu.yml")
FSNET_SERVICES = [name for name, svc in COMPOSE["services"].items() if svc.get("image", "").startswith("fsnet:")]


@pytest.mark.parametrize("name", FSNET_SERVICES)
def test_every_command_is_a_valid_fsnet_invocation(name):
    ctx = parse_fsnet(COMPOSE["services"][name]["command"])
    assert ctx.command.name in {"render", "train", "serve"}
    if name in CPU["services"] and "command" in CPU["services"][name]:
        parse_fsnet(CPU["services"][name]["command"])


def test_the_pipeline_has_its_parts():
    services = COMPOSE["services"]
    assert {"zenohd", "train", "infer"} <= services.keys()
    renders = [n for n in FSNET_SERVICES if services[n]["command"][1] == "render"]
    assert len(renders) >= 2
    # Distinct frame streams: the same master seed with distinct worker indices (or distinct seeds).
    params = [parse_fsnet(services[n]["command"]).params for n in renders]
    streams = {(p["seed"], p["worker"]) for p in params}
    sources = {p["source"] for p in params}
    assert len(streams) == len(renders) and len(sources) == len(renders)


def test_zenoh_endpoints_point_at_the_router_and_images_are_pinned():
    services = COMPOSE["services"]
    router = services["zenohd"]
    image, _, tag = router["image"].partition(":")
    assert image == "eclipse/zenoh" and tag
    import zenoh  # the router's version must match the Python package's (zenoh-python 1.x)

    pkg = __import__("importlib.metadata").metadata.version("eclipse-zenoh")
    assert tag == pkg, f"zenohd {tag} vs eclipse-zenoh {pkg}"
    assert zenoh is not None
    listen = router["command"][router["command"].index("-l") + 1]
    port = listen.rsplit(":", 1)[1]
    assert "--no-multicast-scouting" in router["command"]
    for name in FSNET_SERVICES:
        env = services[name]["environment"]
        assert env["FSNET_ZENOH_CONNECT"] == f"tcp/zenohd:{port}"
        assert env["FSNET_ZENOH_MODE"] == "client"
        assert services[name]["depends_on"]["zenohd"]["condition"] == "service_healthy"
        assert not services[name]["image"].endswith(":latest")


def test_gpu_reservation_and_cpu_override():
    train = COMPOSE["services"]["train"]
    device = train["deploy"]["resources"]["reservations"]["devices"][0]
    assert device["driver"] == "nvidia" and device["capabilities"] == ["gpu"]
    assert "deploy" in CPU["services"]["train"] and CPU["services"]["train"]["deploy"] is None  # !reset
    cpu_train = parse_fsnet(CPU["services"]["train"]["command"])
    assert cpu_train.params["preset"] == "cpu" and cpu_train.params["device"] == "cpu"
    for name in FSNET_SERVICES:
        if COMPOSE["services"][name]["command"][1] == "render":
            caps = COMPOSE["services"][name]["environment"]["NVIDIA_DRIVER_CAPABILITIES"]
            assert "graphics" in caps.split(",")


def test_ports_and_health_checks_agree():
    infer = COMPOSE["services"]["infer"]
    serve = parse_fsnet(infer["command"])
    port = serve.params["port"]
    assert f"{port}:{port}" in infer["ports"] and serve.params["host"] == "0.0.0.0"
    health = " ".join(infer["healthcheck"]["test"])
    assert f"127.0.0.1:{port}/v2/health/ready" in health
    assert serve.params["subscribe"] == "fsnet/frames/**"


def test_inference_waits_for_the_run_folder_it_serves():
    from fsnet.shared.train.loop import TRAIN_CONFIG_JSON

    services = COMPOSE["services"]
    assert services["infer"]["depends_on"]["train"]["condition"] == "service_healthy"
    for command in (services["train"]["command"], CPU["services"]["train"]["command"]):
        run = parse_fsnet(command).params["out"]
        assert parse_fsnet(services["infer"]["command"]).params["checkpoint"] == run
    assert services["train"]["healthcheck"]["test"] == ["CMD", "test", "-f", str(run / TRAIN_CONFIG_JSON)]


def test_model_announcements_are_signed_with_keys_from_the_env_file():
    services = COMPOSE["services"]
    assert services["train"]["environment"]["FSNET_MODEL_SIGNING_KEY"].startswith("${FSNET_MODEL_SIGNING_KEY:?")
    assert services["infer"]["environment"]["FSNET_MODEL_VERIFY_KEY"].startswith("${FSNET_MODEL_VERIFY_KEY:?")
    assert "allow-unsigned-models" not in " ".join(services["infer"]["command"])
    for name in FSNET_SERVICES:  # the private key reaches the trainer alone
        if name != "train":
            assert "FSNET_MODEL_SIGNING_KEY" not in services[name]["environment"]


def test_dockerfile_is_non_root_and_installs_from_pyproject():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert "USER fsnet" in text and "pyproject.toml" in text and "torch==${TORCH_VERSION}" in text
    assert "torchvision==${TORCHVISION_VERSION}" in text
    makefile = (ROOT / "Makefile").read_text()
    for name in ("TORCH_VERSION", "TORCHVISION_VERSION"):  # the image installs the pair `make` installs
        pinned = re.search(rf"^{name} := (\S+)$", makefile, re.M).group(1)
        assert f"ARG {name}={pinned}" in text, name


@pytest.mark.skipif(shutil.which("docker") is None or subprocess.run(
    ["docker", "compose", "version"], capture_output=True).returncode != 0, reason="docker compose is not installed")
def test_docker_compose_config_passes():
    from fsnet.shared.security import generate_keypair

    signing, verify = generate_keypair()
    env = {**os.environ, "FSNET_MODEL_SIGNING_KEY": signing.to_base64(), "FSNET_MODEL_VERIFY_KEY": verify.to_base64()}
    for files in (["docker-compose.yml"], ["docker-compose.yml", "docker-compose.cpu.yml"]):
        args = [a for f in files for a in ("-f", f)]
        out = subprocess.run(["docker", "compose", *args, "config", "-q"], cwd=ROOT, capture_output=True, text=True,
                             env=env)
        assert out.returncode == 0, out.stderr


# --- the services started as compose starts them ----------------------------------------------------------
# No Docker engine here: each fsnet service's command runs as a plain process with the environment compose
# gives it (the image's ENV, then the service's `environment`, `${VAR:?}` resolved from a fresh key pair),
# changed only where this machine differs from the compose network: the zenohd host becomes a test router on
# a free loopback port, volume mount points become folders under tmp, and the published 0.0.0.0 port of the
# inference service becomes 127.0.0.1 on a free port (a test binds nothing beyond loopback).

_VARIABLE = re.compile(r"\$\{(\w+):\?[^}]*\}")


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stack_services() -> dict[str, dict]:
    """The fsnet services of the stack this machine would run: the CPU override merged without CUDA.

    The override sets only `command` and `deploy`, which compose replaces (not merges): a shallow merge is exact.
    """
    if torch.cuda.is_available():
        return {name: COMPOSE["services"][name] for name in FSNET_SERVICES}
    return {name: {**COMPOSE["services"][name], **CPU["services"].get(name, {})} for name in FSNET_SERVICES}


def image_env() -> dict[str, str]:
    """The ENV the Dockerfile bakes into the image (every service runs with it under its own environment)."""
    text = (ROOT / "docker" / "Dockerfile").read_text().replace("\\\n", " ")
    words = [w for line in text.splitlines() if line.startswith("ENV ") for w in shlex.split(line[4:])]
    return dict(w.split("=", 1) for w in words)


class Stack:
    """Processes started in compose's order, each logging to its own file; stopped with terminate, then kill."""

    def __init__(self, root: Path, dotenv: dict[str, str]):
        self.root, self.dotenv = root, dotenv
        self.home = root / "home"  # the image's WORKDIR: a fresh home, not the checkout
        self.home.mkdir()
        router = COMPOSE["services"]["zenohd"]["command"]
        self.router_port = router[router.index("-l") + 1].rsplit(":", 1)[1]
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.http_port = free_tcp_port()
        self.procs: dict[str, subprocess.Popen] = {}

    def host_path(self, word: str, service: dict) -> str:
        """A path inside one of the service's volume mount points, moved under the test folder."""
        for volume in service.get("volumes", []):
            mount = volume.split(":")[1]
            if word == mount or word.startswith(mount + "/"):
                return str(self.root / word.lstrip("/"))
        return word

    def argv(self, service: dict, command: list[str]) -> list[str]:
        argv = [self.host_path(w, service) for w in command]
        if "--host" in argv:  # the published port: loopback and a free port here (compose maps 8000:8000)
            argv[argv.index("--host") + 1] = "127.0.0.1"
            argv[argv.index("--port") + 1] = str(self.http_port)
        return argv

    def env(self, service: dict) -> dict[str, str]:
        env = {**image_env(), "HOME": str(self.home), "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
        if "PYTHONPATH" in os.environ:  # the project as this interpreter imports it (installed, in the image)
            env["PYTHONPATH"] = os.environ["PYTHONPATH"]
        for key, value in service.get("environment", {}).items():
            value = _VARIABLE.sub(lambda m: self.dotenv[m.group(1)], str(value))  # `:?`: unset is an error
            env[key] = value.replace(f"tcp/zenohd:{self.router_port}", self.endpoint)
        return env

    def start(self, name: str, argv: list[str], env: dict[str, str]) -> None:
        with open(self.log_path(name), "w") as log:
            self.procs[name] = subprocess.Popen(argv, env=env, cwd=self.home, stdout=log, stderr=subprocess.STDOUT,
                                                start_new_session=True)

    def log_path(self, name: str) -> Path:
        return self.root / f"{name}.log"

    def log(self, name: str) -> str:
        return self.log_path(name).read_text(errors="replace")

    def wait_for(self, name: str, what: str, ready, timeout_s: float) -> None:
        """Poll ``ready()`` until true; fail early, with the log, if the process exits."""
        deadline = time.monotonic() + timeout_s
        while not ready():
            proc = self.procs.get(name)
            assert proc is None or proc.poll() is None, f"{name} exited ({proc.returncode}):\n{self.log(name)[-3000:]}"
            assert time.monotonic() < deadline, f"{name}: no {what} in {timeout_s:.0f} s:\n{self.log(name)[-3000:]}"
            time.sleep(0.25)

    def healthy(self, name: str, service: dict) -> bool:
        """Run the service's healthcheck command as compose would inside its container."""
        kind, *argv = service["healthcheck"]["test"]
        assert kind == "CMD", kind
        return subprocess.run(self.argv(service, argv), env=self.env(service), cwd=self.home,
                              capture_output=True).returncode == 0

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from fsnet.shared.messages.keys import FRAMES_ALL
    from fsnet.shared.security import generate_keypair
    from fsnet.shared.transport import ZenohSettings, open_session

    signing, verify = generate_keypair()
    stack = Stack(tmp_path_factory.mktemp("compose"),
                  {"FSNET_MODEL_SIGNING_KEY": signing.to_base64(), "FSNET_MODEL_VERIFY_KEY": verify.to_base64()})
    services = stack_services()
    try:
        # zenohd's image is not here: `fsnet router` stands in, and "listening" stands for its REST healthcheck.
        stack.start("zenohd", ["fsnet", "router", "--zenoh-listen", stack.endpoint],
                    stack.env({}))
        stack.wait_for("zenohd", "'router listening'", lambda: "router listening" in stack.log("zenohd"), 60)
        with open_session(ZenohSettings(zenoh_mode="client", zenoh_connect=[stack.endpoint])) as session:
            stack.frame_keys = set()
            subscriber = session.declare_subscriber(FRAMES_ALL, lambda s: stack.frame_keys.add(str(s.key_expr)))
            for name, service in services.items():
                for dep, how in service["depends_on"].items():
                    if how["condition"] == "service_healthy" and dep != "zenohd":
                        stack.wait_for(dep, "healthcheck pass", lambda d=dep: stack.healthy(d, services[d]), 120)
                stack.start(name, stack.argv(service, service["command"]), stack.env(service))
            yield stack
            subscriber.undeclare()
    finally:
        stack.stop()


@pytest.mark.slow
def test_renderers_publish_their_frames(stack):
    renders = {n: s for n, s in stack_services().items() if s["command"][1] == "render"}
    for name, service in renders.items():
        key = f"fsnet/frames/{parse_fsnet(service['command']).params['source']}"
        stack.wait_for(name, f"frame on {key}", lambda k=key: k in stack.frame_keys, 90)


@pytest.mark.slow
def test_trainer_steps_on_the_rendered_frames(stack):
    steps = parse_fsnet(stack_services()["train"]["command"]).params["steps"]
    first_step = re.compile(rf" [1-9]\d*/{steps} \[")  # its progress bar: frames arrived and a step was taken
    stack.wait_for("train", "training step", lambda: first_step.search(stack.log("train")), 150)


@pytest.mark.slow
def test_inference_service_is_live(stack):
    url = f"http://127.0.0.1:{stack.http_port}/v2/health/live"

    def live() -> bool:
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                return json.load(response) == {"live": True}
        except OSError:
            return False

    stack.wait_for("infer", f"answer on {url}", live, 90)
    assert all(proc.poll() is None for proc in stack.procs.values()), "a service exited"
