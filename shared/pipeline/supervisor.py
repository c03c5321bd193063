"""Start, watch and stop child processes so that none outlives the parent.

Each child runs in its own session (process group), so stopping it reaches everything it
started too. On Linux each child also asks the kernel for SIGTERM when its parent dies
(PR_SET_PDEATHSIG), so even a kill -9 of the supervisor leaves no orphan running.
Stopping sends SIGTERM to every group, waits, then SIGKILLs what is left.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path | None
    popen: subprocess.Popen
    started_at: float = field(default_factory=time.monotonic)
    restarts: int = 0

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None


class Supervisor:
    """Owns a set of named child processes. Use as a context manager: exit stops them all."""

    def __init__(self, log_dir: Path | None = None, env: dict[str, str] | None = None):
        self.log_dir = log_dir
        self.env = {**os.environ, **(env or {})}
        self.children: dict[str, Child] = {}

    def start(self, name: str, argv: Sequence[str], extra_env: dict[str, str] | None = None) -> Child:
        if name in self.children and self.children[name].alive():
            raise RuntimeError(f"child {name!r} is already running (pid {self.children[name].pid})")
        log_path = None
        stdout: int | object = subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f"{name}.log"
            stdout = open(log_path, "ab")  # noqa: SIM115 - owned by the child's lifetime
        popen = subprocess.Popen(list(argv), stdout=stdout, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 env={**self.env, **(extra_env or {})}, start_new_session=True,
                                 preexec_fn=_die_with_parent)
        if log_path is not None:
            stdout.close()  # the child holds its own descriptor
        restarts = self.children[name].restarts + 1 if name in self.children else 0
        child = Child(name=name, argv=list(argv), log_path=log_path, popen=popen, restarts=restarts)
        self.children[name] = child
        log.info("started %s (pid %d): %s", name, popen.pid, " ".join(argv))
        return child

    def exited(self) -> dict[str, int]:
        """Children that have ended, with their exit codes."""
        return {name: c.popen.returncode for name, c in self.children.items() if c.popen.poll() is not None}

    def stop(self, name: str, timeout_s: float = 5.0) -> int | None:
        child = self.children[name]
        return self._stop_all([child], timeout_s).get(name)

    def stop_all(self, timeout_s: float = 5.0) -> dict[str, int | None]:
        """SIGTERM every child's process group, wait up to ``timeout_s``, SIGKILL the rest.

        Children are stopped in reverse start order so consumers go before producers.
        """
        return self._stop_all(list(reversed(self.children.values())), timeout_s)

    def _stop_all(self, children: list[Child], timeout_s: float) -> dict[str, int | None]:
        for child in children:
            _signal_group(child, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for child in children:
            remaining = max(0.0, deadline - time.monotonic())
            try:
                child.popen.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %.1f s: killing it", child.name, timeout_s)
                _signal_group(child, signal.SIGKILL)
                child.popen.wait(timeout=5)
            # Whatever the child itself started lives in the same group: make sure it is gone too.
            _signal_group(child, signal.SIGKILL)
        return {c.name: c.popen.returncode for c in children}

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def _signal_group(child: Child, sig: signal.Signals) -> None:
    try:
        os.killpg(child.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def group_alive(pgid: int) -> bool:
    """Whether any process of the process group ``pgid`` still exists (zombies excluded)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # Fields after the parenthesised command name: state ppid pgrp ...
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            return True
    return False
