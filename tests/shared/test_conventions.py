"""docs/conventions.md states facts the code also declares: they must be the same facts.

The behaviour behind the conventions (projection, pixel centres, quaternion order, box corners,
canonical frames) is tested where it lives (test_geometry.py, test_shapes.py,
test_render_labels.py); here the page's own values are read back and compared with the code.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from fsnet.shared.categories import CATEGORIES, MEAN_SIZE_M, is_symmetric
from fsnet.shared.messages import REAL275_INTRINSICS

DOC = (Path(__file__).resolve().parents[2] / "docs" / "conventions.md").read_text()


def table_after(heading: str) -> list[list[str]]:
    """The body rows (cells stripped) of the first table after the line ``heading``."""
    lines = DOC[DOC.index(heading):].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[start + 2:]:  # past the header and the |---| line
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def test_the_category_order_is_the_code_order():
    (listed,) = re.findall(r"^`([a-z, ]+)`, in that fixed order", DOC, re.M)
    assert tuple(listed.split(", ")) == CATEGORIES


def test_the_mean_size_table_is_the_code_table():
    rows = table_after("Mean sizes (metres, x / y / z)")
    assert {row[0]: tuple(float(x) for x in row[1:]) for row in rows} == MEAN_SIZE_M


def test_the_default_camera_is_the_code_default():
    (values,) = re.findall(r"Default camera: NOCS REAL275, `([^`]+)`, (\d+) × (\d+)", DOC)
    stated = dict(part.split(" = ") for part in values[0].split(", "))
    assert {k: float(v) for k, v in stated.items()} == REAL275_INTRINSICS.model_dump(include={"fx", "fy", "cx", "cy"})
    assert (int(values[1]), int(values[2])) == (REAL275_INTRINSICS.width, REAL275_INTRINSICS.height)


@pytest.mark.parametrize("row", table_after("| category | frame | symmetric about Y |"), ids=lambda row: row[0])
def test_the_symmetry_column_is_what_the_metrics_use(row):
    category, _, symmetric = row
    with_handle, without_handle = {"yes": (True, True), "no": (False, False),
                                   "only when the handle is not visible": (False, True)}[symmetric]
    assert is_symmetric(category, handle_visible=True) is with_handle
    assert is_symmetric(category, handle_visible=False) is without_handle


def test_the_canonical_frame_table_names_every_category_once():
    assert sorted(row[0] for row in table_after("| category | frame | symmetric about Y |")) == sorted(CATEGORIES)
