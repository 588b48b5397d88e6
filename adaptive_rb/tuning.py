"""Tune a controller to a chattering or effort budget, and compare controllers tuned alike.

:func:`tune` searches a controller's knobs (the dimensionless ones of
:mod:`adaptive_rb.scaling`; for a controller without knobs, its SI gains in log-space
around the preset's values) for the smallest worst-joint RMS error over the nominal
plant plus N perturbed ones (:func:`adaptive_rb.montecarlo.draw_plants`), subject to a
per-joint budget on the chattering (total variation of u per second) or the effort
(RMS of u). :func:`fair_compare` tunes every controller by the same search to the
same budget (cached), then compares them on the nominal plant.

Notes
-----
The search is Optuna's TPE sampler (seeded; constrained TPE, the constraint set
on each trial with ``Trial.set_constraint``; ``constant_liar`` so that a batch of asked trials spreads
out). Trials are asked ``batch`` at a time and simulated together in one lockstep
batch (:func:`adaptive_rb.batch.simulate_batch`, one controller per trial on its
own group of plants), then told. With a fixed seed the sequence of asks and tells is
fixed, so the result is reproducible (one process, ``n_jobs = 1``).

Per trial, over the P = 1 + N plants and the n joints, after the transient::

    score      = max_(p, j) RMS e_(p, j)                        (minimised; m or rad)
    achieved_j = max_p  C_(p, j)     C = chattering or effort  (N/s, N·m/s; N, N·m)
    constraint = max_j achieved_j / X_j − 1 ≤ 0                 (X = the budget)
    health     = max(max_(p, j) S_(p, j) / 0.01, max_(p, j) |u|_(p, j) / τ_max,j) − 1 ≤ 0

(S the fraction of the steps with the command at the saturation limit, τ_max the effort limits:
the rules under which a run's status is "degraded", :func:`adaptive_rb.metrics.degradations`,
so that a tuned table runs "ok"). A diverged run makes its trial infeasible (score inf). The best trial is the feasible
one of least score; without a feasible trial, the one of least constraint, marked
``"infeasible"``. A feasible best is ``"bound"`` when its largest achieved_j / X_j is
at least 0.9 (within 10 % of the budget), else ``"slack"``: the budget did not limit
it (it is below the budget at its best error).

Knob ranges (log-uniform; T the control period): bandwidth [0.002, 0.1]/T (PD/PID
[0.005, 0.25]/T), feedback_ratio [0.02, 0.9], finite_time_ratio [1e-3, 1],
adaptation_ratio = r · feedback_ratio with r in [1e-3, 0.5] (the discrete-time limit
η < κ_Γ holds by construction), noise_margin [1.5, 100], funnel_gain_ratio
[0.01, 2], funnel_cap_ratio [0.05, 1]. One value per knob for all joints (the
knobs are dimensionless, so one value means the same thing on every joint). SI gains
(controllers without knobs): the preset's value (or the model default) × [1/10, 10].
The first trial is always the default knobs (or the preset's SI gains).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from matplotlib.figure import Figure

    from .experiments import Comparison
    from .montecarlo import PlantDraws
    from .presets import Preset

from .tuned import _toml_ready, with_tuned  # noqa: F401 (with_tuned re-exported)

__all__ = ["Budget", "Trial", "TuningResult", "tune", "fair_compare", "plot_pareto", "search_space", "with_tuned",
           "reference_budget",
           "code_version", "cache_key", "add_subparser", "main", "BUDGET_KINDS", "DEFAULT_CACHE_DIR", "CACHE_ENV",
           "default_cache_dir"]

BUDGET_KINDS = ("chattering", "effort")
#: Where the tuning results are cached without $ADAPTIVE_RB_CACHE_DIR (:func:`default_cache_dir`).
DEFAULT_CACHE_DIR = Path("~/.cache/adaptive_rb/tuning")
#: The environment variable that moves the tuning cache (the test suite points it at a temporary folder).
CACHE_ENV = "ADAPTIVE_RB_CACHE_DIR"
#: A feasible best whose achieved/budget is at least this is "bound" (within 10 % of the budget).
BOUND_FRACTION = 0.9
#: Score and constraint told to the sampler for a trial that could not be built or diverged.
_PENALTY = 1e9
#: Simulated trials (one controller on all the plants) since import: the cache tests count them.
EVALUATIONS = 0


# ----------------------------------------------------------------- budget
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
            from ._validate import unknown_name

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
    from .metrics import chattering

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = preset.simulate(controller, duration=duration, progress=False)
    return Budget("chattering", tuple(float(f"{x:.4g}") for x in chattering(res, transient)))


# ------------------------------------------------------------ search space
@dataclass(frozen=True)
class Dimension:
    """One searched parameter: ``key`` log-uniform in [low, high].

    ``kind`` is "knob" (the value is the knob), "fraction" (adaptation_ratio = value ×
    feedback_ratio) or "si" (the SI gain = value × ``base``, shape (n,)).
    """

    key: str
    low: float
    high: float
    kind: str = "knob"
    base: tuple | None = None
    start: float = 1.0


def _knobs_of(name: str) -> list[str]:
    from .controllers import controller_parameters
    from .scaling import KNOBS

    return [k for k in controller_parameters(name) if k in KNOBS]


_KNOB_RANGES = {"feedback_ratio": (0.02, 0.9), "finite_time_ratio": (1e-3, 1.0), "noise_margin": (1.5, 100.0),
                "funnel_gain_ratio": (0.01, 2.0), "funnel_cap_ratio": (0.05, 1.0)}
_SI_KEYS = {"dob": ("control_bandwidth", "observer_bandwidth"), "adrc": ("control_bandwidth", "observer_bandwidth"),
            "eso_compensated": ("control_bandwidth", "observer_bandwidth", "friction_damping_limit")}
_SI_SPAN = 10.0


def search_space(preset: Preset, name: str) -> list[Dimension]:
    """The dimensions :func:`tune` searches for controller ``name`` on ``preset`` (module Notes)."""
    from .controllers import CONTROLLER_NAMES
    from .scaling import KNOBS

    if name not in CONTROLLER_NAMES:
        from ._validate import unknown_name

        raise unknown_name("controller", name, CONTROLLER_NAMES)
    T = float(preset.simulation["control_dt"])
    knobs = _knobs_of(name)
    dims: list[Dimension] = []
    if knobs:
        for key in knobs:
            if key == "bandwidth":
                lo, hi, start = ((0.005 / T, 0.25 / T, 0.05 / T) if name in ("pd", "pid") else
                                 (0.002 / T, 0.1 / T, 0.02 / T))
                dims.append(Dimension(key, lo, hi, start=start))
            elif key == "adaptation_ratio":
                r0 = KNOBS["adaptation_ratio"][0] / KNOBS["feedback_ratio"][0]
                dims.append(Dimension(key, 1e-3, 0.5, kind="fraction", start=r0))
            elif key in _KNOB_RANGES:
                lo, hi = _KNOB_RANGES[key]
                dims.append(Dimension(key, lo, hi, start=float(KNOBS[key][0])))
            else:  # a knob added to scaling.KNOBS later: a decade either side of its default
                d = float(KNOBS[key][0])
                dims.append(Dimension(key, d / _SI_SPAN, d * _SI_SPAN, start=d))
        return dims
    # no knobs: its SI gains, log-space around the preset's values (or the model defaults)
    plant = preset.build_plant()
    ctrl = _build(preset, name, _base_table(preset, name, {}), plant)
    table = _preset_table(preset, name)
    keys = list(_SI_KEYS.get(name, ()))
    keys += [k for k, v in table.items() if k not in keys and _positive_numeric(v)]
    for key in keys:
        base = table.get(key, getattr(ctrl, key, None))
        if not _positive_numeric(base):
            continue
        b = np.broadcast_to(np.asarray(base, dtype=float), (preset.n_joints,))
        dims.append(Dimension(key, 1 / _SI_SPAN, _SI_SPAN, kind="si", base=tuple(float(x) for x in b)))
    if not dims:
        raise ValueError(f"tune: controller {name!r} has no knobs and no positive numeric gains to search on preset "
                         f"{preset.name!r}")
    return dims


def _positive_numeric(value) -> bool:
    if isinstance(value, (bool, str)) or value is None:
        return False
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.ndim <= 1 and arr.size > 0 and bool(np.all(np.isfinite(arr)) and np.all(arr > 0))


def _preset_table(preset: Preset, name: str) -> dict:
    """The preset's ``[controllers.NAME]``; for adaptive_gain_matched without one, robust_adaptive's (its definition)."""
    if name == "adaptive_gain_matched" and name not in preset.controller_names:
        return preset.gains("robust_adaptive")
    return preset.gains(name)


#: SI keys kept out of a knob trial's table besides the scaled ones: ε_0 is tied to the ε_∞ the knobs set
#: (None: from s(0), at least a multiple of ε_∞).
_DROPPED = ("funnel_initial",)


def _base_table(preset: Preset, name: str, params: dict[str, float]) -> dict:
    """The controller table of a trial: the preset's table without the keys the scaling computes, plus the knobs."""
    from .scaling import SCALED_KEYS

    table = _preset_table(preset, name)
    if not _knobs_of(name):
        return {**table, **params}
    family = "robust_adaptive" if name == "adaptive_gain_matched" else name
    scaled = set(SCALED_KEYS.get(family, ()))
    from .scaling import KNOBS

    kept = {k: v for k, v in table.items() if k not in scaled and k not in KNOBS and k not in _DROPPED
            and k != "scaling"}
    return {**kept, **params}


