"""The uvicorn server of ``fsnet serve``: its HTTP limits from :class:`InferSettings`."""

from __future__ import annotations

from functools import partial

import uvicorn
from fastapi import FastAPI

from fsnet.services.infer.settings import InferSettings
from fsnet.shared.inference.http_server import TimedH11Protocol


def server_config(app: FastAPI, settings: InferSettings, log_level: str = "info") -> uvicorn.Config:
    """h11 with head and body deadlines, a cap on connections (503 above) and a keep-alive timeout.
    No websockets: the app has none, and an upgraded connection would leave the deadlines behind."""
    protocol = partial(TimedH11Protocol, header_timeout_s=settings.http_header_timeout_s,
                       body_timeout_s=settings.http_body_timeout_s)
    return uvicorn.Config(app, host=settings.host, port=settings.port, http=protocol,  # type: ignore[arg-type]
                          ws="none", limit_concurrency=settings.http_max_connections,
                          timeout_keep_alive=settings.http_keep_alive_s,  # type: ignore[arg-type]
                          log_level=log_level, access_log=False)


def run_server(app: FastAPI, settings: InferSettings) -> None:
    """Serve until Ctrl-C or SIGTERM; RuntimeError if the server could not start (e.g. the port is taken)."""
    server = uvicorn.Server(server_config(app, settings))
    try:
        server.run()
    except KeyboardInterrupt:
        pass  # uvicorn raises the signal it handled again once it has shut down
    if not server.started:
        raise RuntimeError(f"the HTTP server did not start on {settings.host}:{settings.port} (see the log above)")
