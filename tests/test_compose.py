"""docker-compose.yml cannot run here (no Docker engine): check what can be checked without one.

Every service command must be a valid ``fsnet`` invocation (parsed by the real CLI, not run),
zenoh endpoints must point at the router, ports and health checks must agree, images pinned.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import typer
import yaml

from services.cli import app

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
    assert "ARG TORCH_VERSION=2.13.0" in text


@pytest.mark.skipif(shutil.which("docker") is None or subprocess.run(
    ["docker", "compose", "version"], capture_output=True).returncode != 0, reason="docker compose is not installed")
def test_docker_compose_config_passes():
    from shared.security import generate_keypair

    signing, verify = generate_keypair()
    env = {**os.environ, "FSNET_MODEL_SIGNING_KEY": signing.to_base64(), "FSNET_MODEL_VERIFY_KEY": verify.to_base64()}
    for files in (["docker-compose.yml"], ["docker-compose.yml", "docker-compose.cpu.yml"]):
        args = [a for f in files for a in ("-f", f)]
        out = subprocess.run(["docker", "compose", *args, "config", "-q"], cwd=ROOT, capture_output=True, text=True,
                             env=env)
        assert out.returncode == 0, out.stderr
