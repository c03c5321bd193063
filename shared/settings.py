"""Typed settings: ``FSNET_*`` environment variables, overridden by CLI flags, validated at start-up."""

from __future__ import annotations

from typing import Any, TypeVar

from pydantic import ValidationError
from pydantic_settings import BaseSettings, SettingsConfigDict

S = TypeVar("S", bound=BaseSettings)


class FsnetSettings(BaseSettings):
    """Base of every service's settings: fields read ``FSNET_<FIELD>`` from the environment."""

    model_config = SettingsConfigDict(env_prefix="FSNET_", extra="forbid", frozen=True)


def env_var(cls: type[BaseSettings], field: str) -> str:
    """The environment variable of a field: the class's prefix (``FSNET_``, ``FSNET_UP_``) and its name."""
    return f"{cls.model_config.get('env_prefix', '')}{field}".upper()


class SettingsError(ValueError):
    """A bad setting, with a one-line message naming the setting, its value and the problem."""


def load_settings(cls: type[S], **overrides: Any) -> S:
    """Build ``cls`` from the environment, with non-None ``overrides`` (CLI flags) on top.

    Raises:
        SettingsError: one line per invalid setting, e.g.
            ``invalid setting zenoh_mode (FSNET_ZENOH_MODE) = 'rooter': Input should be 'peer', ...``
    """
    given = {k: v for k, v in overrides.items() if v is not None}
    try:
        return cls(**given)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            msg = err["msg"].removeprefix("Value error, ")
            if not err["loc"]:  # a rule across several settings
                lines.append(f"invalid settings: {msg}")
                continue
            field = str(err["loc"][0])
            if err["type"] == "missing":
                lines.append(f"setting {field} ({env_var(cls, field)}) is required")
                continue
            lines.append(f"invalid setting {field} ({env_var(cls, field)}) = {err.get('input')!r}: {msg}")
        raise SettingsError("; ".join(lines)) from None
