"""Opening zenoh sessions from settings."""

from __future__ import annotations

import json
import logging

import zenoh

from fsnet.shared.transport.settings import ZenohSettings

log = logging.getLogger(__name__)


#: Where a session listens when nothing says otherwise: loopback, on a port the OS picks. zenoh's own
#: default is every interface (``tcp/[::]:0``), which would expose each service to the network.
LOOPBACK_LISTEN = ["tcp/127.0.0.1:0"]


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """A zenoh Config from settings: optional file first, then mode, endpoints and scouting.

    What the config file sets (a value other than zenoh's default) stays unless a setting names it; listen
    endpoints come from the settings, else the file, else :data:`LOOPBACK_LISTEN` (clients do not listen).
    """
    config = zenoh.Config.from_file(str(settings.zenoh_config)) if settings.zenoh_config else zenoh.Config()
    defaults = zenoh.Config()

    def keep_file(field: str, key: str) -> bool:
        return field not in settings.model_fields_set and config.get_json(key) != defaults.get_json(key)

    if not keep_file("zenoh_mode", "mode"):
        config.insert_json5("mode", json.dumps(settings.zenoh_mode))
    if settings.zenoh_connect:
        config.insert_json5("connect/endpoints", json.dumps(settings.zenoh_connect))
    if settings.zenoh_listen:
        config.insert_json5("listen/endpoints", json.dumps(settings.zenoh_listen))
    elif json.loads(config.get_json("mode")) != "client" and not keep_file("zenoh_listen", "listen/endpoints"):
        config.insert_json5("listen/endpoints", json.dumps(LOOPBACK_LISTEN))
    if not keep_file("zenoh_multicast_scouting", "scouting/multicast/enabled"):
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
