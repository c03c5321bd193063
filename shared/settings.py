"""Typed settings: ``FSNET_*`` environment variables, overridden by CLI flags, validated at start-up."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import AfterValidator, BeforeValidator, ValidationError
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

S = TypeVar("S", bound=BaseSettings)


class FsnetSettings(BaseSettings):
    """Base of every service's settings: fields read ``FSNET_<FIELD>`` from the environment."""

    model_config = SettingsConfigDict(env_prefix="FSNET_", extra="forbid", frozen=True)


def _split_paths(value: object) -> object:
    if isinstance(value, str):
        return [Path(p.strip()) for p in value.split(",") if p.strip()]
    return value


def _folders_exist(value: list[Path]) -> list[Path]:
    for path in value:
        if not path.is_dir():
            raise ValueError(f"dataset folder {str(path)!r} does not exist")
    return value


def _device_name(value: str) -> str:
    if value != "auto" and not (value == "cpu" or value.startswith("cuda")):
        raise ValueError(f"device {value!r}: use auto, cpu, cuda or cuda:N")
    return value


#: A torch device for a command: ``auto`` (CUDA when there is one), ``cpu``, ``cuda`` or ``cuda:N``.
DeviceName = Annotated[str, AfterValidator(_device_name)]

#: A repeatable flag of existing dataset folders, comma-separated in the environment.
DatasetFolders = Annotated[list[Path], NoDecode, BeforeValidator(_split_paths), AfterValidator(_folders_exist)]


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
