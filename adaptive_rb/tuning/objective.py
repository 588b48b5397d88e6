"""The tuning objective: every candidate table on every tuning plant in one lockstep batch, scored and checked for health."""
from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from ..montecarlo import PlantDraws
    from ..presets import Preset

from .budget import Budget
from .results import Trial
from .space import _build

#: A feasible best whose achieved/budget is at least this is "bound" (within 10 % of the budget).
BOUND_FRACTION = 0.9
#: Score and constraint told to the sampler for a trial that could not be built or diverged.
_PENALTY = 1e9
#: Simulated trials (one controller on all the plants) since import: the cache tests count them.
EVALUATIONS = 0
#: Velocity reversals every moving joint's reference must make inside a tuning window (after the transient).
REVERSALS = 3
#: A window lengthened to hold the reversals ends this fraction of its span after the last one, so the
#: error that follows the reversal is in it.
_AFTER_REVERSAL = 0.05


class _Metered:
    """A controller that keeps its commands over t ≥ transient, from which it gives the total |u_(k+1) − u_k| (as
    metrics.chattering does), the spectral figure and the health figures of
    :func:`adaptive_rb.metrics.degradations` there: the steps with |u| at the saturation limit and the peak |u|.

    Each step only copies u into a preallocated log (grown by doubling past ``steps``); the figures are reduced
    once over the log, in the step order the running totals had (a sum over the log's first axis adds the
    steps one after the other), so they are the same numbers.
    """

    def __init__(self, ctrl, transient: float, saturation=None, steps: int = 0):
        self._ctrl = ctrl
        self._capacity = int(steps)  # the steps after the transient kept for the spectral figure (0: none)
        self._u = None
        self._transient = float(transient)
        self._saturation = saturation  # (n,) N or N·m, or None
        self.steps = 0

    def __getattr__(self, item):
        return getattr(self._ctrl, item)

    def reset(self, batch=None, *, diagnostics: bool = True, threads: int = 1):
        """The wrapped controller's ``reset``; ``diagnostics`` and ``threads`` (what the batch tells a controller
        of the package) are forwarded when that ``reset`` takes them: the metering reads only the commands."""
        self.steps, self._u = 0, None
        kw = getattr(getattr(type(self._ctrl), "reset", None), "__kwdefaults__", None) or {}
        extra = {k: x for k, x in (("diagnostics", diagnostics), ("threads", threads)) if k in kw}
        return self._ctrl.reset(**extra) if batch is None else self._ctrl.reset(batch=batch, **extra)

    def update(self, t, q, v, ref):
        u = self._ctrl.update(t, q, v, ref)
        if t >= self._transient:
            log = self._u
            if log is None:
                log = self._u = np.empty((max(self._capacity, 1024),) + np.shape(u))
            elif self.steps == len(log):
                log = self._u = np.concatenate([log, np.empty_like(log)])
            log[self.steps] = u
            self.steps += 1
        return u

    def _log(self) -> np.ndarray:
        return self._u[:self.steps]

    def chattering(self, dt: float) -> np.ndarray:
        """Σ|Δu| / (steps · dt) per run and joint, shape (runs, n); zeros with fewer than 2 steps."""
        if self._u is None:
            return np.zeros(0)
        if self.steps < 2:
            return np.zeros(self._u.shape[1:])
        return np.abs(np.diff(self._log(), axis=0)).sum(axis=0) / (self.steps * dt)

    def spectral(self, dt: float) -> np.ndarray:
        """RMS of u above the spectral cutoff (:func:`adaptive_rb.metrics.high_frequency_rms`) over the first
        ``steps`` commands kept, per run and joint, shape (runs, n); NaN when none was kept."""
        from ..metrics import high_frequency_rms

        if self._u is None:
            return np.zeros(0)
        if not self._capacity or self.steps < 2:
            return np.full(self._u.shape[1:], np.nan)
        return high_frequency_rms(self._u[:min(self.steps, self._capacity)], dt)

    def health(self) -> tuple[np.ndarray, np.ndarray]:
        """(fraction of the steps after the transient with |u| at the saturation limit, peak |u| there), each
        per run and joint; zeros before any step."""
        if self._u is None or self.steps == 0:
            return np.zeros(0), np.zeros(0)
        a = np.abs(self._log())
        saturated = (a >= self._saturation).sum(axis=0).astype(float) if self._saturation is not None else \
            np.zeros(a.shape[1:])
        return saturated / self.steps, np.maximum(a.max(axis=0), 0.0)


