"""The committed OpenAPI schema of the inference server, docs/schemas/openapi.json.

A change to a message, a route or a problem changes the HTTP contract; the snapshot makes that change
visible in review, and tests/services/test_openapi_snapshot.py fails until it is regenerated::

    python -m fsnet.services.infer.openapi_snapshot [PATH]   # PATH defaults to docs/schemas/openapi.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from fsnet.services.infer.app import create_app
from fsnet.services.infer.service import InferenceService
from fsnet.services.infer.settings import InferSettings

SNAPSHOT = Path(__file__).resolve().parents[2] / "docs" / "schemas" / "openapi.json"
REGENERATE = "python -m fsnet.services.infer.openapi_snapshot"


def live_openapi() -> dict[str, Any]:
    """The schema /openapi.json serves; building it needs no model and no running server."""
    return create_app(InferenceService(InferSettings(runs_dir=Path("/nonexistent")))).openapi()


def render(schema: dict[str, Any]) -> str:
    """Pretty, with sorted keys, so a change reads as a small diff."""
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str]) -> None:
    path = Path(argv[0]) if argv else SNAPSHOT
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(live_openapi()), encoding="utf-8")


if __name__ == "__main__":
    main(sys.argv[1:])
