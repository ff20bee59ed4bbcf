"""Cost of running the method on a pair: wall seconds and peak resident memory."""

from __future__ import annotations

from texmorph.metric import PairData

__all__ = ["cost"]


def cost(pair: PairData) -> dict[str, float]:
    """``{"seconds": ..., "peak_memory_mb": ...}`` from ``pair.cost``, omitting values not reported."""
    values = {"seconds": pair.cost.seconds, "peak_memory_mb": pair.cost.peak_memory_mb}
    return {k: float(v) for k, v in values.items() if v is not None}