def _plants(preset: Preset, plants: int, perturb: float, seed: int, stribeck_range: float = 2.0) -> PlantDraws:
    """The nominal plant (row 0) and ``plants`` perturbed ones (:func:`adaptive_rb.montecarlo.draw_plants`, the
    Stribeck velocity × ``stribeck_range``^U[−1, 1])."""
    from ..montecarlo import PlantDraws, draw_plants

    nominal = draw_plants(preset, 1, 0.0, seed)
    if plants == 0:
        return nominal
    drawn = draw_plants(preset, plants, perturb, seed, stribeck_range=stribeck_range)
    keys = ("inertia_scale", "coulomb", "static", "viscous", "deadzone_right", "deadzone_left", "disturbance",
            "sensor_seed")
    fr = preset.build_plant().friction
    v_s = None
    if drawn.stribeck_velocity is not None:
        nominal_vs = np.broadcast_to(np.asarray(fr.stribeck_velocity, dtype=float), (1, preset.n_joints))
        v_s = np.concatenate([nominal_vs, drawn.stribeck_velocity])
    return PlantDraws(drawn.perturb, drawn.seed, **{k: np.concatenate([getattr(nominal, k), getattr(drawn, k)])
                                                   for k in keys}, stribeck_velocity=v_s)


def window(preset: Preset, duration: float | None, transient: float | None,
           reversals: int = REVERSALS) -> tuple[float, float]:
    """The tuning window (duration, transient), s, that holds ``reversals`` velocity reversals per moving joint.

    Every joint whose reference moves must reverse its velocity at least ``reversals`` times over
    [transient, duration] (:func:`adaptive_rb.reference.velocity_reversals`, sampled at the control period):
    the friction and deadzone effects a tuner must see happen at reversals. ``duration`` None: the preset's
    duration, lengthened when it holds fewer, to the time of the last joint's ``reversals``-th reversal plus
    5 % of the span (the stated default). A given ``duration`` that holds fewer is refused, with the
    duration that would hold them. ``reversals`` = 0 accepts any window.

    Raises
    ------
    ValueError
        Too few reversals in a given window (naming tune.duration and tune.reversals, the joint and the count),
        or a moving joint that does not reverse that often within 1000 s (a point-to-point reference).
    """
    from .._validate import has_bool
    from ..reference import velocity_reversals

    if has_bool(reversals) or not isinstance(reversals, (int, np.integer)) or reversals < 0:
        raise ValueError(f"tune.reversals (--reversals) must be an integer >= 0 (velocity reversals per moving joint "
                         f"in the tuning window); got {reversals!r}")
    sim = preset.simulation
    T = float(sim["control_dt"])
    transient = float(sim["transient"] if transient is None else transient)
    given = duration is not None
    duration = float(sim["duration"] if duration is None else duration)
    if reversals == 0:
        return duration, transient
    ref = preset.build_reference()
    names = list(preset.build_robot().joint_names)
    counts = velocity_reversals(ref, transient, duration, T)
    moving = np.any(np.abs(ref.sample(np.arange(transient, duration + 0.5 * T, T)).v) > 0, axis=0)
    short = [j for j in range(len(counts)) if moving[j] and counts[j] < reversals]
    if not short:
        return duration, transient
    need = _reversal_time(ref, transient, reversals, T, max(duration, transient + T))
    j = short[0]
    if not np.all(np.isfinite(need[moving])):
        stuck = int(np.flatnonzero(moving & ~np.isfinite(need))[0])
        raise ValueError(f"tune.reversals: the reference of joint {names[stuck]!r} does not reverse its velocity "
                         f"{reversals} times within 1000 s after the transient ({transient:g} s); a tuning window must "
                         f"hold {reversals} per moving joint (use a periodic reference, or --reversals 0 to accept "
                         f"any window)")
    end = float(np.max(need[moving]))
    needed = float(np.ceil((end + _AFTER_REVERSAL * (end - transient)) / T) * T)
    if given:
        raise ValueError(f"tune.duration (--duration) = {duration:g} s holds {counts[j]} velocity reversal(s) of joint "
                         f"{names[j]!r} after the transient ({transient:g} s); a tuning window must hold at least "
                         f"{reversals} per moving joint (tune.reversals, --reversals): use a duration >= "
                         f"{needed:.6g} s, or leave it unset to take that window")
    return needed, transient


def _reversal_time(ref, start: float, count: int, dt: float, stop: float) -> np.ndarray:
    """Per joint, the time of the ``count``-th velocity reversal after ``start`` (inf within 1000 s without)."""
    n = ref.n_joints
    out = np.full(n, np.inf)
    stop = max(stop, start + 1.0)
    while stop < start + 2000.0 and not np.all(np.isfinite(out)):
        t = np.arange(start, stop + 0.5 * dt, dt)
        v = np.asarray(ref.sample(t).v, dtype=float).reshape(len(t), -1)
        for j in np.flatnonzero(~np.isfinite(out)):
            idx = np.flatnonzero(v[:, j])
            s = np.sign(v[idx, j])
            flips = idx[1:][s[1:] != s[:-1]]
            if len(flips) >= count:
                out[j] = t[flips[count - 1]]
        if stop >= start + 1000.0:
            break
        stop = min(2.0 * stop - start, start + 1000.0)
    return out


