"""Training checkpoints: exact round trip, no pickle, atomic under kill -9, pruning."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch

from fsnet.shared.train.checkpoint import (
    CHECKPOINTS_DIR,
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    recorded_step,
    rng_state,
    save_checkpoint,
    set_rng_state,
)


def tiny_model_and_optimizer(seed: int = 0):
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ReLU(), torch.nn.Linear(8, 2))
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(3):
        opt.zero_grad()
        model(torch.randn(5, 4)).square().sum().backward()
        opt.step()
    return model, opt


def test_round_trip_restores_weights_optimizer_and_rng(tmp_path):
    model, opt = tiny_model_and_optimizer()
    np_rng = np.random.default_rng(5)
    np_rng.random(3)
    torch_gen = torch.Generator().manual_seed(9)
    state = rng_state({"data": np_rng, "augment": torch_gen})
    saved = save_checkpoint(tmp_path, 30, model.state_dict(), {"preset": "test"}, opt,
                            {"rng": state, "config": {"lr": 0.01}})
    assert saved.path.name == "step-000030" and len(saved.sha256) == 64 and saved.nbytes > 0
    expected_np, expected_torch = np_rng.random(4), torch.rand(3, generator=torch_gen)

    loaded = load_checkpoint(latest_checkpoint(tmp_path))
    model2, opt2 = tiny_model_and_optimizer(seed=1)
    model2.load_state_dict(loaded.model_state)
    opt2.load_state_dict(loaded.optimizer_state)
    for a, b in zip(model.state_dict().values(), model2.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    # One more identical step must give identical weights: the optimizer state is exact.
    x = torch.randn(5, 4)
    for m, o in ((model, opt), (model2, opt2)):
        o.zero_grad()
        m(x).square().sum().backward()
        o.step()
    for a, b in zip(model.parameters(), model2.parameters(), strict=True):
        assert torch.equal(a, b)
    np_rng2, torch_gen2 = np.random.default_rng(0), torch.Generator()
    set_rng_state(loaded.train_state["rng"], {"data": np_rng2, "augment": torch_gen2})
    assert np.array_equal(np_rng2.random(4), expected_np)
    assert torch.equal(torch.rand(3, generator=torch_gen2), expected_torch)
    assert loaded.train_state["step"] == 30 and loaded.model_json == {"preset": "test"}
    assert recorded_step(saved.path) == 30 and recorded_step(None) == 0


def test_keep_last_k_and_latest(tmp_path):
    model, opt = tiny_model_and_optimizer()
    for step in (10, 20, 30, 40):
        save_checkpoint(tmp_path, step, model.state_dict(), {}, opt, {}, keep_last=2)
    names = sorted(p.name for p in (tmp_path / CHECKPOINTS_DIR).iterdir())
    assert names == ["LATEST", "step-000030", "step-000040"]
    assert latest_checkpoint(tmp_path).name == "step-000040"


def test_leftovers_of_a_killed_write_are_cleaned_up(tmp_path):
    model, opt = tiny_model_and_optimizer()
    root = tmp_path / CHECKPOINTS_DIR
    root.mkdir()
    (root / ".LATEST.tmp-4242-0123abcd").write_text("step-000009\n")  # a LATEST write cut short by a kill
    (root / ".step-000009.tmp-4242-0123abcd").mkdir()  # a checkpoint folder cut short
    save_checkpoint(tmp_path, 10, model.state_dict(), {}, opt, {}, keep_last=2)
    assert sorted(p.name for p in root.iterdir()) == ["LATEST", "step-000010"]


def test_missing_and_incomplete_checkpoints(tmp_path):
    assert latest_checkpoint(tmp_path) is None
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "model.safetensors").write_bytes(b"")
    with pytest.raises(CheckpointError, match="not a complete checkpoint"):
        load_checkpoint(tmp_path / "half")


_WRITER = textwrap.dedent("""
    import sys, torch
    from fsnet.shared.train.checkpoint import save_checkpoint
    torch.manual_seed(0)
    model = torch.nn.Linear(256, 256)
    step = 0
    while True:
        step += 1
        with torch.no_grad():
            model.weight.fill_(float(step))
        save_checkpoint(sys.argv[1], step, model.state_dict(), {"step": step}, None, {}, keep_last=2)
        print(step, flush=True)
""")


@pytest.mark.slow
def test_kill_minus_9_mid_write_leaves_a_loadable_checkpoint(tmp_path):
    rng = np.random.default_rng(0)
    for trial in range(4):
        run = tmp_path / f"run{trial}"
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(run)], stdout=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONPATH": os.getcwd()})
        assert proc.stdout.readline().strip() == "1"  # at least one checkpoint is complete
        time.sleep(float(rng.uniform(0.05, 0.4)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        latest = load_checkpoint(latest_checkpoint(run))
        step = latest.model_json["step"]
        assert latest.train_state["step"] == step
        assert torch.all(latest.model_state["weight"] == float(step))
