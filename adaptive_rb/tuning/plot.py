"""The Pareto figure of a tuning: RMS error against chattering per joint, every trial and each front."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from matplotlib.figure import Figure

from .results import TuningResult

__all__ = ["plot_pareto"]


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
