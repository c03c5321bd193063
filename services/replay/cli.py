"""``fsnet replay``: its flags are :class:`ReplaySettings` (services/settings_cli.py); the folder is its argument."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fsnet.services.errors import fail
from fsnet.services.replay.settings import ReplaySettings


def replay(
    settings: ReplaySettings,
    folder: Annotated[Path, typer.Argument(
        metavar="DIR", show_default=False,
        help="BOP dataset folder (one that fsnet dataset or fsnet convert nocs wrote, or a public one with "
             "--category-map), or one split folder inside it")],
) -> None:
    """Publish a recorded BOP sequence on fsnet/frames/<source> as a live camera would (docs/replay.md)."""
    from fsnet.shared.pipeline.signals import stop_event_on_signals
    from fsnet.shared.replay import ReplaySequence, replay_frames, summary
    from fsnet.shared.transport import open_session

    try:
        sequence = ReplaySequence(folder, settings.scene, labels=settings.labels,
                                  category_map=settings.object_mappings())
    except (FileNotFoundError, ValueError) as e:
        raise fail(str(e)) from None
    stop = stop_event_on_signals()
    try:
        with open_session(settings) as session:
            report = replay_frames(sequence, session, source_id=settings.source, fps=settings.fps,
                                   loop=settings.loop, max_frames=settings.max_frames,
                                   wait_for_first_subscriber=settings.wait_for_subscriber, stop=stop)
    except RuntimeError as e:
        raise fail(str(e)) from None
    typer.echo(f"fsnet/frames/{settings.source}: {summary(report)}"
               + (f", target {settings.fps:g} frames/s" if settings.fps else ""))
    for reason, example in sorted(report.examples.items()):
        typer.echo(f"  {reason.lower()}, e.g. {example}")
    if report.aborted:
        raise fail(report.aborted, code=3)


__all__ = ["replay"]
