"""The setting of every command that reads a public BOP dataset: its category map (``FSNET_CATEGORY_MAP``)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator

from fsnet.shared.bop.reader import ObjectMapping, load_category_map
from fsnet.shared.settings import FsnetSettings


class CategoryMapSettings(FsnetSettings):
    """How a command reads a public BOP dataset (the trainers and ``fsnet replay`` share it; ``fsnet eval`` takes
    the same flag)."""

    category_map: Path | None = Field(default=None, description=(
        "JSON obj_id -> category (and symmetry, model axes) for a public BOP dataset without fsnet sidecars "
        "(docs/data-pipeline.md)"))

    @field_validator("category_map")
    @classmethod
    def _readable_map(cls, value: Path | None) -> Path | None:
        if value is not None:
            if not value.is_file():
                raise ValueError(f"{str(value)!r} is not a file")
            load_category_map(value)  # a bad entry stops the command before anything starts
        return value

    def object_mappings(self) -> dict[int, ObjectMapping] | None:
        """The map read from ``category_map``, None without one."""
        return load_category_map(self.category_map) if self.category_map else None


__all__ = ["CategoryMapSettings"]
