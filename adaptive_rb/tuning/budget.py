"""The budget a tuned controller must keep: a per-joint bound on the chattering or the effort, and the default one."""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from ..presets import Preset

__all__ = ["Budget", "reference_budget", "BUDGET_KINDS"]

BUDGET_KINDS = ("chattering", "effort")


@dataclass(frozen=True)
class Budget:
    """A per-joint bound on the chattering or the effort.

    Parameters
    ----------
    kind : {"chattering", "effort"}
        Chattering: total variation of u per second (N/s or N·m/s); effort: RMS of u
        (N or N·m), as :mod:`adaptive_rb.metrics`.
    value : float or ndarray, shape (n,)
        X_j > 0, per joint (a scalar applies to every joint).
    """

    kind: str
    value: tuple

    def __post_init__(self):
        if self.kind not in BUDGET_KINDS:
            raise ValueError(f"Budget.kind must be one of {BUDGET_KINDS}; got {self.kind!r}")
        arr = np.atleast_1d(np.asarray(self.value, dtype=float))
        if arr.ndim != 1 or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
            raise ValueError(f"Budget.value ({self.kind}) must be finite and > 0, a scalar or one per joint; "
                             f"got {self.value!r}")
        object.__setattr__(self, "value", tuple(float(x) for x in arr))

    @classmethod
    def parse(cls, text: str) -> "Budget":
        """``"chattering=5000"`` or ``"effort=12,6"`` (one value per joint) → Budget."""
        if not isinstance(text, str) or "=" not in text:
            raise ValueError(f"--budget expects KIND=X with KIND one of {BUDGET_KINDS} (e.g. chattering=5000 or "
                             f"chattering=5000,6600 per joint); got {text!r}")
        kind, raw = (s.strip() for s in text.split("=", 1))
        if kind not in BUDGET_KINDS:
            from .._validate import unknown_name

            raise unknown_name("--budget kind", kind, BUDGET_KINDS)
        try:
            values = [float(x) for x in raw.split(",")]
        except ValueError:
            raise ValueError(f"--budget {kind}= must be numbers separated by commas; got {raw!r}") from None
        return cls(kind, tuple(values))

    def per_joint(self, n: int) -> np.ndarray:
        """X, shape (n,); refuses a vector of another length."""
        arr = np.asarray(self.value, dtype=float)
        if arr.size == 1:
            return np.full(n, arr[0])
        if arr.size != n:
            raise ValueError(f"Budget.value ({self.kind}) must be a scalar or have {n} entries (one per joint); "
                             f"got {len(arr)}: {list(self.value)}")
        return arr

    def __str__(self) -> str:
        return f"{self.kind}=" + ",".join(f"{x:.6g}" for x in self.value)


def reference_budget(preset: Preset, controller: str = "robust_adaptive", duration: float = 10.0,
                     transient: float = 2.0) -> Budget:
    """The chattering ``controller`` has at the preset's own gains: the default budget of a fair comparison.

    Per joint, on the nominal plant, over the tuning window (``duration`` s, RMS and chattering after
    ``transient`` s), rounded to 4 significant digits: "at robust adaptive's chattering" is the
    question of the funnel's claim (does it buy accuracy at equal chattering?).
    """
    from ..metrics import chattering

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = preset.simulate(controller, duration=duration, progress=False)
    return Budget("chattering", tuple(float(f"{x:.4g}") for x in chattering(res, transient)))
