"""Zenoh session settings shared by every service (``FSNET_ZENOH_*`` / ``--zenoh-*``)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import NoDecode

from fsnet.shared.settings import FsnetSettings

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/(?P<addr>[^#]+)(#.*)?$")
_HOST_PORT = re.compile(r"^(\[[0-9a-fA-F:]+\]|[^:\[\]]+):(?P<port>\d+)$")
_IP_PROTOCOLS = ("tcp/", "udp/", "tls/", "quic/", "ws/")


def _split_endpoints(value: object) -> object:
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


def check_endpoint(endpoint: str) -> str:
    """Validate a zenoh locator such as ``tcp/127.0.0.1:7447`` and return it unchanged."""
    match = _ENDPOINT.match(endpoint)
    if not match:
        raise ValueError(f"endpoint {endpoint!r} is not '<protocol>/<address>' (e.g. tcp/127.0.0.1:7447)")
    if endpoint.startswith(_IP_PROTOCOLS):
        hp = _HOST_PORT.match(match.group("addr"))
        if not hp or not 0 <= int(hp.group("port")) <= 65535:
            raise ValueError(f"endpoint {endpoint!r} needs host:port with a port in 0..65535")
    return endpoint


Endpoints = Annotated[list[str], NoDecode, Field(default_factory=list)]


class ZenohSettings(FsnetSettings):
    """How a service joins the zenoh network. Explicit endpoints; multicast scouting off by default.

    Validator names carry ``zenoh``: a subclass's validator of the same name would replace one of these
    silently (pydantic keys validators by name), which once broke ``FSNET_ZENOH_CONNECT`` for the trainer."""

    zenoh_mode: Literal["peer", "client", "router"] = Field(
        default="peer", description="zenoh session mode")
    zenoh_connect: Endpoints = Field(description="endpoints to connect to")
    zenoh_listen: Endpoints = Field(description="endpoints to listen on")
    zenoh_multicast_scouting: bool = Field(
        default=False, description="discover peers by UDP multicast (off: it fails in containers and CI)")
    zenoh_config: Path | None = Field(
        default=None, description="a zenoh JSON5 config file applied before the settings above")

    @field_validator("zenoh_connect", "zenoh_listen", mode="before")
    @classmethod
    def _split_zenoh_endpoints(cls, value: object) -> object:
        return _split_endpoints(value)

    @field_validator("zenoh_connect", "zenoh_listen")
    @classmethod
    def _check_zenoh_endpoints(cls, value: list[str]) -> list[str]:
        return [check_endpoint(e) for e in value]

    @field_validator("zenoh_config")
    @classmethod
    def _zenoh_config_exists(cls, value: Path | None) -> Path | None:
        if value is not None and not value.is_file():
            raise ValueError(f"zenoh config file {str(value)!r} does not exist")
        return value


#: Where ``fsnet router`` (and the router of ``fsnet up``) listens unless told otherwise.
ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


class RouterSettings(ZenohSettings):
    """``fsnet router``: a router session (its mode is set by the command), listening on loopback by default."""

    zenoh_listen: Endpoints = Field(default_factory=lambda: [ROUTER_ENDPOINT],
                                    description="endpoints to listen on")
