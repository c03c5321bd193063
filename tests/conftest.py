from __future__ import annotations

import os

import pytest

# Off-screen rendering goes through EGL in every test process.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# torch loads triton (through torch._dynamo) the first time an optimiser is built; a process that has
# rendered with Mesa's EGL before then segfaults inside that import (seen with test_bop.py followed by
# test_trainer.py). Loading it first, before any test renders, avoids the crash.
import torch._dynamo  # noqa: E402, F401


@pytest.fixture
def free_port() -> int:
    from fsnet.shared.transport import free_tcp_port

    return free_tcp_port()


@pytest.fixture
def clean_fsnet_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    """No FSNET_* variable from the developer's shell leaks into a test."""
    for name in list(os.environ):
        if name.startswith("FSNET_"):
            monkeypatch.delenv(name)
    return monkeypatch


@pytest.fixture
def session_pair(free_port):
    """Two real zenoh sessions on loopback: one listening, one connected to it."""
    from fsnet.shared.transport import ZenohSettings, open_session

    endpoint = f"tcp/127.0.0.1:{free_port}"
    with open_session(ZenohSettings(zenoh_listen=[endpoint])) as listener, \
            open_session(ZenohSettings(zenoh_connect=[endpoint])) as connector:
        yield listener, connector
