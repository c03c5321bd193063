"""Opening zenoh sessions from settings."""

from __future__ import annotations

import json
import logging

import zenoh

from shared.transport.settings import ZenohSettings

log = logging.getLogger(__name__)


#: Where a session listens when nothing says otherwise: loopback, on a port the OS picks. zenoh's own
#: default is every interface (``tcp/[::]:0``), which would expose each service to the network.
LOOPBACK_LISTEN = ["tcp/127.0.0.1:0"]


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """A zenoh Config from settings: optional file first, then mode, endpoints and scouting.

    Listen endpoints come from the settings, else from the config file, else :data:`LOOPBACK_LISTEN`
    (clients do not listen).
    """
    config = zenoh.Config.from_file(str(settings.zenoh_config)) if settings.zenoh_config else zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.zenoh_mode))
    if settings.zenoh_connect:
        config.insert_json5("connect/endpoints", json.dumps(settings.zenoh_connect))
    if settings.zenoh_listen:
        config.insert_json5("listen/endpoints", json.dumps(settings.zenoh_listen))
    elif settings.zenoh_mode != "client" and (
            config.get_json("listen/endpoints") == zenoh.Config().get_json("listen/endpoints")):
        config.insert_json5("listen/endpoints", json.dumps(LOOPBACK_LISTEN))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.zenoh_multicast_scouting))
    return config


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a zenoh session. Use it as a context manager so it is closed on exit.

    Raises:
        RuntimeError: naming the endpoints when zenoh refuses the configuration
            (a port in use, a client that cannot reach its router, ...).
    """
    try:
        session = zenoh.open(zenoh_config(settings))
    except zenoh.ZError as e:
        raise RuntimeError(f"cannot open zenoh session (mode={settings.zenoh_mode}, "
                           f"connect={settings.zenoh_connect}, listen={settings.zenoh_listen}): {e}") from None
    log.info("zenoh %s session %s (connect=%s, listen=%s)", settings.zenoh_mode, session.info.zid(),
             settings.zenoh_connect, settings.zenoh_listen)
    return session
