"""The per-object preprocessing the service uses: the training code's own (shared/data).

Keeping one implementation for training and inference is what keeps their inputs alike; this
module only adapts it to the estimator's :data:`CropFn` signature.
"""

from __future__ import annotations

from shared.inference.estimator import CropFn


def training_crop() -> CropFn:
    """The crop of shared/data as a :data:`CropFn`; raises RuntimeError in a build without it."""
    try:
        import shared.data  # noqa: F401  (lands with the model issue)
    except ImportError:
        raise RuntimeError("this build has no per-object preprocessing (shared.data); cannot serve") from None
    raise RuntimeError("shared.data is present but training_crop is not wired to it yet")
