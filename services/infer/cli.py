"""``fsnet serve``, ``fsnet watch`` and ``fsnet bench serve``."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from fsnet.services.errors import fail, settings_or_exit
from fsnet.services.zenoh_options import ZenohConnectOpt, ZenohListenOpt, ZenohModeOpt, zenoh_overrides

# The heavy imports (torch, FastAPI, zenoh) happen inside the commands, so `fsnet --help` stays fast.


def _opt(help_text: str, *names: str) -> typer.models.OptionInfo:
    return typer.Option(*names, help=help_text, show_default=False)


def serve(
    checkpoint: Annotated[Path | None, _opt("checkpoint dir, its model.safetensors, or a run folder "
                                            "[FSNET_CHECKPOINT; default models/default, else the newest "
                                            "checkpoint under runs]")] = None,
    host: Annotated[str | None, _opt("address to bind [FSNET_HOST; default 127.0.0.1]")] = None,
    port: Annotated[int | None, _opt("HTTP port [FSNET_PORT; default 8000]")] = None,
    subscribe: Annotated[str | None, _opt("estimate every frame on this key, e.g. 'fsnet/frames/**' "
                                          "[FSNET_SUBSCRIBE]")] = None,
    zenoh_mode: ZenohModeOpt = None,
    zenoh_connect: ZenohConnectOpt = None,
    zenoh_listen: ZenohListenOpt = None,
    max_batch: Annotated[int | None, _opt("most objects per network batch [FSNET_MAX_BATCH; 32]")] = None,
    max_wait_ms: Annotated[float | None, _opt("longest a batch waits to fill [FSNET_MAX_WAIT_MS; 2]")] = None,
    max_queue: Annotated[int | None, _opt("requests queued before 503 [FSNET_MAX_QUEUE; 64]")] = None,
    deadline_ms: Annotated[float | None, _opt("per-request deadline, 504 after [FSNET_DEADLINE_MS; 5000]")] = None,
    max_body_mb: Annotated[float | None, _opt("largest body, 413 above [FSNET_MAX_BODY_MB; 32]")] = None,
    model_name: Annotated[str | None, _opt("follow announcements of this model name, * for any "
                                           "[FSNET_MODEL_NAME; *]")] = None,
    watch: Annotated[bool | None, typer.Option("--watch/--no-watch", show_default=False,
                                               help="reload when the checkpoint changes [FSNET_WATCH; on]")] = None,
    torch_threads: Annotated[int | None, _opt("torch intra-op threads [FSNET_TORCH_THREADS; cores - 1]")] = None,
    model_verify_key: Annotated[str | None, _opt("base64 Ed25519 public key announcements must be signed with "
                                                 "(fsnet keygen) [FSNET_MODEL_VERIFY_KEY]")] = None,
    allow_unsigned_models: Annotated[bool | None, typer.Option(
        "--allow-unsigned-models", show_default=False,
        help="DEVELOPMENT ONLY: load unsigned model announcements [FSNET_ALLOW_UNSIGNED_MODELS]")] = None,
    max_objects: Annotated[int | None, _opt("most objects per request or frame [FSNET_MAX_OBJECTS; 64]")] = None,
    max_queued_objects: Annotated[int | None, _opt("objects waiting before 503 [FSNET_MAX_QUEUED_OBJECTS; 512]")]
    = None,
    http_header_timeout_s: Annotated[float | None, _opt("seconds for a request head to arrive, closed after "
                                                        "[FSNET_HTTP_HEADER_TIMEOUT_S; 10]")] = None,
    http_body_timeout_s: Annotated[float | None, _opt("seconds for a request body to arrive, 408 after "
                                                      "[FSNET_HTTP_BODY_TIMEOUT_S; 30]")] = None,
    http_max_connections: Annotated[int | None, _opt("most open connections, 503 above "
                                                     "[FSNET_HTTP_MAX_CONNECTIONS; 256]")] = None,
    max_image_pixels: Annotated[int | None, _opt("most pixels per image, 413 above "
                                                 "[FSNET_MAX_IMAGE_PIXELS; 4096x4096]")] = None,
) -> None:
    """Serve POST /estimate over HTTP and stream poses over zenoh. FSNET_API_KEY requires a bearer key."""
    from fsnet.services.infer.app import create_app
    from fsnet.services.infer.server import run_server
    from fsnet.services.infer.service import InferenceService
    from fsnet.services.infer.settings import InferSettings

    settings = settings_or_exit(
        InferSettings, checkpoint=checkpoint, host=host, port=port, subscribe=subscribe, max_batch=max_batch,
        max_wait_ms=max_wait_ms, max_queue=max_queue, deadline_ms=deadline_ms, max_body_mb=max_body_mb,
        model_name=model_name, watch=watch, torch_threads=torch_threads, model_verify_key=model_verify_key,
        allow_unsigned_models=allow_unsigned_models, max_objects=max_objects,
        max_queued_objects=max_queued_objects,
        http_header_timeout_s=http_header_timeout_s, http_body_timeout_s=http_body_timeout_s,
        http_max_connections=http_max_connections, max_image_pixels=max_image_pixels,
        **zenoh_overrides(zenoh_mode, zenoh_connect, zenoh_listen))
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
    keyexpr: Annotated[str, typer.Argument(help="poses to show")] = "fsnet/poses/**",
    zenoh_mode: ZenohModeOpt = None,
    zenoh_connect: ZenohConnectOpt = None,
    zenoh_listen: ZenohListenOpt = None,
    duration: Annotated[float | None, _opt("stop after this many seconds (default: until Ctrl-C)")] = None,
) -> None:
    """Print a live table of the poses streamed on fsnet/poses/**."""
    from rich.console import Console
    from rich.live import Live

    from fsnet.services.infer.watch import render_poses
    from fsnet.shared.inference import PoseTable
    from fsnet.shared.messages import decode_pose_estimate
    from fsnet.shared.transport import DecodingSubscriber, ZenohSettings, open_session

    settings = settings_or_exit(ZenohSettings, **zenoh_overrides(zenoh_mode, zenoh_connect, zenoh_listen))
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
