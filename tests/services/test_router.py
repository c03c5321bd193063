"""`fsnet router`: two client sessions exchange a message through it; SIGTERM stops it cleanly."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

from fsnet.shared.transport import ZenohSettings, open_session


def test_clients_talk_through_the_router_and_it_stops_on_sigterm(free_port):
    endpoint = f"tcp/127.0.0.1:{free_port}"
    proc = subprocess.Popen([sys.executable, "-m", "fsnet.services", "router", "--zenoh-listen", endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in proc.stdout:
            if "router listening" in line:
                break
        client = ZenohSettings(zenoh_mode="client", zenoh_connect=[endpoint])
        got = threading.Event()
        with open_session(client) as a, open_session(client) as b:
            sub = b.declare_subscriber("fsnet/test/ping", lambda s: got.set())
            time.sleep(0.3)  # let the router learn the subscription
            for _ in range(50):
                a.put("fsnet/test/ping", b"ping")
                if got.wait(0.1):
                    break
            sub.undeclare()
        assert got.is_set(), "no message crossed the router"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
