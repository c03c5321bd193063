"""Real zenoh sessions on loopback: a listening peer and a connecting peer exchange frames."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zenoh

from fsnet.shared.messages import Frame, decode_frame, encode_frame
from fsnet.shared.messages.keys import frames_key
from fsnet.shared.settings import SettingsError, load_settings
from fsnet.shared.transport import FRAMES_QOS, DecodingSubscriber, ZenohSettings, declare_publisher, open_session
from fsnet.shared.transport.session import zenoh_config
from fsnet.tools.bench.transport import synthetic_frame


def wait_until(predicate, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_frame_crosses_two_sessions_over_loopback(session_pair):
    listener, connector = session_pair
    received: list[Frame] = []
    done = threading.Event()

    def on_frame(frame: Frame, sample: zenoh.Sample) -> None:
        received.append(frame)
        if len(received) == 3:
            done.set()

    key = frames_key("render-0")
    with DecodingSubscriber(connector, key, decode_frame, on_frame) as sub:
        publisher = declare_publisher(listener, key, FRAMES_QOS)
        assert wait_until(lambda: publisher.matching_status.matching)
        sent = synthetic_frame(seed=3)
        for seq in range(3):
            meta = sent.meta.model_copy(update={"seq": seq})
            publisher.put(encode_frame(Frame(meta, sent.rgb, sent.depth, sent.mask)))
        assert done.wait(10), f"received {len(received)} frames, stats {sub.stats.snapshot()}"
        publisher.undeclare()
    assert [f.meta.seq for f in received] == [0, 1, 2]  # reliable and in order
    assert np.array_equal(received[-1].depth, sent.depth)
    assert received[-1].meta.objects == sent.meta.objects
    assert sub.stats.snapshot() == {"received": 3, "decoded": 3, "handler_errors": 0}


def test_malformed_and_wrong_version_payloads_are_counted_not_fatal(session_pair, caplog):
    listener, connector = session_pair
    good: list[int] = []
    key = frames_key("render-1")
    with DecodingSubscriber(connector, key, decode_frame, lambda f, s: good.append(f.meta.seq)) as sub:
        publisher = declare_publisher(listener, key, FRAMES_QOS)
        assert wait_until(lambda: publisher.matching_status.matching)
        frame = synthetic_frame()
        wrong_version = bytes(encode_frame(frame)).replace(b'"schema_version":1', b'"schema_version":9', 1)
        for payload in (b"garbage-garbage", wrong_version, b"", encode_frame(frame)):
            publisher.put(payload)
        assert wait_until(lambda: sub.stats.received == 4)
        publisher.undeclare()
    stats = sub.stats.snapshot()
    assert good == [0]
    assert stats["rejected_magic"] == 1 and stats["rejected_schema_version"] == 1
    assert stats["rejected_truncated"] == 1 and stats["decoded"] == 1
    assert "rejected payload" in caplog.text


def test_handler_exceptions_are_counted(session_pair):
    listener, connector = session_pair
    key = frames_key("render-2")

    def broken(frame: Frame, sample: zenoh.Sample) -> None:
        raise RuntimeError("handler bug")

    with DecodingSubscriber(connector, key, decode_frame, broken) as sub:
        publisher = declare_publisher(listener, key, FRAMES_QOS)
        assert wait_until(lambda: publisher.matching_status.matching)
        publisher.put(encode_frame(synthetic_frame()))
        assert wait_until(lambda: sub.stats.handler_errors == 1)
        publisher.undeclare()


def test_settings_from_environment_and_overrides(clean_fsnet_env):
    clean_fsnet_env.setenv("FSNET_ZENOH_CONNECT", "tcp/127.0.0.1:7447, tcp/[::1]:7448")
    clean_fsnet_env.setenv("FSNET_ZENOH_MODE", "client")
    s = load_settings(ZenohSettings)
    assert s.zenoh_connect == ["tcp/127.0.0.1:7447", "tcp/[::1]:7448"]
    assert s.zenoh_mode == "client" and s.zenoh_multicast_scouting is False
    # CLI flags win over the environment; a flag left out (None) falls back to it.
    s = load_settings(ZenohSettings, zenoh_mode="peer", zenoh_connect=None)
    assert s.zenoh_mode == "peer" and len(s.zenoh_connect) == 2


@pytest.mark.parametrize("field, value, fragment", [
    ("zenoh_mode", "rooter", "FSNET_ZENOH_MODE"),
    ("zenoh_connect", ["tcp/127.0.0.1"], "host:port"),
    ("zenoh_listen", ["http://x:1"], "<protocol>/<address>"),
    ("zenoh_connect", ["tcp/127.0.0.1:99999"], "port in 0..65535"),
    ("zenoh_config", "/nonexistent/zenoh.json5", "does not exist"),
])
def test_bad_settings_give_one_clear_line(clean_fsnet_env, field, value, fragment):
    with pytest.raises(SettingsError) as info:
        load_settings(ZenohSettings, **{field: value})
    message = str(info.value)
    assert fragment in message and field in message and "\n" not in message


def test_config_sets_mode_endpoints_and_disables_multicast(tmp_path):
    cfg_file = tmp_path / "zenoh.json5"
    cfg_file.write_text('{ "id": "aa11" }')
    settings = ZenohSettings(zenoh_mode="client", zenoh_connect=["tcp/127.0.0.1:7447"], zenoh_config=cfg_file)
    config = zenoh_config(settings)
    assert config.get_json("mode") == '"client"'
    assert config.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("id") == '"aa11"'  # the file applies first, the settings on top


def test_port_in_use_is_a_clear_error(free_port):
    endpoint = f"tcp/127.0.0.1:{free_port}"
    with open_session(ZenohSettings(zenoh_listen=[endpoint])):
        with pytest.raises(RuntimeError, match=endpoint.replace(".", r"\.")):
            open_session(ZenohSettings(zenoh_listen=[endpoint]))


def test_zenoh_config_file_values_stay_unless_a_setting_names_them(tmp_path):
    import json

    from fsnet.shared.settings import load_settings
    from fsnet.shared.transport.session import LOOPBACK_LISTEN, zenoh_config

    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "router", listen: { endpoints: ["tcp/127.0.0.2:7999"] } }')

    def read(config, key):
        return json.loads(config.get_json(key))

    from_file = zenoh_config(load_settings(ZenohSettings, zenoh_config=path))
    assert read(from_file, "mode") == "router" and read(from_file, "listen/endpoints") == ["tcp/127.0.0.2:7999"]
    assert read(from_file, "scouting/multicast/enabled") is False  # the project's default, not zenoh's
    flags = zenoh_config(load_settings(ZenohSettings, zenoh_config=path, zenoh_mode="peer",
                                       zenoh_listen=["tcp/127.0.0.1:7000"]))
    assert read(flags, "mode") == "peer" and read(flags, "listen/endpoints") == ["tcp/127.0.0.1:7000"]
    assert read(zenoh_config(ZenohSettings()), "listen/endpoints") == LOOPBACK_LISTEN


def test_every_service_settings_class_keeps_the_zenoh_validation(clean_fsnet_env, tmp_path):
    """A subclass validator named like one of ZenohSettings' replaced it: FSNET_ZENOH_CONNECT failed in fsnet train."""
    from fsnet.services.infer.settings import InferSettings
    from fsnet.services.render.settings import RenderSettings
    from fsnet.services.train.settings import TrainSettings

    clean_fsnet_env.setenv("FSNET_ZENOH_CONNECT", "tcp/127.0.0.1:7447,tcp/127.0.0.1:7448")
    extra = {TrainSettings: {"subscribe": "fsnet/frames/**"}}
    for cls in (TrainSettings, InferSettings, RenderSettings):
        settings = load_settings(cls, **extra.get(cls, {}))
        assert settings.zenoh_connect == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"], cls.__name__
        with pytest.raises(SettingsError, match="zenoh config file"):
            load_settings(cls, zenoh_config=tmp_path / "missing.json5", **extra.get(cls, {}))
