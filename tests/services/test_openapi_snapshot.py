"""The committed OpenAPI schema (docs/schemas/openapi.json) is the one the server serves."""

from __future__ import annotations

import difflib
import json

from fsnet.services.infer.openapi_snapshot import REGENERATE, SNAPSHOT, main


def test_the_committed_snapshot_is_the_live_schema(tmp_path):
    # Written by the regeneration command's own code, so the command the failure names is the one that fixes it.
    live = tmp_path / "openapi.json"
    main([str(live)])
    committed, generated = SNAPSHOT.read_text(encoding="utf-8"), live.read_text(encoding="utf-8")
    diff = "".join(list(difflib.unified_diff(committed.splitlines(True), generated.splitlines(True),
                                             "docs/schemas/openapi.json", "live"))[:60])
    assert committed == generated, f"the OpenAPI schema changed; regenerate the snapshot with `{REGENERATE}`:\n{diff}"


def test_the_snapshot_has_both_estimate_bodies_from_their_models():
    schema = json.loads(SNAPSHOT.read_text(encoding="utf-8"))
    content = schema["paths"]["/estimate"]["post"]["requestBody"]["content"]
    assert content["application/json"]["schema"] == {"$ref": "#/components/schemas/EstimateRequest"}
    multipart = schema["components"]["schemas"][content["multipart/form-data"]["schema"]["$ref"].split("/")[-1]]
    assert multipart["required"] == ["meta", "depth"] and multipart["additionalProperties"] is False
    assert multipart["properties"]["meta"] == {"$ref": "#/components/schemas/EstimateMeta"}
    assert multipart["properties"]["depth"]["format"] == "binary"
    assert "depth_scale_m" in schema["components"]["schemas"]["EstimateMeta"]["properties"]
