"""Child processes started by the supervisor never outlive it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

from fsnet.shared.pipeline.supervisor import Supervisor, group_alive

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]
# A child that ignores SIGTERM and starts a grandchild: the worst case for clean shutdown.
STUBBORN = [sys.executable, "-c", textwrap.dedent("""
    import signal, subprocess, sys, time
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    print("ready", flush=True)
    time.sleep(60)
""")]


def wait_for(predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def test_stop_all_terminates_children_and_grandchildren(tmp_path):
    with Supervisor(log_dir=tmp_path) as sup:
        a = sup.start("a", SLEEPER)
        b = sup.start("b", STUBBORN)
        assert wait_for(lambda: (tmp_path / "b.log").read_text().strip() == "ready")
        t0 = time.monotonic()
        codes = sup.stop_all(timeout_s=1.0)
        assert time.monotonic() - t0 < 5.0
    assert codes["a"] == -signal.SIGTERM and codes["b"] == -signal.SIGKILL
    assert not group_alive(a.pid) and not group_alive(b.pid)


def test_exited_reports_codes_and_restart_counts(tmp_path):
    with Supervisor() as sup:
        sup.start("quick", [sys.executable, "-c", "raise SystemExit(3)"])
        assert wait_for(lambda: sup.exited() == {"quick": 3})
        again = sup.start("quick", [sys.executable, "-c", "raise SystemExit(0)"])
        assert again.restarts == 1


def test_children_die_with_a_killed_supervisor(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        from fsnet.shared.pipeline.supervisor import Supervisor
        sup = Supervisor()
        child = sup.start("sleeper", {SLEEPER!r})
        print(child.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": os.getcwd()})
    child_pid = int(parent.stdout.readline())
    assert group_alive(child_pid)
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    assert wait_for(lambda: not group_alive(child_pid))
