"""The rich table that ``fsnet watch`` redraws from a :class:`~fsnet.shared.inference.PoseTable`."""

from __future__ import annotations

from rich.table import Table

from fsnet.shared.inference import PoseTable
from fsnet.shared.inference.watch import COLUMNS


def render_poses(poses: PoseTable) -> Table:
    table = Table(title=f"fsnet poses ({poses.received} estimates received)", expand=False)
    for name in COLUMNS:
        table.add_column(name, no_wrap=True)
    for row in poses.rows():
        table.add_row(*row)
    return table
