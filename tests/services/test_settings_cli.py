"""Every setting of every ``fsnet`` command reaches its settings object through its flag and through its
``FSNET_*`` variable, and ``--help`` names both (services/settings_cli.py generates the flags)."""

from __future__ import annotations

import re
from typing import Any

import pytest
from pydantic.fields import FieldInfo
from typer.testing import CliRunner

from fsnet.services.cli import app
from fsnet.services.settings_cli import (
    SettingsCommand,
    choices,
    cli_type,
    field_default,
    flag_name,
    registered_commands,
)
from fsnet.shared.security import generate_keypair
from fsnet.shared.settings import env_var

COMMANDS: dict[str, SettingsCommand] = registered_commands(app)

#: Values for fields a generic value cannot satisfy (paths that must exist, keys, key expressions), as
#: (flag/variable text, expected value), by field name or ``command.field``; a list of texts is a repeatable
#: flag (comma-joined in the variable). Built in a fixture: some are temporary files.


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> dict[str, tuple[Any, Any]]:
    root = tmp_path_factory.mktemp("settings")
    for name in ("data_a", "data_b", "val", "meshes", "ckpt"):
        (root / name).mkdir()
    (root / "zenoh.json5").write_text("{}")
    (root / "categories.json").write_text('{"1": "can"}')
    nocs = root / "nocs"
    for folder in ("CAMERA/val", "Real/test"):
        (nocs / folder).mkdir(parents=True)
    BASE_ENV["convert nocs"] = {"FSNET_NOCS_SRC": str(nocs), "FSNET_NOCS_OUT": str(root / "nocs-out")}
    verify = generate_keypair()[1].to_base64()
    return {
        "out": (str(root / "out"), root / "out"),
        "data": ([str(root / "data_a"), str(root / "data_b")], [root / "data_a", root / "data_b"]),
        "val_data": (str(root / "val"), root / "val"),
        "init_from": (str(root / "ckpt"), root / "ckpt"),
        "gate_data": (str(root / "val"), root / "val"),
        "gate_baseline": (str(root / "ckpt"), root / "ckpt"),
        "checkpoint": (str(root / "ckpt"), root / "ckpt"),
        "meshes": (str(root / "meshes"), root / "meshes"),
        "runs_dir": (str(root / "runs"), root / "runs"),
        "models_dir": (str(root / "models"), root / "models"),
        "zenoh_config": (str(root / "zenoh.json5"), root / "zenoh.json5"),
        "category_map": (str(root / "categories.json"), root / "categories.json"),
        "detector": (str(root / "ckpt"), str(root / "ckpt")),
        "first_stage": (str(root / "ckpt"), root / "ckpt"),
        "zenoh_connect": (["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"], ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"]),
        "zenoh_listen": (["tcp/127.0.0.1:7003"], ["tcp/127.0.0.1:7003"]),
        "up.zenoh_listen": ("tcp/127.0.0.1:7004", "tcp/127.0.0.1:7004"),  # the one router endpoint
        "run_dir": (str(root / "up"), root / "up"),
        "subscribe": ("fsnet/frames/cam9", "fsnet/frames/cam9"),
        "categories": ("mug,can", ("mug", "can")),
        "convert nocs.src": (str(nocs), nocs),
        "export.checkpoint": (str(root / "ckpt"), str(root / "ckpt")),
        "convert nocs.sets": ("camera_val,real_test", ("camera_val", "real_test")),
        "source": ("cam-9", "cam-9"),
        "model_name": ("shelf", "shelf"),
        "host": ("0.0.0.0", "0.0.0.0"),
        "device": ("cpu", "cpu"),
        "model_verify_key": (verify, verify),
        "fx": ("500", 500.0), "fy": ("510", 510.0), "cx": ("300", 300.0), "cy": ("250", 250.0),
        "ros_namespace": ("/robot1", "/robot1"),
        "ros_depth_topic": ("/cam/depth/image_rect_raw", "/cam/depth/image_rect_raw"),
        "ros_color_topic": ("/cam/color/image_rect", "/cam/color/image_rect"),
        "ros_camera_info_topic": ("/cam/depth/camera_info", "/cam/depth/camera_info"),
        "ros_camera_id": ("wrist", "wrist"),
        "ros_detections_topic": ("/perception/poses", "/perception/poses"),
        "replay.scene": (["1", "3"], [1, 3]),
    }


#: Settings every run of a command needs besides the one under test (the trainer needs a source of data;
#: ``convert nocs`` gets a NOCS folder from the ``samples`` fixture).
BASE_ENV = {"train": {"FSNET_SUBSCRIBE": "fsnet/frames/**"}, "dataset": {"FSNET_OUT": "unused-dataset"},
            "train-detector": {"FSNET_DATA": "."}, "export": {"FSNET_OUT": "unused-export"}}
#: Arguments a command needs besides the flag under test (``fsnet replay``'s folder: the command never runs).
BASE_ARGS = {"replay": ["unused-folder"]}


def _bounds(info: FieldInfo) -> tuple[float, float]:
    low, high = -float("inf"), float("inf")
    for m in info.metadata:
        low = max(low, getattr(m, "ge", getattr(m, "gt", low)))
        high = min(high, getattr(m, "le", getattr(m, "lt", high)))
    return low, high


def generic_sample(info: FieldInfo) -> tuple[Any, Any] | None:
    """A valid value other than the default for a bool, a choice or a number, from the field itself."""
    default, kind = field_default(info), cli_type(info)
    if options := choices(info):
        other = next(o for o in options if o != str(default))
        return other, other
    if kind is bool:
        return (not default), (not default)
    if kind in (int, float):
        low, high = _bounds(info)
        start = default if isinstance(default, int | float) else max(low, 1)
        steps = (start + 1, low + 1) if kind is int else (start + 0.5, start * 1.5, (low + high) / 2)
        for candidate in steps:
            value = kind(candidate)
            if low <= value <= high and value != default and not (value == low and _strict_low(info)):
                return str(value), value
    return None


def _strict_low(info: FieldInfo) -> bool:
    return any(hasattr(m, "gt") for m in info.metadata)


def cases() -> list[tuple[str, str]]:
    return [(command, name) for command, sc in sorted(COMMANDS.items()) for name in sc.flag_fields()]


def test_the_settings_commands_are_found():
    assert {"render", "dataset", "train", "serve", "watch", "router"} <= COMMANDS.keys()


def _invoke(command: str, args: list[str], env: dict[str, str], monkeypatch) -> Any:
    captured: list[Any] = []
    monkeypatch.setattr(COMMANDS[command], "run", lambda settings, **_: captured.append(settings))
    result = CliRunner().invoke(app, [*command.split(), *BASE_ARGS.get(command, []), *args],
                                env={**BASE_ENV.get(command, {}), **env})
    assert result.exit_code == 0, f"fsnet {command} {' '.join(args)} with {env}: {result.output}"
    assert len(captured) == 1
    return captured[0]


@pytest.mark.parametrize(("command", "name"), cases(), ids=[f"{c}-{n}" for c, n in cases()])
def test_each_setting_reaches_the_command_by_flag_and_by_variable(command, name, samples, clean_fsnet_env, monkeypatch):
    sc = COMMANDS[command]
    info = sc.flag_fields()[name]
    sample = samples.get(f"{command}.{name}") or samples.get(name) or generic_sample(info)
    assert sample is not None, f"no sample value for {command} {name}: add one to samples()"
    text, expected = sample
    if isinstance(text, bool):
        args = [flag_name(name) if text else "--no-" + name.replace("_", "-")]
        env_text = str(text).lower()
    elif isinstance(text, list):
        args = [a for t in text for a in (flag_name(name), t)]
        env_text = ",".join(text)
    else:
        args, env_text = [flag_name(name), text], text
    by_flag = _invoke(command, args, {}, monkeypatch)
    by_variable = _invoke(command, [], {env_var(sc.settings, name): env_text}, monkeypatch)
    assert getattr(by_flag, name) == expected
    assert getattr(by_variable, name) == expected
    assert expected != field_default(info)  # the sample proves something


def test_a_flag_wins_over_its_variable(clean_fsnet_env, monkeypatch):
    settings = _invoke("serve", ["--port", "9001"], {"FSNET_PORT": "9002", "FSNET_MAX_BATCH": "7"}, monkeypatch)
    assert (settings.port, settings.max_batch) == (9001, 7)


def test_a_bad_flag_and_a_bad_variable_give_the_same_error(clean_fsnet_env):
    by_flag = CliRunner().invoke(app, ["serve", "--port", "0"])
    by_variable = CliRunner().invoke(app, ["serve"], env={"FSNET_PORT": "0"})
    assert by_flag.exit_code == by_variable.exit_code == 2
    assert "invalid setting port (FSNET_PORT) = " in by_flag.output
    assert by_flag.output.replace("'0'", "0") == by_variable.output.replace("'0'", "0")


def test_an_error_names_the_commands_own_variable(clean_fsnet_env):
    result = CliRunner().invoke(app, ["up"], env={"FSNET_UP_PORT": "0"})
    assert result.exit_code == 2 and "invalid setting port (FSNET_UP_PORT) = '0'" in result.output


def test_a_required_setting_given_neither_way_is_named(clean_fsnet_env):
    result = CliRunner().invoke(app, ["dataset"])
    assert result.exit_code == 2 and "setting out (FSNET_OUT) is required" in result.output


def _help(command: str) -> str:
    result = CliRunner().invoke(app, [*command.split(), "--help"], env={"COLUMNS": "200"}, terminal_width=200)
    assert result.exit_code == 0, result.output
    return re.sub(r"[\s│]+", " ", result.output)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_names_every_flag_its_variable_and_its_default(command):
    sc, text = COMMANDS[command], _help(command)
    for name in sc.flag_fields():
        assert flag_name(name) in text, f"{command} --help lacks {flag_name(name)}"
        assert env_var(sc.settings, name) in text, f"{command} --help lacks {env_var(sc.settings, name)}"
    for name in sc.env_only_fields():
        assert env_var(sc.settings, name) in text and flag_name(name) not in text


def test_help_shows_defaults_and_ranges_from_the_model():
    text = _help("serve")
    assert "env FSNET_PORT; default 8000; ≥ 1 and ≤ 65535" in text
    assert "--watch --no-watch" in text and "env FSNET_WATCH; default on" in text
    assert "FSNET_API_KEY" in text and "--api-key" not in text  # a secret is environment only


def test_secrets_get_no_flag():
    assert "api_key" in COMMANDS["serve"].env_only_fields()
    assert "model_signing_key" in COMMANDS["train"].env_only_fields()


def test_router_mode_is_fixed_and_its_listen_default_is_the_router_endpoint(clean_fsnet_env, monkeypatch):
    assert "zenoh_mode" not in COMMANDS["router"].flag_fields()
    settings = _invoke("router", [], {}, monkeypatch)
    assert settings.zenoh_mode == "router" and settings.zenoh_listen == ["tcp/127.0.0.1:7447"]
    settings = _invoke("router", [], {"FSNET_ZENOH_LISTEN": "tcp/127.0.0.1:7999"}, monkeypatch)
    assert settings.zenoh_listen == ["tcp/127.0.0.1:7999"]

