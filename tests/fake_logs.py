"""Synthetic SimResult logs for the file tests (numpy and adaptive_rb.log only: quick to import in a child)."""
import numpy as np

from adaptive_rb.log import _ARRAYS, SimResult


def big_result(n_steps: int, seed: int, writer: str) -> SimResult:
    """Random arrays, so that compression takes real time (~1 s per 150 000 steps); ``meta["writer"]`` names it."""
    rng = np.random.default_rng(seed)
    arrays = {name: rng.standard_normal((n_steps, 2)) for name in _ARRAYS[1:]}
    return SimResult(t=np.arange(n_steps) * 1e-3, **arrays, diagnostics={"s": rng.standard_normal((n_steps, 2))},
                     meta={"writer": writer, "seed": seed})