def _table(dims: Sequence[Dimension], values: dict[str, float], preset: Preset, name: str) -> dict:
    params: dict[str, Any] = {}
    for d in dims:
        x = float(values[d.key])
        if d.kind == "knob":
            params[d.key] = x
        elif d.kind == "si":
            params[d.key] = [float(b * x) for b in d.base] if len(set(d.base)) > 1 else float(d.base[0] * x)
    for d in dims:
        if d.kind == "fraction":
            kg = params.get("feedback_ratio", 0.3)
            params[d.key] = float(values[d.key]) * kg
    return _base_table(preset, name, params)


def _build(preset: Preset, name: str, table: dict, plant):
    """The controller of a trial's ``table``, built as ``compare`` builds it (:meth:`Preset.build_controller`:
    the same model, sensor and reference, so the knobs tuned are the SI gains compared)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return preset.build_controller(name, plant=plant, table=table)


# ------------------------------------------------------------ evaluation
class _Metered:
    """A controller that also totals |u_(k+1) − u_k| over t ≥ transient (as metrics.chattering does), and the
    health figures of :func:`adaptive_rb.metrics.degradations` there: the steps with |u| at the saturation
    limit and the peak |u|."""

    def __init__(self, ctrl, transient: float, saturation=None):
        self._ctrl = ctrl
        self._transient = float(transient)
        self._saturation = saturation  # (n,) N or N·m, or None
        self.tv = None
        self.steps = 0
        self._prev = None
        self.saturated = None  # steps with |u| >= the limit, per run and joint
        self.peak = None       # max |u|, per run and joint

    def __getattr__(self, item):
        return getattr(self._ctrl, item)

    def reset(self, *args, **kwargs):
        self.tv, self.steps, self._prev, self.saturated, self.peak = None, 0, None, None, None
        return self._ctrl.reset(*args, **kwargs)

    def update(self, t, q, v, ref):
        u = self._ctrl.update(t, q, v, ref)
        if t >= self._transient:
            ua = np.array(u, dtype=float)
            if self._prev is None:
                self.tv = np.zeros_like(ua)
                self.saturated, self.peak = np.zeros_like(ua), np.zeros_like(ua)
            else:
                self.tv += np.abs(ua - self._prev)
            if self._saturation is not None:
                self.saturated += np.abs(ua) >= self._saturation
            self.peak = np.maximum(self.peak, np.abs(ua))
            self._prev = ua
            self.steps += 1
        return u

    def chattering(self, dt: float) -> np.ndarray:
        """Σ|Δu| / (steps · dt) per run and joint, shape (runs, n); zeros with fewer than 2 steps."""
        if self.tv is None or self.steps < 2:
            return np.zeros_like(self._prev) if self._prev is not None else np.zeros(0)
        return self.tv / (self.steps * dt)

    def health(self) -> tuple[np.ndarray, np.ndarray]:
        """(fraction of the steps after the transient with |u| at the saturation limit, peak |u| there), each
        per run and joint; zeros before any step."""
        if self.peak is None:
            return np.zeros(0), np.zeros(0)
        return self.saturated / max(self.steps, 1), self.peak


def _plants(preset: Preset, plants: int, perturb: float, seed: int) -> PlantDraws:
    """The nominal plant (row 0) and ``plants`` perturbed ones."""
    from .montecarlo import PlantDraws, draw_plants

    nominal = draw_plants(preset, 1, 0.0, seed)
    if plants == 0:
        return nominal
    drawn = draw_plants(preset, plants, perturb, seed)
    keys = ("inertia_scale", "coulomb", "static", "viscous", "deadzone_right", "deadzone_left", "disturbance",
            "sensor_seed")
    return PlantDraws(drawn.perturb, drawn.seed, **{k: np.concatenate([getattr(nominal, k), getattr(drawn, k)])
                                                   for k in keys})


def _simulate(preset: Preset, name: str, tables: list[dict], draws: PlantDraws, sim: dict) -> list[dict]:
    """Every table on every plant of ``draws`` in one lockstep batch; per table its metrics (P, n)."""
    global EVALUATIONS
    from .batch import simulate_batch

    nominal = preset.build_plant()
    if nominal.unmodelled:  # the batch has no delay, current loop or transmission: refuse, never drop them
        raise ValueError(f"preset {str(preset.path)!r}: plant.delay, plant.current_loop and plant.transmission are "
                         f"not supported by batched tuning; unset them")
    out: list[dict | None] = [None] * len(tables)
    saturation = None if nominal.saturation is None else np.broadcast_to(
        np.asarray(nominal.saturation.limit, dtype=float), (preset.n_joints,))
    effort = np.asarray(nominal.robot.limits.effort, dtype=float)
    ctrls, where = [], []
    for i, table in enumerate(tables):
        try:
            ctrls.append(_Metered(_build(preset, name, table, nominal), sim["transient"], saturation))
            where.append(i)
        except (ValueError, TypeError) as exc:
            out[i] = {"error": str(exc)}
    if ctrls:
        P = draws.runs
        plant = draws.repeat(len(ctrls)).batch_plant(preset)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = simulate_batch(plant, ctrls, preset.build_reference(), sim["duration"], substeps=sim["substeps"],
                                 integrator=sim["integrator"], transient=sim["transient"], q0=sim.get("q0"),
                                 v0=sim.get("v0"))
        dt = float(preset.simulation["control_dt"])
        for c, (i, ctrl) in enumerate(zip(where, ctrls)):
            sl = slice(c * P, (c + 1) * P)
            saturated, peak = ctrl.health()
            out[i] = {"rms_error": res.rms_error[sl], "chattering": ctrl.chattering(dt),
                      "saturated": saturated, "over_effort": peak / effort,
                      "control_effort": res.control_effort[sl], "diverged": int(res.diverged[sl].sum()),
                      "funnel_violations": int((res.funnel_violations[sl].sum(axis=1) > 0).sum()),
                      "messages": [m for m in res.messages[sl] if m]}
        EVALUATIONS += len(ctrls)
    return out  # type: ignore[return-value]


# --------------------------------------------------------------- results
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

    @property
    def healthy(self) -> bool:
        """The health rules of a run's status (:func:`adaptive_rb.metrics.degradations`) on every plant: no more
        than SATURATION_TOLERANCE of the steps at the saturation limit, |u| within the effort limits."""
        from .metrics import SATURATION_TOLERANCE

        return self.saturated <= SATURATION_TOLERANCE and self.over_effort <= 1.0

    @property
    def feasible(self) -> bool:
        """Finite, within the budget and healthy: what the tuner may return as its best."""
        return math.isfinite(self.score) and self.ratio <= 1.0 and self.healthy

    def to_dict(self) -> dict:
        """JSON-ready (NaN and inf, inside arrays too, as None)."""
        return _clean({k: getattr(self, k) for k in ("number", "params", "table", "rms_error", "chattering",
                                                        "control_effort", "score", "achieved", "ratio", "diverged",
                                                        "funnel_violations", "error", "saturated", "over_effort")})

    @classmethod
    def from_dict(cls, d: dict) -> "Trial":
        arr = lambda x: np.asarray(x if x is not None else [], dtype=float)  # noqa: E731
        inf = lambda x: float("inf") if x is None else float(x)  # noqa: E731
        return cls(int(d["number"]), dict(d["params"]), dict(d["table"]), arr(d["rms_error"]), arr(d["chattering"]),
                   arr(d["control_effort"]), inf(d["score"]), arr(d["achieved"]), inf(d["ratio"]),
                   int(d["diverged"]), int(d["funnel_violations"]), str(d["error"]),
                   float(d.get("saturated", 0.0)), inf(d.get("over_effort", 0.0)))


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
        from .defaults import preset_toml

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
        from ._units import EFFORT

        kind = self.budget.kind if self.budget else "chattering"
        per = "/s" if kind == "chattering" else ""
        unit = [f" {EFFORT[u]}{per}" for u in self.units] if len(self.units) == len(self.joint_names) else \
            [f" (SI: N{per} or N·m{per})" if i == len(self.joint_names) - 1 else "" for i in range(len(self.joint_names))]
        text = lambda xs: ", ".join(f"{x:.6g}{u}" for x, u in zip(xs, unit))  # noqa: E731
        return f"{kind} {text(self.best.achieved)}" + (f" (budget {text(self.budget.value)})" if self.budget else "")

    def rms_text(self) -> str:
        """The best trial's worst RMS error per joint over the plants, with units (µm, mrad, ...)."""
        from ._units import position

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
            "effort_worst": _worst(b.control_effort), "table": self.table, "settings": self.settings,
            "evaluations": self.evaluations, "cached": self.cached,
            "reference": None if self.reference is None else {
                "rms_error_worst": _worst(self.reference.rms_error), "chattering_worst":
                    _worst(self.reference.chattering), "effort_worst": _worst(self.reference.control_effort),
                "score": self.reference.score, "diverged": self.reference.diverged},
            "trials": [{"number": t.number, "rms_error_worst": _worst(t.rms_error),
                        "chattering_worst": _worst(t.chattering), "effort_worst": _worst(t.control_effort),
                        "feasible": t.feasible, "score": t.score} for t in self.trials],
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
    from .experiments import _jsonable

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


