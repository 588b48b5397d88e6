"""Gain sweeps: gain sets ranked on the same plants, each set its own controller of the lockstep batch."""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence

import numpy as np

from .draws import as_preset, draw_plants
from .execution import execute, portable_preset, sim_settings

if TYPE_CHECKING:
    from ..presets import Preset

__all__ = ["sweep", "SweepResult", "gain_sets"]


@dataclass
class SweepResult:
    """Outcome of :func:`sweep`, gain sets ranked best first.

    Attributes
    ----------
    controller : str
    criterion : str
        "max over joints of the worst RMS over the runs" (m or rad); a diverged run scores inf.
    ranked : list of dict
        ``gains``, ``score``, ``rms_error`` (R, n), ``diverged`` and ``left_funnel`` (counts of plants).
    """

    controller: str
    criterion: str
    ranked: list = field(default_factory=list)

    @property
    def best(self) -> dict:
        return self.ranked[0]

    def summary(self, top: int = 5) -> dict:
        from ..experiments import _jsonable

        return _jsonable({"controller": self.controller, "criterion": self.criterion,
                          "best": [{"gains": r["gains"], "score": r["score"], "diverged": r["diverged"],
                                    "left_funnel": r["left_funnel"]} for r in self.ranked[:top]]})


def gain_sets(grid: dict[str, Sequence] | None = None, ranges: dict[str, tuple[float, float]] | None = None,
              samples: int = 0, seed: int = 0) -> list[dict]:
    """Gain sets from a grid (Cartesian product) and/or ``samples`` random ones.

    ``ranges`` maps a gain to (low, high): log-uniform when low > 0, else uniform (scalar gains).
    """
    sets: list[dict] = []
    if grid:
        keys = list(grid)
        sets += [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]
    if ranges and samples:
        from .._limits import check_seed

        rng = np.random.default_rng(check_seed("gain_sets.seed", seed))
        for _ in range(int(samples)):
            s = {}
            for k, (lo, hi) in ranges.items():
                s[k] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))) if lo > 0 else rng.uniform(lo, hi))
            sets.append(s)
    return sets


def sweep(preset: str | Preset, controller: str, sets: Sequence[dict] | None = None, *,
          grid: dict[str, Sequence] | None = None, ranges: dict[str, tuple[float, float]] | None = None,
          samples: int = 0, runs: int = 1, perturb: float = 0.0, seed: int = 0, duration: float | None = None,
          scheduler: str | None = None, chunks: int | None = None, workers: int | None = None,
          integrator: str | None = None, substeps: int | None = None,
          transient: float | None = None) -> SweepResult:
    """Rank controller gain sets on ``runs`` plants (default one: the nominal plant).

    Parameters
    ----------
    preset : str or Preset
    controller : str
    sets : sequence of dict, optional
        Explicit gain sets (added to ``grid`` and ``ranges``), each over the preset's gains.
    grid, ranges, samples
        See :func:`gain_sets`.
    runs, perturb, seed
        Plants as in :func:`draw_plants` (``perturb=0``: ``runs`` copies of the nominal plant).
    scheduler, chunks, workers, duration, integrator, substeps, transient
        As in :func:`run_study`; chunks split the gain sets.

    Returns
    -------
    SweepResult
        Criterion: max over joints of the worst-run RMS error (lower is better).

    Notes
    -----
    Each gain set is its own controller on its own group of the lockstep batch
    (the controllers take per-joint gains of shape (n,), not (B, n)).
    """
    preset = as_preset(preset)
    all_sets = [dict(s) for s in (sets or [])] + gain_sets(grid, ranges, samples, seed)
    if not all_sets:
        raise ValueError("sweep needs gain sets: pass sets=, grid= or ranges= with samples=")
    base = preset.gains(controller)
    specs = [(controller, {**base, **s}) for s in all_sets]
    for _, g in specs:
        preset.build_controller(controller, **g)
    draws = draw_plants(preset, runs, perturb, seed)
    sim = sim_settings(preset, duration, integrator, substeps, transient)
    dask = not (scheduler is None and workers is None)
    if chunks is None:
        chunks = 2 * int(workers or 2) if dask else 1
    payload = portable_preset(preset)
    groups = [a for a in np.array_split(np.arange(len(specs)), max(1, min(int(chunks), len(specs)))) if a.size]
    tasks = [{"index": i, "preset": payload, "draws": draws, "controllers": [specs[j] for j in g], "sim": sim,
              "plants": np.arange(draws.runs)} for i, g in enumerate(groups)]
    results, interrupted = execute(tasks, scheduler, workers)
    if interrupted:
        raise KeyboardInterrupt("sweep interrupted")
    flat = [res for r in results for res in r["results"]]
    ranked = []
    for s, res in zip(all_sets, flat):
        rms = res["rms_error"]
        score = float("inf") if res["diverged"].any() else float(np.max(rms))
        ranked.append({"gains": s, "score": score, "rms_error": rms, "diverged": int(res["diverged"].sum()),
                       "left_funnel": int((res["funnel_violations"].sum(axis=1) > 0).sum())})
    ranked.sort(key=lambda r: r["score"])
    return SweepResult(controller, "max over joints of the worst-run RMS error", ranked)
