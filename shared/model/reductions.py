"""The channel-wise maximum over points (the global features, the 3DGC pooling, the decoders' max over points).

``Tensor.max(dim)`` computes the arg-max too, and on the CPU that costs 13 to 25 times as long as the maximum
alone (``amax``: 0.04 against 0.5 ms for 512 points of 512 channels, one thread). The arg-max is what routes a
gradient to one maximum among equal ones (duplicate points give exact ties), so it is kept wherever a gradient
can flow; the values are the same either way.
"""

from __future__ import annotations

import torch


def max_over(values: torch.Tensor, dim: int) -> torch.Tensor:
    """``values.max(dim).values``: by ``amax`` where no gradient is recorded, so without the arg-max."""
    if torch.is_grad_enabled() and values.requires_grad:
        return values.max(dim=dim).values
    return values.amax(dim=dim)
