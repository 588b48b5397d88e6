"""A tuning's records: each trial, and the result (best, status, tables) with its JSON, TOML and summary."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..tuned import _toml_ready
from .budget import Budget

__all__ = ["Trial", "TuningResult"]


@dataclass
class Trial:
    """One evaluated parameter set.

    Attributes
    ----------
    number : int
        Optuna's trial number (-1: the preset's own gains, a reference outside the search).
    params : dict
        The searched values (knobs; ``adaptation_ratio`` as its fraction of feedback_ratio;
        SI gains as their factor on the base).
    table : dict
        The ``[controllers.NAME]`` table it ran.
    rms_error, chattering, control_effort : ndarray, shape (P, n)
        Per plant (row 0 nominal) and joint; empty when it could not be built.
    score : float
        max RMS over plants and joints (inf: diverged or not built).
    achieved : ndarray, shape (n,)
        max over the plants of the budget's metric (chattering without a budget).
    ratio : float
        max_j achieved_j / X_j (0 without a budget; inf when not built or diverged).
    diverged, funnel_violations : int
        Plants that diverged / left the funnel after the transient.
    error : str
        Why it could not be built or diverged ("" otherwise).
    saturated : float
        The largest fraction, over plants and joints, of the steps after the transient with the
        command at the saturation limit (a run's status is "degraded" above
        :data:`adaptive_rb.metrics.SATURATION_TOLERANCE`).
    over_effort : float
        max |u| / effort limit over plants, joints and the steps after the transient (> 1: degraded).
    spectral : ndarray, shape (P, n)
        The spectral chattering per plant and joint: RMS of u above 0.05/T, N or N·m
        (:func:`adaptive_rb.metrics.high_frequency_rms`); empty when it could not be built.
    """

    number: int
    params: dict
    table: dict
    rms_error: np.ndarray
    chattering: np.ndarray
    control_effort: np.ndarray
    score: float
    achieved: np.ndarray
    ratio: float
    diverged: int = 0
    funnel_violations: int = 0
    error: str = ""
    saturated: float = 0.0
    over_effort: float = 0.0
    spectral: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def healthy(self) -> bool:
        """The health rules of a run's status (:func:`adaptive_rb.metrics.degradations`) on every plant: no more
        than SATURATION_TOLERANCE of the steps at the saturation limit, |u| within the effort limits."""
        from ..metrics import SATURATION_TOLERANCE

        return self.saturated <= SATURATION_TOLERANCE and self.over_effort <= 1.0

    @property
    def feasible(self) -> bool:
        """Finite, within the budget and healthy: what the tuner may return as its best."""
        return math.isfinite(self.score) and self.ratio <= 1.0 and self.healthy

    def to_dict(self) -> dict:
        """JSON-ready (NaN and inf, inside arrays too, as None)."""
        return _clean({k: getattr(self, k) for k in ("number", "params", "table", "rms_error", "chattering",
                                                        "control_effort", "score", "achieved", "ratio", "diverged",
                                                        "funnel_violations", "error", "saturated", "over_effort",
                                                        "spectral")})

    @classmethod
    def from_dict(cls, d: dict) -> "Trial":
        arr = lambda x: np.asarray(x if x is not None else [], dtype=float)  # noqa: E731
        inf = lambda x: float("inf") if x is None else float(x)  # noqa: E731
        return cls(int(d["number"]), dict(d["params"]), dict(d["table"]), arr(d["rms_error"]), arr(d["chattering"]),
                   arr(d["control_effort"]), inf(d["score"]), arr(d["achieved"]), inf(d["ratio"]),
                   int(d["diverged"]), int(d["funnel_violations"]), str(d["error"]),
                   float(d.get("saturated", 0.0)), inf(d.get("over_effort", 0.0)), arr(d.get("spectral")))


@dataclass
class TuningResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    preset, controller : str
    joint_names : list of str
    budget : Budget or None
    settings : dict
        trials, batch, plants, perturb, seed, duration, transient, integrator, substeps.
    trials : list of Trial
        In evaluation order.
    best : Trial
    status : str
        "bound", "slack", "infeasible" (module Notes) or "unconstrained" (no budget).
    reference : Trial or None
        The preset's own table for this controller, run on the same plants (not searched).
    evaluations : int
        Trials simulated by this call (0 when it came from the cache).
    cached : bool
    """

    preset: str
    controller: str
    joint_names: list
    budget: Budget | None
    settings: dict
    trials: list
    best: Trial
    status: str
    reference: Trial | None = None
    evaluations: int = 0
    cached: bool = False
    key: str = ""
    units: list = field(default_factory=list)  # "m" | "rad" per joint (empty: unknown, figures in SI)

    @property
    def table(self) -> dict:
        """The tuned ``[controllers.NAME]`` table (knobs, plus the preset's options the scaling leaves alone)."""
        return dict(self.best.table)

    def to_toml(self) -> str:
        """``[controllers.NAME]`` as TOML, with how it was tuned in the header comments."""
        from ..defaults import preset_toml

        b = self.best
        header = (f"Tuned by adaptive-rb tune on preset {self.preset!r}: controller {self.controller}, budget "
                  f"{self.budget or 'none'}, status {self.status}\n"
                  f"{self.settings['trials']} trials, {self.settings['plants']} perturbed plants (perturb "
                  f"{self.settings['perturb']:g}) + nominal, seed {self.settings['seed']}, "
                  f"{self.settings['duration']:g} s runs (transient {self.settings['transient']:g} s)\n"
                  f"worst RMS per joint {self.rms_text()}; achieved {self.achieved_text()}\n"
                  f"apply: adaptive-rb run PRESET --controller {self.controller} --gains THIS_FILE.toml "
                  f"(or compare PRESET --gains THIS_FILE.toml)")
        return preset_toml({"controllers": {self.controller: _toml_ready(self.table)}}, header=header)

    def achieved_text(self) -> str:
        """``chattering 812.3 N/s, 40.1 N/s (budget ...)``: the budget's metric per joint, with units."""
        from .._units import EFFORT

        kind = self.budget.kind if self.budget else "chattering"
        per = "/s" if kind == "chattering" else ""
        unit = [f" {EFFORT[u]}{per}" for u in self.units] if len(self.units) == len(self.joint_names) else \
            [f" (SI: N{per} or N·m{per})" if i == len(self.joint_names) - 1 else "" for i in range(len(self.joint_names))]
        text = lambda xs: ", ".join(f"{x:.6g}{u}" for x, u in zip(xs, unit))  # noqa: E731
        return f"{kind} {text(self.best.achieved)}" + (f" (budget {text(self.budget.value)})" if self.budget else "")

    def rms_text(self) -> str:
        """The best trial's worst RMS error per joint over the plants, with units (µm, mrad, ...)."""
        from .._units import position

        worst = _worst(self.best.rms_error) or []
        if len(self.units) != len(worst):
            return "[" + ", ".join(f"{x:.4g}" for x in worst) + "] (SI: m or rad)"
        return "[" + ", ".join(position(x, u) for x, u in zip(worst, self.units)) + "]"

    def summary(self) -> dict:
        """JSON-ready: budget, achieved, status, the tuned table, and every trial's (RMS, chattering) per joint."""
        b = self.best
        return _clean({
            "preset": self.preset, "controller": self.controller, "joint_names": self.joint_names,
            "units": self.units, "budget": None if self.budget is None else {"kind": self.budget.kind, "value": list(self.budget.value)},
            "achieved": b.achieved, "achieved_ratio": b.ratio, "status": self.status, "score": b.score,
            "rms_error_worst": _worst(b.rms_error), "chattering_worst": _worst(b.chattering),
            "effort_worst": _worst(b.control_effort), "chattering_spectral_worst": _worst(b.spectral),
            "table": self.table, "settings": self.settings,
            "evaluations": self.evaluations, "cached": self.cached,
            "reference": None if self.reference is None else {
                "rms_error_worst": _worst(self.reference.rms_error), "chattering_worst":
                    _worst(self.reference.chattering), "effort_worst": _worst(self.reference.control_effort),
                "score": self.reference.score, "diverged": self.reference.diverged},
            "trials": [{"number": t.number, "rms_error_worst": _worst(t.rms_error),
                        "chattering_worst": _worst(t.chattering), "effort_worst": _worst(t.control_effort),
                        "chattering_spectral_worst": _worst(t.spectral), "feasible": t.feasible, "score": t.score} for t in self.trials],
        })

    def to_dict(self) -> dict:
        return {"preset": self.preset, "controller": self.controller, "joint_names": list(self.joint_names),
                "budget": None if self.budget is None else {"kind": self.budget.kind, "value": list(self.budget.value)},
                "settings": self.settings, "trials": [t.to_dict() for t in self.trials],
                "best": self.trials.index(self.best), "status": self.status, "key": self.key, "units": self.units,
                "reference": None if self.reference is None else self.reference.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> "TuningResult":
        trials = [Trial.from_dict(t) for t in d["trials"]]
        budget = None if d["budget"] is None else Budget(d["budget"]["kind"], tuple(d["budget"]["value"]))
        ref = None if d.get("reference") is None else Trial.from_dict(d["reference"])
        return cls(d["preset"], d["controller"], list(d["joint_names"]), budget, dict(d["settings"]), trials,
                   trials[int(d["best"])], d["status"], ref, 0, True, d.get("key", ""), list(d.get("units", [])))


def _clean(obj):
    """``_jsonable`` that also turns the NaN and inf inside arrays into None (strict JSON)."""
    from ..experiments import _jsonable

    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return _jsonable(obj)


def _worst(a: np.ndarray) -> list | None:
    a = np.asarray(a, dtype=float)
    return None if a.size == 0 else np.max(a, axis=0).tolist()
