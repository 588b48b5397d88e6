"""The fair comparison: every controller tuned alike to one budget, compared on the nominal plant."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from ..experiments import Comparison
    from ..presets import Preset

from ..tuned import with_tuned
from .budget import Budget
from .cache import _cached_tune, default_cache_dir
from .results import TuningResult
from .objective import REVERSALS
from .search import STRIBECK_RANGE, _is_preset

__all__ = ["fair_compare"]


def fair_compare(preset: str | Path | Preset, controllers: Sequence[str], budget: Budget | str | None, plants: int = 4,
                 perturb: float = 0.3, seed: int = 0, cache_dir: str | Path | None = "default", *,
                 trials: int = 48, batch: int = 8, duration: float | None = None, transient: float | None = None,
                 compare_duration: float | None = None, compare_transient: float | None = None,
                 reversals: int = REVERSALS, stribeck_range: float = STRIBECK_RANGE,
                 progress: bool | None = None) -> tuple[Comparison, dict[str, TuningResult]]:
    """Tune every controller by :func:`tune` to the same budget, then compare them on the nominal plant.

    Parameters
    ----------
    preset : str, path or Preset
    controllers : sequence of str
    budget : Budget or str, optional
        The same budget for every controller (None: each tuned for error alone).
    plants, perturb, seed, trials, batch, duration, transient, reversals, stribeck_range, progress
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
    from ..experiments import compare, parse_controllers, prepare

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
                                    duration=duration, transient=transient, reversals=reversals,
                                    stribeck_range=stribeck_range, progress=progress)
    tuned = with_tuned(p, {name: r.table for name, r in report.items()})
    if compare_duration is not None or compare_transient is not None:
        tuned = prepare(tuned, duration=compare_duration, transient=compare_transient)
    comp = compare(tuned, names, bar=False)
    from ..tuned import mark_unfit

    for name, outcome in comp.outcomes.items():
        mark_unfit(outcome, report.get(name), float(tuned.simulation["transient"]))
    return comp, report
