"""The tuner: Optuna's constrained TPE over the search space, on the objective (:func:`tune`)."""
from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from ..presets import Preset

from . import objective as _objective
from .budget import Budget
from .objective import REVERSALS, _PENALTY, _health_constraint, _pick, _plants, _simulate, _status, _trial, window
from .results import Trial, TuningResult
from .space import _preset_table, _table, search_space

__all__ = ["tune"]


def _check_int(owner: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{owner} must be an integer >= {low}; got {value!r}")
    return int(value)


#: The tuning plants' Stribeck velocities: v_s × k^U[−1, 1] with this k (draw_plants' default: v_s/2 to 2 v_s).
STRIBECK_RANGE = 2.0


def _settings(preset: Preset, trials, batch, plants, perturb, seed, duration, transient, reversals=REVERSALS,
              stribeck_range=STRIBECK_RANGE) -> tuple[dict, dict]:
    from ..montecarlo.execution import sim_settings as _sim_settings

    from .._limits import MAX_RUNS, check_seed

    trials = _check_int("tune.trials", trials, 1)
    batch = _check_int("tune.batch", batch, 1)
    plants = _check_int("tune.plants", plants, 0)
    if trials * (plants + 1) > MAX_RUNS:  # every trial runs on the nominal plant and each perturbed one
        raise ValueError(f"tune.trials x (tune.plants + 1) (--trials, --plants) = {trials} x {plants + 1} runs; at "
                         f"most {MAX_RUNS:.0e}, the limit of a Monte-Carlo study")
    seed = check_seed("tune.seed (--seed)", seed)
    if not (isinstance(perturb, (int, float)) and 0.0 <= perturb < 1.0):
        raise ValueError(f"tune.perturb must be in [0, 1); got {perturb!r}")
    from ..montecarlo.draws import _stribeck_range

    stribeck_range = _stribeck_range(stribeck_range)
    sim = _sim_settings(preset, duration, None, None, transient)
    # every window holds `reversals` velocity reversals per moving joint: the default one is lengthened to hold
    # them, a given one that holds fewer is refused
    span, _ = window(preset, None if duration is None else sim["duration"], sim["transient"], reversals)
    if span != sim["duration"]:
        sim = _sim_settings(preset, span, None, None, sim["transient"])
    settings = {"trials": trials, "batch": min(batch, trials), "plants": plants, "perturb": float(perturb),
                "seed": int(seed), "duration": sim["duration"], "transient": sim["transient"],
                "integrator": sim["integrator"], "substeps": sim["substeps"], "reversals": int(reversals),
                "stribeck_range": stribeck_range}
    return settings, sim


def tune(preset: str | Path | Preset, controller: str, budget: Budget | str | None = None, *, trials: int = 48,
         batch: int = 8, plants: int = 4, perturb: float = 0.3, seed: int = 0, duration: float | None = None,
         transient: float | None = None, reversals: int = REVERSALS, stribeck_range: float = STRIBECK_RANGE,
         progress: bool | None = None) -> TuningResult:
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
        s (default: the preset's; the default duration is lengthened until the window holds ``reversals``
        velocity reversals per moving joint, a given one that holds fewer is refused: :func:`window`).
    reversals : int
        Velocity reversals every moving joint's reference makes in the window after the transient (default 3;
        0 accepts any window).
    stribeck_range : float
        k >= 1: the perturbed plants' Stribeck velocities × k^U[−1, 1] (default 2: v_s/2 to 2 v_s).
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

    from ..experiments import prepare

    p = preset if _is_preset(preset) else prepare(preset)
    settings, sim = _settings(p, trials, batch, plants, perturb, seed, duration, transient, reversals, stribeck_range)
    if isinstance(budget, str):
        budget = Budget.parse(budget)
    n = p.n_joints
    X = None if budget is None else budget.per_joint(n)
    kind = budget.kind if budget is not None else "chattering"
    dims = search_space(p, controller)
    draws = _plants(p, settings["plants"], settings["perturb"], settings["seed"], settings["stribeck_range"])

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
    start = _objective.EVALUATIONS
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
    from ..experiments import joint_units

    return TuningResult(p.name, controller, list(robot.joint_names), budget, settings, results, best,
                        _status(best, budget), reference, _objective.EVALUATIONS - start, units=joint_units(robot))


def _is_preset(obj) -> bool:
    from ..presets import Preset

    return isinstance(obj, Preset)


def _bar(total: int, desc: str, progress: bool | None):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", desc=desc, file=sys.stderr, leave=False)
