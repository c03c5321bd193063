"""How every ``fsnet`` subcommand turns a bad input into one clear line and a non-zero exit."""

from __future__ import annotations

import sys
from typing import Any, TypeVar

import typer
from pydantic_settings import BaseSettings

from fsnet.shared.settings import SettingsError, load_settings

S = TypeVar("S", bound=BaseSettings)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``error: message`` on stderr and return the Exit to raise."""
    print(f"error: {message}", file=sys.stderr)  # noqa: T201
    return typer.Exit(code)


def settings_or_exit(cls: type[S], **overrides: Any) -> S:
    """Validate settings at start-up: on a bad value, one line on stderr and exit code 2."""
    try:
        return load_settings(cls, **overrides)
    except SettingsError as e:
        raise fail(str(e)) from None
