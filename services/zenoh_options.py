"""CLI flags that mirror :class:`ZenohSettings`, for every ``fsnet`` subcommand that talks zenoh."""

from __future__ import annotations

from typing import Annotated, Any

import typer

ZenohModeOpt = Annotated[str | None, typer.Option(
    "--zenoh-mode", help="peer, client or router [env FSNET_ZENOH_MODE; default peer]", show_default=False)]
ZenohConnectOpt = Annotated[list[str] | None, typer.Option(
    "--zenoh-connect", help="endpoint to connect to, repeatable, e.g. tcp/127.0.0.1:7447 "
    "[env FSNET_ZENOH_CONNECT, comma-separated]", show_default=False)]
ZenohListenOpt = Annotated[list[str] | None, typer.Option(
    "--zenoh-listen", help="endpoint to listen on, repeatable [env FSNET_ZENOH_LISTEN, comma-separated]",
    show_default=False)]


def zenoh_overrides(mode: str | None, connect: list[str] | None, listen: list[str] | None) -> dict[str, Any]:
    """Settings overrides from the zenoh flags; flags not given fall back to the environment."""
    return {"zenoh_mode": mode, "zenoh_connect": connect or None, "zenoh_listen": listen or None}
