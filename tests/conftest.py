from __future__ import annotations

import os

import pytest

# Off-screen rendering goes through EGL in every test process.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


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
