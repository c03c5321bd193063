"""docs/messages.md must list exactly the fields the message classes have."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from fsnet.shared.messages import (
    EstimateMeta,
    EstimateRequest,
    FrameMeta,
    ModelAnnouncement,
    ObjectAnnotation,
    ObjectPose,
    PoseEstimate,
)

DOC = (Path(__file__).resolve().parents[2] / "docs" / "messages.md").read_text()


def documented_fields(section: str) -> set[str]:
    """Backticked names in the first column of the table that follows the line naming ``section``."""
    start = DOC.index(section)
    lines = DOC[start:].splitlines()[1:]
    fields, in_table = set(), False
    for line in lines:
        if line.startswith("| field"):
            in_table = True
            continue
        if in_table and not line.startswith("|"):
            break
        match = re.match(r"\| `([a-z_0-9]+)` \|", line)
        if in_table and match:
            fields.add(match.group(1))
    return fields


@pytest.mark.parametrize("cls, section", [
    (FrameMeta, "`FrameMeta`:"), (ObjectAnnotation, "`ObjectAnnotation`:"),
    (EstimateRequest, "## EstimateRequest"), (PoseEstimate, "## PoseEstimate"),
    (ObjectPose, "`ObjectPose`:"), (ModelAnnouncement, "## ModelAnnouncement"), (EstimateMeta, "## EstimateMeta"),
])
def test_every_field_is_documented(cls, section):
    assert documented_fields(section) == set(cls.model_fields)


def test_the_zenoh_security_examples_are_valid_zenoh_configs():
    import zenoh

    text = (Path(__file__).resolve().parents[2] / "docs" / "scaling.md").read_text()
    section = text[text.index("## Securing zenoh between hosts"):text.index("## Multi-GPU")]
    blocks = re.findall(r"```json5\n(.*?)```", section, re.S)
    assert len(blocks) == 2
    router, client = (zenoh.Config.from_json5(b) for b in blocks)
    assert json_of(router, "access_control/enabled") is True
    assert json_of(router, "transport/link/tls/enable_mtls") is True
    assert json_of(client, "transport/auth/usrpwd/user") == "train"


def json_of(config, key: str):
    import json

    return json.loads(config.get_json(key))
