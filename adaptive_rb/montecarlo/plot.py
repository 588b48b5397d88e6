"""The box plot of a study's per-run RMS errors."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .study import StudyResult

__all__ = ["plot_study"]


def plot_study(study: StudyResult, path: str | Path | None = None) -> "Figure":
    """Box plots of the per-run RMS error, one panel per joint, one box per controller.

    Returns the :class:`matplotlib.figure.Figure`; with ``path`` it is also written there
    (atomically, :func:`adaptive_rb.plots.save_figure`).
    """
    from ..experiments import _MILLI
    from ..plots import _figure, save_figure

    names = list(study.per_run)
    n = len(study.joint_names)
    fig = _figure(figsize=(3.2 * n + 1, 3.8), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    for j, ax in enumerate(axes):
        unit = study.units[j] if study.units else "m"
        data = [1e3 * study.per_run[name]["rms_error"][~study.per_run[name]["diverged"], j] for name in names]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=20, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(study.joint_names[j], fontsize=9)
        ax.set_ylabel(f"RMS error after the transient [{_MILLI[unit]}]")
        for i, name in enumerate(names):
            fails = study.stats[name]["failures"]["total"]
            if fails:
                ax.annotate(f"{fails} failed", (i + 1, 1.0), xycoords=("data", "axes fraction"), ha="center",
                            va="top", fontsize=7, color="C3")
    s = study.settings
    fig.suptitle(f"{study.preset}: {s.get('runs_completed', s['runs'])} plants, perturb {study.draws.perturb:g}",
                 fontsize=10)
    if path is not None:
        save_figure(fig, path, dpi=110, bbox_inches=None, what="plot_study.path")
    return fig
