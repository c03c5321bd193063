"""docs/settings.md: every setting of every ``fsnet`` command (flag, variable, default, range, meaning), written
from the settings classes, so the page cannot drift from the code; a test compares the committed page with
the live one.

    python -m fsnet.services.settings_reference [PATH]   # PATH defaults to docs/settings.md
"""

from __future__ import annotations

import sys
from pathlib import Path

from pydantic.fields import FieldInfo

from fsnet.services.settings_cli import (
    SettingsCommand,
    choices,
    declaring_classes,
    describe_default,
    describe_range,
    field_default,
    flag_name,
    help_panel,
    registered_commands,
)
from fsnet.shared.files import write_atomic
from fsnet.shared.settings import env_var

PROJECT = Path(__file__).resolve().parents[1]
REFERENCE = PROJECT / "docs" / "settings.md"
REGENERATE = "python -m fsnet.services.settings_reference"


def _cell(text: str | None) -> str:
    # A default inside the checkout (the shipped model) is written relative to it: the page is the same everywhere.
    return (text or "").replace(f"{PROJECT}/", "").replace("|", "\\|")


def _one_of(info: FieldInfo) -> str | None:
    return ", ".join(options) if (options := choices(info)) else None


def command_section(name: str, command: SettingsCommand) -> list[str]:
    owners = declaring_classes(command.settings)
    lines = [f"## `fsnet {name}`", "", (command.run.__doc__ or "").strip().splitlines()[0], "",
             "| flag | variable | default | range | group | meaning |", "|---|---|---|---|---|---|"]
    for field, info in command.flag_fields().items():
        cells = [f"`{flag_name(field)}`", f"`{env_var(command.settings, field)}`",
                 describe_default(field_default(info)), describe_range(info) or _one_of(info),
                 help_panel(command.settings, owners[field]), info.description]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    for field, info in command.env_only_fields().items():
        lines.append(f"| (environment only) | `{env_var(command.settings, field)}` | "
                     f"{_cell(describe_default(field_default(info)))} | | | {_cell(info.description)} |")
    if command.fixed:
        lines += ["", "Set by the command: " + ", ".join(f"{k} = {v}" for k, v in command.fixed.items()) + "."]
    return [*lines, ""]


def settings_reference(commands: dict[str, SettingsCommand]) -> str:
    lines = ["# Settings of the `fsnet` commands", "",
             f"Generated from the settings classes by `{REGENERATE}`; a test compares this page with the code.",
             "Every setting is a flag and an `FSNET_<NAME>` environment variable; a flag wins over the variable,",
             "the variable over the default. Lists are repeatable flags and comma-separated variables. Secrets are",
             "environment only: a process's arguments are visible to every user of the machine.", ""]
    for name, command in commands.items():
        lines += command_section(name, command)
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    from fsnet.services.cli import app  # the composition root: imported when the page is written

    write_atomic(Path(argv[0]) if argv else REFERENCE, settings_reference(registered_commands(app)))


if __name__ == "__main__":
    main(sys.argv[1:])
