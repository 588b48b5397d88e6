"""Tune a controller to a chattering or effort budget, compare controllers tuned alike, and evaluate them out of sample.

One module per job: :mod:`.budget` (the budget), :mod:`.space` (the search space, a trial's table and the one
builder), :mod:`.objective` (the tuning plants and window, every candidate in one lockstep batch, scoring),
:mod:`.results` (trials and results, their JSON and TOML), :mod:`.search` (:func:`tune`), :mod:`.cache`,
:mod:`.fair` (:func:`fair_compare`), :mod:`.heldout` (:func:`evaluate_held_out`), :mod:`.plot`
(:func:`plot_pareto`) and :mod:`.cli` (``adaptive-rb tune``). Every public name is importable from here.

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

The tuning window holds at least :data:`REVERSALS` (3) velocity reversals of every moving joint's reference
after the transient (:func:`window`): the default duration (the preset's) is lengthened to the time of the
last joint's third reversal plus 5 % of the span; a given duration that holds fewer is refused (``reversals =
0`` accepts any). The perturbed plants' Stribeck velocities are drawn too (v_s × 2^U[−1, 1]). Every trial
also records the spectral chattering (RMS of u above 0.05/T, :func:`adaptive_rb.metrics.high_frequency_rms`)
beside the total variation; the budget stays on the total variation.
"""
from __future__ import annotations

from __future__ import annotations

from ..tuned import with_tuned
from . import objective as _objective
from .budget import BUDGET_KINDS, Budget, reference_budget
from .cache import CACHE_ENV, DEFAULT_CACHE_DIR, _cached_tune, cache_key, code_version, default_cache_dir
from .cli import _arguments, add_subparser, main
from .fair import fair_compare
from .heldout import HeldOut, evaluate_held_out, with_reference
from .objective import (BOUND_FRACTION, REVERSALS, _health_constraint, _Metered, _pick, _plants, _simulate,
                        _status, _trial, window)
from .plot import plot_pareto
from .results import Trial, TuningResult
from .search import STRIBECK_RANGE, tune
from .space import Dimension, _base_table, _build, _preset_table, _table, search_space

__all__ = ["Budget", "Trial", "TuningResult", "tune", "fair_compare", "plot_pareto", "search_space", "with_tuned",
           "reference_budget", "code_version", "cache_key", "add_subparser", "main", "BUDGET_KINDS",
           "DEFAULT_CACHE_DIR", "CACHE_ENV", "default_cache_dir", "HeldOut", "evaluate_held_out", "with_reference",
           "window", "REVERSALS", "STRIBECK_RANGE", "BOUND_FRACTION", "Dimension"]

_PRIVATE = (_arguments, _cached_tune, _health_constraint, _Metered, _pick, _plants, _simulate, _status, _trial,
            _base_table, _build, _preset_table, _table)  # re-exported for the tests and the benchmarks


def __getattr__(name: str):
    if name == "EVALUATIONS":  # the counter lives in the objective, which increments it
        return _objective.EVALUATIONS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
