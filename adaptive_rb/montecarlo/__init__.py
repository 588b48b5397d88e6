"""Monte-Carlo robustness studies and gain sweeps on batched simulations, locally or on Dask.

* :mod:`~adaptive_rb.montecarlo.draws`: the plants, drawn around a preset (the distributions);
* :mod:`~adaptive_rb.montecarlo.execution`: chunks of runs, in process or on Dask;
* :mod:`~adaptive_rb.montecarlo.study`: :func:`run_study` and its statistics;
* :mod:`~adaptive_rb.montecarlo.sweeps`: :func:`sweep` over gain sets;
* :mod:`~adaptive_rb.montecarlo.plot`: :func:`plot_study`;
* :mod:`~adaptive_rb.montecarlo.cli`: ``adaptive-rb montecarlo``.
"""
from .cli import add_subparser, main
from .draws import PERTURBATION, PlantDraws, draw_plants, with_payload
from .plot import plot_study
from .study import StudyResult, failures, run_study  # noqa: F401  (failures: public, outside __all__ as before)
from .sweeps import SweepResult, gain_sets, sweep

__all__ = ["PlantDraws", "draw_plants", "run_study", "StudyResult", "sweep", "SweepResult", "PERTURBATION",
           "add_subparser", "main", "gain_sets", "plot_study", "with_payload"]