def _trial(number: int, params: dict, table: dict, metrics: dict, budget: np.ndarray | None, kind: str,
           n: int) -> Trial:
    if "error" in metrics:
        empty = np.zeros((0, n))
        return Trial(number, params, table, empty, empty, empty, float("inf"), np.full(n, np.nan), float("inf"),
                     error=metrics["error"])
    rms, chat, eff = metrics["rms_error"], metrics["chattering"], metrics["control_effort"]
    div = metrics["diverged"]
    if div or not np.all(np.isfinite(rms)):
        score, ratio = float("inf"), float("inf")
    else:
        score = float(np.max(rms))
    metric = chat if kind == "chattering" else eff
    achieved = np.max(metric, axis=0) if metric.size else np.full(n, np.nan)
    if math.isfinite(score):
        ratio = float(np.max(achieved / budget)) if budget is not None else 0.0
    saturated = float(np.max(metrics["saturated"])) if np.size(metrics.get("saturated", [])) else 0.0
    over = np.asarray(metrics.get("over_effort", []), dtype=float)
    over_effort = float(np.max(over)) if over.size else 0.0  # an inf limit gives 0; NaN (a diverged run) counts
    if over.size and not np.all(np.isfinite(over) | np.isnan(over)):
        over_effort = float("inf")
    return Trial(number, params, table, rms, chat, eff, score, achieved, ratio, div, metrics["funnel_violations"],
                 "; ".join(metrics["messages"][:1]), saturated, over_effort)


