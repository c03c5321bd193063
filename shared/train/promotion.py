"""Gated promotion: a checkpoint is announced as servable only when it scores at least as well as the
model the servers serve, on a fixed validation set.

The score is ``rot_err_deg_mean + trans_err_cm_mean`` of :class:`~fsnet.shared.train.validation.Validator`
(per-category means, then their mean; the Y-axis angle for symmetric objects): lower is better, and a
degree weighs as much as a centimetre, the pairing the NOCS thresholds (5°5cm, 10°5cm) use. A candidate is
promoted when its score is at most the served one; the first candidate of a run without a baseline is.
The gate scores the checkpoint's own files (what servers would load), not the live model.

Every decision is a row of ``promotion.csv`` in the run folder (shared/train/promotion_log.py); a resumed
run takes its served score from the last promoted row, so restarts keep the gate's bar. A promoted
checkpoint's model files are also copied to ``<run>/promoted/``, which ``--keep-last`` never prunes: a
server pointed at it (``fsnet serve --checkpoint <run>/promoted``, as ``fsnet up`` does) serves only
promoted models, from files, across restarts. The gate scores with one draw per object (the plain eval
forward), on the CPU.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import torch

from fsnet.shared.files import write_atomic
from fsnet.shared.model.checkpoint import MODEL_JSON, MODEL_WEIGHTS, load_model
from fsnet.shared.train.promotion_log import PROMOTED_DIR, PromotionDecision, record_decision
from fsnet.shared.train.validation import Validator

log = logging.getLogger(__name__)


def gate_score(figures: dict[str, float]) -> float:
    """The promotion criterion of a validation result (see the module docstring); lower is better."""
    return figures["rot_err_deg_mean"] + figures["trans_err_cm_mean"]


def copy_model(checkpoint: Path, directory: Path) -> Path:
    """Copy a checkpoint's model files (weights, then config, each atomically) into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    for name in (MODEL_WEIGHTS, MODEL_JSON):
        write_atomic(directory / name, (Path(checkpoint) / name).read_bytes())
    return directory


class PromotionGate:
    """Scores candidates on ``validator``'s fixed samples; see the module docstring."""

    def __init__(self, validator: Validator, run_dir: Path, served_score: float | None = None,
                 device: torch.device | str = "cpu"):
        self.validator = validator
        self.run_dir = Path(run_dir)
        self.device = torch.device(device)
        self.served_score = served_score

    def score(self, checkpoint: Path) -> float:
        # Building the network draws its initial weights from the global generator, which training is using:
        # forked, so a gated run draws what an uninterrupted and a resumed run draw.
        with torch.random.fork_rng(devices=[]):
            model = load_model(checkpoint, device=self.device)
        return gate_score(self.validator.evaluate(model, self.device))

    def consider(self, checkpoint: Path, step: int) -> PromotionDecision:
        """Score ``checkpoint`` and promote it when it is at least as good as the served model."""
        score = self.score(checkpoint)
        bar = self.served_score
        promoted = math.isfinite(score) and (bar is None or score <= bar)
        decision = PromotionDecision(step, score, bar, promoted, self.validator.fingerprint)
        if promoted:
            self.served_score = score
            copy_model(checkpoint, self.run_dir / PROMOTED_DIR)
        record_decision(self.run_dir, decision)
        log.info("candidate step %d scored %.3f (served %s): %s", step, score,
                 "-" if bar is None else f"{bar:.3f}", "promoted" if promoted else "held back")
        return decision
