"""A free loopback TCP port, for the zenoh endpoints and HTTP servers that benchmarks and tests start."""

from __future__ import annotations

import socket


def free_tcp_port() -> int:
    """A port the OS just had free on 127.0.0.1 (another process may still take it before it is bound)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