def _simulate(preset: Preset, name: str | Sequence[str], tables: list[dict], draws: PlantDraws,
              sim: dict) -> list[dict]:
    """Every table on every plant of ``draws`` in one lockstep batch; per table its metrics (P, n).

    ``name`` is the controller of every table, or one name per table (the held-out evaluation runs every
    tuned controller in one batch). The metrics: RMS error, chattering (TV per second) and its spectral
    figure, effort, the health figures per run and joint, and per run whether it diverged or left its funnel.
    """
    global EVALUATIONS
    from ..batch import simulate_batch

    nominal = preset.build_plant()
    out: list[dict | None] = [None] * len(tables)
    saturation = None if nominal.saturation is None else np.broadcast_to(
        np.asarray(nominal.saturation.limit, dtype=float), (preset.n_joints,))
    effort = np.asarray(nominal.robot.limits.effort, dtype=float)
    names = [name] * len(tables) if isinstance(name, str) else list(name)
    dt = float(preset.simulation["control_dt"])
    keep = int(math.ceil((float(sim["duration"]) - float(sim["transient"])) / dt)) + 2
    built, where = [], []
    for i, table in enumerate(tables):
        try:
            built.append(_build(preset, names[i], table, nominal))
            where.append(i)
        except (ValueError, TypeError) as exc:
            out[i] = {"error": str(exc)}
    if built:
        P = draws.runs
        blocks = _stacked(built, P)
        ctrls = [_Metered(c, sim["transient"], saturation, keep) for c, _ in blocks]
        plant = draws.repeat(len(built)).batch_plant(preset)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = simulate_batch(plant, ctrls, preset.build_reference(), sim["duration"], substeps=sim["substeps"],
                                 integrator=sim["integrator"], transient=sim["transient"], q0=sim.get("q0"),
                                 v0=sim.get("v0"), groups=[P * k for _, k in blocks])
        c = 0
        for ctrl, (_, k) in zip(ctrls, blocks):
            chattering, spectral = ctrl.chattering(dt), ctrl.spectral(dt)
            saturated, peak = ctrl.health()
            for j in range(k):  # table where[c]: rows j·P … of its block, c·P … of the batch
                i, sl, rows = where[c], slice(c * P, (c + 1) * P), slice(j * P, (j + 1) * P)
                out[i] = {"rms_error": res.rms_error[sl], "chattering": chattering[rows],
                          "spectral": spectral[rows], "diverged_runs": np.asarray(res.diverged[sl], dtype=bool),
                          "funnel_runs": res.funnel_violations[sl].sum(axis=1) > 0,
                          "saturated": saturated[rows], "over_effort": peak[rows] / effort,
                          "control_effort": res.control_effort[sl], "diverged": int(res.diverged[sl].sum()),
                          "funnel_violations": int((res.funnel_violations[sl].sum(axis=1) > 0).sum()),
                          "messages": [m for m in res.messages[sl] if m]}
                c += 1
        EVALUATIONS += len(built)
    return out  # type: ignore[return-value]



def _stacked(ctrls: list, runs: int) -> list[tuple[object, int]]:
    """Consecutive controllers of one class that has ``stacked`` (ADRC, DOB, ESO-compensated without its funnel
    term: the class's ``stackable``) as one controller over their rows (``runs`` each), so the batch makes one
    vectorised update a step for them instead of one per table; the others as they are. Returns (controller,
    tables it holds) in order."""
    out: list[tuple[object, int]] = []
    i = 0
    while i < len(ctrls):
        cls = type(ctrls[i])
        j = i + 1
        while j < len(ctrls) and type(ctrls[j]) is cls:
            j += 1
        stackable = getattr(cls, "stackable", lambda group: True)
        if j - i > 1 and callable(getattr(cls, "stacked", None)) and stackable(ctrls[i:j]):
            out.append((cls.stacked(ctrls[i:j], [runs] * (j - i)), j - i))
        else:
            out.extend((c, 1) for c in ctrls[i:j])
        i = j
    return out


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
                 "; ".join(metrics["messages"][:1]), saturated, over_effort,
                 np.asarray(metrics.get("spectral", np.zeros((0, n))), dtype=float))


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
    from ..metrics import SATURATION_TOLERANCE

    value = max(trial.saturated / SATURATION_TOLERANCE, trial.over_effort) - 1.0
    return min(value, _PENALTY) if math.isfinite(value) else _PENALTY


def _pick(trials: Sequence[Trial]) -> Trial:
    feasible = [t for t in trials if t.feasible]
    if feasible:
        return min(feasible, key=lambda t: (t.score, t.number))
    finite = [t for t in trials if math.isfinite(t.ratio)]
    pool = finite or list(trials)
    return min(pool, key=lambda t: (t.ratio, t.score, t.number))
