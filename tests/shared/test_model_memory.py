"""Keeping freed memory for reuse: a freed large tensor's pages are not faulted in again (in a child process,
since the setting is the process's for good)."""

from __future__ import annotations

import json
import subprocess
import sys

_PROBE = """
import json, resource, torch
from fsnet.shared.model.memory import retain_freed_memory

def faults_per_block(rounds):
    out = []
    for _ in range(rounds):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        block = torch.ones(64 * 2**20 // 4)  # 64 MB, above glibc's largest mmap threshold
        del block
        out.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    return out

default = faults_per_block(4)
applied = retain_freed_memory()
retained = faults_per_block(8)
print(json.dumps({"default": default, "applied": applied, "again": retain_freed_memory(), "retained": retained}))
"""


def test_retained_memory_is_reused_without_page_faults():
    result = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120, check=True)
    found = json.loads(result.stdout)
    pages = 64 * 2**20 // 4096
    assert found["applied"] and found["again"]
    # glibc's defaults: every 64 MB block is a fresh mapping, all its pages faulted in on first touch.
    assert all(f >= pages // 2 for f in found["default"]), found
    # Kept: once the heap has grown to hold the block, reusing it faults nothing in.
    assert all(f < pages // 100 for f in found["retained"][-4:]), found
