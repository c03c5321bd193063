"""A zenoh router in-process (zenoh-python can run as a router): the hub ``fsnet up`` starts.

Since zenoh 1.9 peers no longer relay for each other, so every service of a pipeline connects
to a router (locally this one; in docker compose the ``eclipse/zenoh`` image).
"""

from __future__ import annotations

import logging
import threading

from fsnet.shared.messages.keys import ALIVE_ALL
from fsnet.shared.transport.session import open_session
from fsnet.shared.transport.settings import ZenohSettings

log = logging.getLogger(__name__)


def run_router(settings: ZenohSettings, stop: threading.Event) -> None:
    """Run a router session with ``settings`` (mode forced to router) until ``stop`` is set.

    Logs every service that joins or leaves, from their liveliness tokens.
    """
    router_settings = settings.model_copy(update={"zenoh_mode": "router"})

    def on_liveliness(sample: object) -> None:
        log.info("%s %s", "joined:" if str(sample.kind).endswith("PUT") else "left:", sample.key_expr)

    with open_session(router_settings) as session:
        watcher = session.liveliness().declare_subscriber(ALIVE_ALL, on_liveliness, history=True)
        log.info("zenoh router listening on %s", ", ".join(router_settings.zenoh_listen) or "the default endpoint")
        stop.wait()
        watcher.undeclare()
