"""Training: checkpoints, the training loop, distributed set-up (used by services/train)."""
