"""docs/settings.md is the reference the settings classes write (services/settings_reference.py)."""

from __future__ import annotations

import difflib
import math
import re

from fsnet.services.cli import app
from fsnet.services.settings_cli import registered_commands
from fsnet.services.settings_reference import REFERENCE, REGENERATE, main
from fsnet.shared.settings import env_var


def test_the_committed_reference_is_the_live_one(tmp_path):
    live = tmp_path / "settings.md"
    main([str(live)])
    committed, generated = REFERENCE.read_text(encoding="utf-8"), live.read_text(encoding="utf-8")
    diff = "".join(list(difflib.unified_diff(committed.splitlines(True), generated.splitlines(True),
                                             "docs/settings.md", "live"))[:60])
    assert committed == generated, f"a setting changed; regenerate docs/settings.md with `{REGENERATE}`:\n{diff}"


def test_the_reference_has_a_row_per_setting_and_no_checkout_path(tmp_path):
    main([str(tmp_path / "settings.md")])
    text = (tmp_path / "settings.md").read_text(encoding="utf-8")
    for name, command in registered_commands(app).items():
        assert f"## `fsnet {name}`" in text
        for field in command.settings.model_fields:
            if field not in command.fixed:
                assert f"`{env_var(command.settings, field)}`" in text
    assert "| `--models-dir` | `FSNET_MODELS_DIR` | models/default |" in text
    assert "| `--steps` | `FSNET_UP_STEPS` |" in text  # fsnet up's own prefix


def test_the_threat_models_table_of_limits_quotes_the_defaults_of_the_code():
    """docs/inference.md states each limit's default with the reason for it; the default must be the code's."""
    from fsnet.services.infer.settings import InferSettings

    text = (REFERENCE.parent / "inference.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| ((?:`FSNET_[A-Z_]+`(?:, )?)+) \| ([^|]+) \|", text, flags=re.M)
    assert len(rows) >= 10
    for names, quoted in rows:
        fields = [n.lower() for n in re.findall(r"FSNET_([A-Z_]+)", names)]
        numbers = [math.prod(int(v) for v in n.split(" x ")) for n in re.findall(r"\d+(?: x \d+)?", quoted)]
        assert numbers[:len(fields)] == [InferSettings.model_fields[f].default for f in fields], (names, quoted)