def _status(best: Trial, budget: Budget | None) -> str:
    if not best.healthy or not math.isfinite(best.score):
        return "infeasible"  # no trial ran healthy (saturation, effort) on every plant
    if budget is None:
        return "unconstrained"
    if not best.feasible:
        return "infeasible"
    return "bound" if best.ratio >= BOUND_FRACTION else "slack"


def _health_constraint(trial: Trial) -> float:
    """≤ 0 when the trial is healthy: max(saturated / SATURATION_TOLERANCE, max |u| / effort) − 1 (capped)."""
    from .metrics import SATURATION_TOLERANCE

    value = max(trial.saturated / SATURATION_TOLERANCE, trial.over_effort) - 1.0
    return min(value, _PENALTY) if math.isfinite(value) else _PENALTY


def _pick(trials: Sequence[Trial]) -> Trial:
    feasible = [t for t in trials if t.feasible]
    if feasible:
        return min(feasible, key=lambda t: (t.score, t.number))
    finite = [t for t in trials if math.isfinite(t.ratio)]
    pool = finite or list(trials)
    return min(pool, key=lambda t: (t.ratio, t.score, t.number))


# ----------------------------------------------------------------- tuning
def _check_int(owner: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{owner} must be an integer >= {low}; got {value!r}")
    return int(value)


def _settings(preset: Preset, trials, batch, plants, perturb, seed, duration, transient) -> tuple[dict, dict]:
    from .montecarlo.execution import sim_settings as _sim_settings

    from ._limits import MAX_RUNS, check_seed

    trials = _check_int("tune.trials", trials, 1)
    batch = _check_int("tune.batch", batch, 1)
    plants = _check_int("tune.plants", plants, 0)
    if trials * (plants + 1) > MAX_RUNS:  # every trial runs on the nominal plant and each perturbed one
        raise ValueError(f"tune.trials x (tune.plants + 1) (--trials, --plants) = {trials} x {plants + 1} runs; at "
                         f"most {MAX_RUNS:.0e}, the limit of a Monte-Carlo study")
    seed = check_seed("tune.seed (--seed)", seed)
    if not (isinstance(perturb, (int, float)) and 0.0 <= perturb < 1.0):
        raise ValueError(f"tune.perturb must be in [0, 1); got {perturb!r}")
    sim = _sim_settings(preset, duration, None, None, transient)
    settings = {"trials": trials, "batch": min(batch, trials), "plants": plants, "perturb": float(perturb),
                "seed": int(seed), "duration": sim["duration"], "transient": sim["transient"],
                "integrator": sim["integrator"], "substeps": sim["substeps"]}
    return settings, sim


def tune(preset: str | Path | Preset, controller: str, budget: Budget | str | None = None, *, trials: int = 48,
         batch: int = 8, plants: int = 4, perturb: float = 0.3, seed: int = 0, duration: float | None = None,
         transient: float | None = None, progress: bool | None = None) -> TuningResult:
    """Tune ``controller``'s knobs on ``preset`` to a budget (module Notes).

    Parameters
    ----------
    preset : str, path or Preset
        A preset, or a robot (its default preset, :func:`adaptive_rb.experiments.prepare`).
    controller : str
        A registered name (:data:`adaptive_rb.controllers.CONTROLLER_NAMES`).
    budget : Budget or str, optional
        ``"chattering=X"`` or ``"effort=X"`` (X per joint, N/s or N·m/s; N or N·m); None:
        unconstrained.
    trials : int
        Parameter sets evaluated (the first: the default knobs / the preset's SI gains).
    batch : int
        Trials simulated together in one lockstep batch.
    plants : int
        Perturbed plants beside the nominal one (:func:`adaptive_rb.montecarlo.draw_plants`).
    perturb : float
        p in [0, 1).
    seed : int
        Seeds the plants and the sampler.
    duration, transient : float, optional
        s (default: the preset's).
    progress : bool, optional
        A tqdm bar over the trials on stderr (None: when stderr is a terminal).

    Returns
    -------
    TuningResult

    Raises
    ------
    ValueError
        An unknown controller, a bad budget or setting (naming it, the rule and the value).
    """
    import optuna

    from .experiments import prepare

    p = preset if _is_preset(preset) else prepare(preset)
    settings, sim = _settings(p, trials, batch, plants, perturb, seed, duration, transient)
    if isinstance(budget, str):
        budget = Budget.parse(budget)
    n = p.n_joints
    X = None if budget is None else budget.per_joint(n)
    kind = budget.kind if budget is not None else "chattering"
    dims = search_space(p, controller)
    draws = _plants(p, settings["plants"], settings["perturb"], settings["seed"])

    results: list[Trial] = []
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(seed=settings["seed"], n_startup_trials=min(10, max(1, trials // 3)),
                                             multivariate=True, constant_liar=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial({d.key: d.start for d in dims})
    bar = _bar(settings["trials"], f"tune {p.name} {controller}", progress)
    reference = None
    start = EVALUATIONS
    done = 0
    try:
        while done < settings["trials"]:
            k = min(settings["batch"], settings["trials"] - done)
            asked = [study.ask() for _ in range(k)]
            values = [{d.key: t.suggest_float(d.key, d.low, d.high, log=True) for d in dims} for t in asked]
            tables = [_table(dims, v, p, controller) for v in values]
            own = _preset_table(p, controller)
            extra = [own] if done == 0 and (own or controller in p.controller_names) else []
            metrics = _simulate(p, controller, tables + extra, draws, sim)
            if extra:
                reference = _trial(-1, {}, extra[0], metrics[-1], X, kind, n)
            for t, v, table, m in zip(asked, values, tables, metrics):
                tr = _trial(t.number, v, table, m, X, kind, n)
                results.append(tr)
                # constrained TPE reads the trial's constraints: feasible when <= 0
                t.set_constraint("budget", min(tr.ratio - 1.0, _PENALTY) if X is not None else
                                 (0.0 if math.isfinite(tr.score) else _PENALTY))
                t.set_constraint("health", _health_constraint(tr))
                score = tr.score if math.isfinite(tr.score) else _PENALTY
                study.tell(t, math.log10(score) if 0 < score < _PENALTY else score)
            done += k
            if bar is not None:
                bar.update(k)
                best = _pick(results)
                bar.set_postfix_str(f"best {best.score:.3g}" + (f" at {kind} {best.ratio:.2f}×budget" if X is not None
                                                               else ""))
    finally:
        if bar is not None:
            bar.close()
    best = _pick(results)
    robot = p.build_robot()
    from .experiments import joint_units

    return TuningResult(p.name, controller, list(robot.joint_names), budget, settings, results, best,
                        _status(best, budget), reference, EVALUATIONS - start, units=joint_units(robot))


def _is_preset(obj) -> bool:
    from .presets import Preset

    return isinstance(obj, Preset)


def _bar(total: int, desc: str, progress: bool | None):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", desc=desc, file=sys.stderr, leave=False)


# ------------------------------------------------------------------ cache
def code_version() -> str:
    """``adaptive_rb.__version__`` + a hash of the package's Python sources (changes with any edit)."""
    from . import __version__

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return f"{__version__}+{h.hexdigest()[:16]}"


def cache_key(preset: Preset, controller: str, budget: Budget | None, settings: dict) -> str:
    """sha256 of the preset data (and its URDF's bytes), the controller, the budget, the settings and the code."""
    data = preset.to_dict()
    try:
        source = Path(preset.robot_source())
        urdf = hashlib.sha256(source.read_bytes()).hexdigest() if source.is_file() else str(source)
    except (ValueError, FileNotFoundError, OSError):
        urdf = None
    payload = {"preset": data, "urdf": urdf, "controller": controller,
               "budget": None if budget is None else [budget.kind, list(budget.value)],
               "settings": settings, "code": code_version()}
    from .experiments import _jsonable

    return hashlib.sha256(json.dumps(_jsonable(payload), sort_keys=True).encode()).hexdigest()


def default_cache_dir() -> Path:
    """The tuning cache's folder, read at each call: ``$ADAPTIVE_RB_CACHE_DIR`` when set and not empty
    (``~`` expanded), else :data:`DEFAULT_CACHE_DIR` (``~/.cache/adaptive_rb/tuning``)."""
    value = os.environ.get(CACHE_ENV, "")
    return Path(value).expanduser() if value.strip() else DEFAULT_CACHE_DIR.expanduser()


def _cached_tune(p: Preset, controller: str, budget: Budget | None, cache_dir: Path | None, **kw) -> TuningResult:
    settings, _ = _settings(p, kw["trials"], kw["batch"], kw["plants"], kw["perturb"], kw["seed"], kw["duration"],
                            kw["transient"])
    key = cache_key(p, controller, budget, settings)
    path = None
    if cache_dir is not None:
        path = Path(cache_dir).expanduser() / f"{p.name}-{controller}-{key[:20]}.json"
        if path.is_file():
            try:
                d = json.loads(path.read_text())
                if d.get("key") == key:
                    return TuningResult.from_dict(d)
            except (ValueError, KeyError, TypeError, IndexError):
                pass  # a damaged entry is recomputed and replaced
    result = tune(p, controller, budget, **kw)
    result.key = key
    if path is not None:
        from ._atomic import write_json

        try:  # the cache only saves time: a result it cannot keep is still returned
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, result.to_dict(), what="tuning cache entry", allow_nan=False)
        except (OSError, ValueError) as exc:
            warnings.warn(f"tuning cache: the entry {path} was not written ({type(exc).__name__}: {exc}); the "
                          f"tuned gains are used all the same and are tuned again next time", RuntimeWarning,
                          stacklevel=2)
    return result


# ----------------------------------------------------------- comparison
def fair_compare(preset: str | Path | Preset, controllers: Sequence[str], budget: Budget | str | None, plants: int = 4,
                 perturb: float = 0.3, seed: int = 0, cache_dir: str | Path | None = "default", *,
                 trials: int = 48, batch: int = 8, duration: float | None = None, transient: float | None = None,
                 compare_duration: float | None = None, compare_transient: float | None = None,
                 progress: bool | None = None) -> tuple[Comparison, dict[str, TuningResult]]:
    """Tune every controller by :func:`tune` to the same budget, then compare them on the nominal plant.

    Parameters
    ----------
    preset : str, path or Preset
    controllers : sequence of str
    budget : Budget or str, optional
        The same budget for every controller (None: each tuned for error alone).
    plants, perturb, seed, trials, batch, duration, transient, progress
        As in :func:`tune` (duration and transient: the tuning runs').
    cache_dir : path, optional
        Tuning results are kept there under a hash of the preset data, the controller, the
        budget, the tuning settings and :func:`code_version`; None: no cache; ``"default"``:
        :func:`default_cache_dir` (``$ADAPTIVE_RB_CACHE_DIR``, else ``~/.cache/adaptive_rb/tuning``).
    compare_duration, compare_transient : float, optional
        s of the comparison runs on the nominal plant and of their transient (default: the
        preset's).

    Returns
    -------
    comparison : Comparison
        :func:`adaptive_rb.experiments.compare` on the preset with the tuned tables; a run whose
        tuning was infeasible, or with a joint that did not track (:data:`adaptive_rb.tuned.MOTIONLESS_SHARE`), is
        "degraded" with the reason, never "ok".
    report : dict of str to TuningResult
        Per controller: the budget, the achieved value (``best.achieved``, worst over the
        tuning plants), ``status`` ("bound" within 10 % of the budget, "slack" below it at its
        best error, "infeasible"), the tuned table and every trial (:func:`plot_pareto`).
    """
    from .experiments import compare, parse_controllers, prepare

    p = preset if _is_preset(preset) else prepare(preset)
    names = parse_controllers(list(controllers), p)
    if isinstance(budget, str):
        budget = Budget.parse(budget)
    if budget is not None:
        budget.per_joint(p.n_joints)
    if isinstance(cache_dir, str) and cache_dir == "default":
        cache_dir = default_cache_dir()
    report: dict[str, TuningResult] = {}
    for name in names:
        report[name] = _cached_tune(p, name, budget, None if cache_dir is None else Path(cache_dir),
                                    trials=trials, batch=batch, plants=plants, perturb=perturb, seed=seed,
                                    duration=duration, transient=transient, progress=progress)
    tuned = with_tuned(p, {name: r.table for name, r in report.items()})
    if compare_duration is not None or compare_transient is not None:
        tuned = prepare(tuned, duration=compare_duration, transient=compare_transient)
    comp = compare(tuned, names, bar=False)
    from .tuned import mark_unfit

    for name, outcome in comp.outcomes.items():
        mark_unfit(outcome, report.get(name), float(tuned.simulation["transient"]))
    return comp, report


# ------------------------------------------------------------------- plot
def _front(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (least y for at most that x), in increasing x."""
    order = np.lexsort((y, x))
    keep, best = [], np.inf
    for i in order:
        if y[i] < best:
            keep.append(i)
            best = y[i]
    return np.asarray(keep, dtype=int)


def plot_pareto(report: dict[str, TuningResult], *, units: Sequence[str] | None = None) -> Figure:
    """RMS error against chattering per joint: every trial (dots) and each controller's front (line).

    Parameters
    ----------
    report : dict of str to TuningResult
        From :func:`fair_compare` (or :func:`tune` results of one preset).
    units : sequence of str, optional
        Per joint, the position unit ("m" or "rad") for the axis labels.

    Returns
    -------
    matplotlib.figure.Figure
        One panel per joint, log-log; the worst over the tuning plants of each trial, the
        budget (chattering budgets) as a dashed line, each tuned best as a ring.
    """
    from matplotlib.figure import Figure

    if not report:
        raise ValueError("plot_pareto.report must hold at least one TuningResult; got none")
    first = next(iter(report.values()))
    names = first.joint_names
    n = len(names)
    fig = Figure(figsize=(4.2 * n + 0.6, 3.8), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    for c, (name, r) in enumerate(report.items()):
        ok = [t for t in r.trials if math.isfinite(t.score)]
        if not ok:
            continue
        rms = np.array([np.max(t.rms_error, axis=0) for t in ok])
        chat = np.array([np.max(t.chattering, axis=0) for t in ok])
        color = f"C{c % 10}"
        for j, ax in enumerate(axes):
            ax.scatter(chat[:, j], rms[:, j], s=9, color=color, alpha=0.35, linewidths=0)
            idx = _front(chat[:, j], rms[:, j])
            ax.step(chat[idx, j], rms[idx, j], where="post", color=color, lw=1.4, label=name if j == 0 else None)
            if math.isfinite(r.best.score):
                ax.scatter([np.max(r.best.chattering, axis=0)[j]], [np.max(r.best.rms_error, axis=0)[j]], s=60,
                           facecolors="none", edgecolors=color, linewidths=1.5)
    budget = first.budget
    for j, ax in enumerate(axes):
        if budget is not None and budget.kind == "chattering":
            ax.axvline(budget.per_joint(n)[j], color="0.3", ls="--", lw=0.9)
        ax.set_xscale("log")
        ax.set_yscale("log")
        unit = units[j] if units else ""
        ax.set_xlabel("chattering, worst plant (" + ("N/s" if unit == "m" else "N·m/s" if unit else "u/s") + ")")
        ax.set_ylabel(f"RMS error, worst plant ({unit})" if unit else "RMS error, worst plant")
        ax.set_title(names[j], fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
    axes[0].legend(fontsize=7, loc="best")
    s = first.settings
    fig.suptitle(f"{first.preset}: {s['trials']} trials each, nominal + {s['plants']} plants (±{s['perturb']:.0%}), "
                 f"{s['duration']:g} s runs" + (f"; budget {budget}" if budget else ""), fontsize=9)
    return fig


# -------------------------------------------------------------------- CLI
def add_subparser(subparsers) -> Any:
    """Register ``tune`` on an argparse subparsers object; returns the parser."""
    p = subparsers.add_parser("tune", help="tune a controller's knobs to a chattering or effort budget",
                              description="Search a controller's dimensionless knobs (its SI gains when it has "
                                          "none) for the least worst-joint RMS error over the nominal plant and N "
                                          "perturbed ones, subject to a per-joint budget; write the tuned "
                                          "[controllers.NAME] table as TOML.")
    _arguments(p)
    return p


def _arguments(p) -> None:
    p.add_argument("preset", help="preset name (robots/NAME.toml) or path, or a robot (example-robot-data name or "
                                  "URDF path)")
    p.add_argument("--controller", required=True, help="controller name")
    p.add_argument("--budget", default=None, metavar="KIND=X",
                   help="chattering=X (N/s or N·m/s) or effort=X (N or N·m), per joint; X a number or one per joint "
                        "(comma-separated); default: no budget")
    p.add_argument("--plants", type=int, default=4, help="perturbed plants beside the nominal one (default 4)")
    p.add_argument("--perturb", type=float, default=0.3, help="relative perturbation p in [0, 1) (default 0.3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=48, help="parameter sets evaluated (default 48)")
    p.add_argument("--batch", type=int, default=8, help="trials per lockstep batch (default 8)")
    p.add_argument("--duration", type=float, default=None, help="s of each tuning run (default: the preset's)")
    p.add_argument("--transient", type=float, default=None, help="s excluded from the metrics (default: the preset's)")
    p.add_argument("-o", "--output", default=None, metavar="FILE.toml", help="write the tuned [controllers.NAME]")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.set_defaults(func=main)


def main(args) -> int:
    """Entry point of ``adaptive-rb tune``: 0 when the best is feasible, 1 when no trial met the budget, 2 a usage
    error, 74 when ``-o`` could not be written (the summary is still printed), 128 + the signal number after
    Ctrl-C or SIGTERM."""
    from ._atomic import write_text
    from ._text import printable
    from ._commands import _Outputs

    try:
        if args.output:
            from ._atomic import check_output_path

            check_output_path(args.output, (".toml",), what="-o")
        budget = Budget.parse(args.budget) if args.budget else None
        result = tune(args.preset, args.controller, budget, trials=args.trials, batch=args.batch,
                      plants=args.plants, perturb=args.perturb, seed=args.seed, duration=args.duration,
                      transient=args.transient, progress=True)
    except (ValueError, FileNotFoundError) as exc:
        print(printable(f"adaptive-rb tune: error: {exc}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from ._interrupt import exit_code

        print("adaptive-rb tune: interrupted", file=sys.stderr)
        return exit_code()
    out = _Outputs()
    if args.output and out.write("-o", args.output, lambda: write_text(args.output, result.to_toml(), what="-o")):
        pass
    summary = result.summary()
    if args.output and out.report["-o"]["written"]:
        summary["output"] = str(args.output)
    summary["outputs"] = out.report
    if args.json:
        json.dump(summary, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        b = result.best
        print(f"{printable(result.preset)} {printable(result.controller)}: {len(result.trials)} trials, nominal + "
              f"{result.settings['plants']} plants; status {result.status}")
        print(f"  worst RMS per joint over the plants {result.rms_text()}")
        print(f"  {result.achieved_text()}")
        block = result.to_toml().split("\n[", 1)[-1].join(["[", ""])
        print("\n".join("  " + printable(line) for line in block.splitlines()))
        if args.output and out.report["-o"]["written"]:
            print(f"  written: {args.output}")
    if out.interrupted:
        from ._interrupt import exit_code

        return exit_code()
    return out.code or (0 if result.status != "infeasible" else 1)


if __name__ == "__main__":  # pragma: no cover
    import argparse

    from ._commands import add_allow_import, allowing

    parser = argparse.ArgumentParser(prog="adaptive-rb tune")
    _arguments(parser)
    add_allow_import(parser)
    args = parser.parse_args()
    with allowing(args):
        sys.exit(main(args))
