"""``fsnet export``: its flags are :class:`ExportSettings` (services/settings_cli.py)."""

from __future__ import annotations

import typer

from fsnet.services.errors import fail
from fsnet.services.export.settings import ExportSettings


def export(settings: ExportSettings) -> None:
    """Export a pose model to PT2 or ONNX with a JSON sidecar, its poses checked against eager torch."""
    from fsnet.shared.export import SIDECAR, ExportError, ExportFileError, export_checkpoint
    from fsnet.shared.export.onnx import MissingExtraError

    try:
        report = export_checkpoint(settings.checkpoint_path, settings.format, settings.out)
    except (ExportError, ExportFileError, MissingExtraError) as e:
        raise fail(str(e)) from None
    sidecar = report.sidecar
    typer.echo(f"wrote {report.directory / sidecar.file} and {SIDECAR} ({sidecar.config.preset} preset, "
               f"{sidecar.config.n_points} points, from {sidecar.source['checkpoint']})")
    typer.echo(f"against eager torch: {report.parity.describe()}")
