"""``fsnet serve``, ``fsnet watch`` and ``fsnet bench serve``.

The flags of serve and watch are generated from :class:`InferSettings` and :class:`ZenohSettings`
(services/settings_cli.py), each also readable from ``FSNET_<NAME>``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from fsnet.services.errors import fail
from fsnet.services.infer.settings import InferSettings
from fsnet.shared.transport.settings import ZenohSettings

# The heavy imports (torch, FastAPI, zenoh) happen inside the commands, so `fsnet --help` stays fast.


def _opt(help_text: str, *names: str) -> typer.models.OptionInfo:
    return typer.Option(*names, help=help_text, show_default=False)


def serve(settings: InferSettings) -> None:
    """Serve POST /estimate over HTTP and stream poses over zenoh."""
    from fsnet.services.infer.app import create_app
    from fsnet.services.infer.server import run_server
    from fsnet.services.infer.service import InferenceService

    service = InferenceService(settings)
    try:
        service.start()
    except RuntimeError as e:
        raise fail(str(e)) from None
    try:
        run_server(create_app(service), settings)
    except RuntimeError as e:
        raise fail(str(e)) from None
    finally:
        service.close()


def watch(
    settings: ZenohSettings,
    keyexpr: Annotated[str, typer.Argument(help="poses to show")] = "fsnet/poses/**",
    duration: Annotated[float | None, _opt("stop after this many seconds (default: until Ctrl-C)")] = None,
) -> None:
    """Print a live table of the poses streamed on fsnet/poses/**."""
    from rich.console import Console
    from rich.live import Live

    from fsnet.services.infer.watch import render_poses
    from fsnet.shared.inference import PoseTable
    from fsnet.shared.messages import decode_pose_estimate
    from fsnet.shared.transport import DecodingSubscriber, open_session

    table = PoseTable()
    end = time.monotonic() + duration if duration is not None else float("inf")
    try:
        with (open_session(settings) as session,
              DecodingSubscriber(session, keyexpr, decode_pose_estimate, table.update),
              Live(render_poses(table), console=Console(), refresh_per_second=4) as live):
            while time.monotonic() < end:
                time.sleep(0.25)
                live.update(render_poses(table))
    except KeyboardInterrupt:
        pass
    except RuntimeError as e:
        raise fail(str(e)) from None


def bench_serve(
    checkpoint: Annotated[Path | None, _opt("model to serve (default: as fsnet serve)")] = None,
    url: Annotated[str | None, _opt("measure this running server instead of starting one")] = None,
    requests: Annotated[int, typer.Option(min=10, help="requests per sequential phase")] = 200,
    clients: Annotated[int, typer.Option(min=1, help="concurrent clients")] = 8,
    draws_per_object: Annotated[int | None, _opt("the started server's --draws-per-object (default: as fsnet "
                                                 "serve)")] = None,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the figures to PATH as flat JSON")]
    = None,
) -> None:
    """Latency of 1- and 5-object requests one at a time, and throughput with concurrent clients."""
    import logging

    from fsnet.tools.bench.report import write_json
    from fsnet.tools.bench.serve import run_serve_bench

    logging.getLogger("httpx").setLevel(logging.WARNING)  # a line per request would bury the figures
    command = None
    if url is None:
        command = [sys.executable, "-m", "fsnet.services", "serve", "--no-watch"]
        command += ["--checkpoint", str(checkpoint)] if checkpoint is not None else []
        command += ["--draws-per-object", str(draws_per_object)] if draws_per_object is not None else []
    try:
        f = run_serve_bench(server_command=command, url=url, requests=requests, clients=clients)
    except RuntimeError as e:
        raise fail(str(e)) from None
    typer.echo(f"model {f['model_version']}")
    for n in (1, 5):
        typer.echo(f"{n} object(s), one at a time: p50 {f[f'p50_ms_{n}obj']:.1f} ms  p95 {f[f'p95_ms_{n}obj']:.1f} ms"
                   f"  p99 {f[f'p99_ms_{n}obj']:.1f} ms")
    typer.echo(f"sequential {f['sequential_rps']:.1f} req/s; {clients} clients {f['concurrent_rps']:.1f} req/s "
               f"(x{f['concurrent_speedup']:.2f}, p50 {f['concurrent_p50_ms']:.1f} ms, "
               f"p99 {f['concurrent_p99_ms']:.1f} ms, mean batch {f['concurrent_mean_batch']:.1f} objects, "
               f"{f['concurrent_errors']} errors)")
    write_json(json_path, f)


def bench_hostile(
    checkpoint: Annotated[Path | None, _opt("model to serve (default: as fsnet serve)")] = None,
    seconds: Annotated[float, typer.Option(min=1.0, help="length of the poisoning phase")] = 30.0,
    clients: Annotated[int, typer.Option(min=1, help="honest concurrent clients")] = 8,
    poison_rps: Annotated[float, typer.Option(min=0.1, help="poisoning requests per second")] = 10.0,
    half_open: Annotated[int, typer.Option(min=1, help="half-open connections in the second phase")] = 100,
    header_timeout_s: Annotated[float, typer.Option(min=0.1, help="the server's --http-header-timeout-s")] = 10.0,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the figures to PATH as flat JSON")]
    = None,
) -> None:
    """Honest clients beside poisoning requests, then beside half-open connections (docs/inference.md)."""
    import logging

    from fsnet.tools.bench.hostile import run_hostile_bench
    from fsnet.tools.bench.report import write_json

    logging.getLogger("httpx").setLevel(logging.WARNING)
    command = [sys.executable, "-m", "fsnet.services", "serve", "--no-watch", "--http-header-timeout-s",
               str(header_timeout_s), *(["--checkpoint", str(checkpoint)] if checkpoint is not None else [])]
    try:
        f = run_hostile_bench(command, seconds, clients, poison_rps, half_open, header_timeout_s)
    except RuntimeError as e:
        raise fail(str(e)) from None
    typer.echo(f"2000-detection request refused in {f['refuse_2000_objects_p50_ms']:.1f} ms (p50; "
               f"p99 {f['refuse_2000_objects_p99_ms']:.1f} ms), end to end over loopback")
    typer.echo(f"poisoning: {f['honest_requests']} honest requests from {clients} clients in {seconds:g} s, "
               f"{f['honest_failures']} failed (p50 {f['honest_p50_ms']:.1f} ms, p99 {f['honest_p99_ms']:.1f} ms); "
               f"{f['poison_refused']} of {f['poison_requests']} poisoning requests refused or flagged")
    for key in sorted(k for k in f if k.startswith(("poison_", "honest_failures_")) and k.count("_") > 1
                      and k not in ("poison_requests", "poison_refused", "poison_seconds", "poison_clients")):
        typer.echo(f"  {key}: {f[key]}")
    typer.echo(f"half-open: p50 {f['p50_ms_without_half_open']:.1f} ms alone, {f['p50_ms_with_half_open']:.1f} ms "
               f"beside {half_open} half-open connections (x{f['half_open_p50_ratio']:.2f}); "
               f"{f['half_open_closed_in_time']} of {half_open} closed within {header_timeout_s:g} s + 1 s")
    write_json(json_path, f)
