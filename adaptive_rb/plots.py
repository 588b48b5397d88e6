"""Figures of a run or a comparison, like the paper's Figures 5 and 7 (matplotlib).

Every function builds a :class:`matplotlib.figure.Figure` with the object-oriented
API (no pyplot state, no backend switch, no display needed) and returns it; given a
``path`` it also writes the figure there atomically (:func:`save_figure`: the old file
stays whole until the new one is complete). Nothing is shown on screen.

- :func:`plot_comparison`: tracking error and command per joint, one line per
  controller, and the RMS of each controller beside the paper's (Fig. 5).
- :func:`plot_run`: one run of an adaptive controller: e, |s| against ±F(t), K̂,
  θ̂_f and d̂ with the plant's true values dashed, ρ̂, and u (Fig. 7).
- :func:`plot_tradeoff`: RMS error against chattering per joint, one marker per controller.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from ._atomic import atomic_write, check_output_path
from .log import SimResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_comparison", "plot_run", "plot_tradeoff", "save_figure", "FIGURE_SUFFIXES", "CONTROLLER_COLORS"]

#: A fixed colour per controller, the same in every figure.
CONTROLLER_COLORS = {
    "pd": "#7f7f7f", "pid": "#bcbd22", "model_based": "#2ca02c", "sliding_mode": "#9467bd",
    "adaptive_no_comp": "#8c564b", "adaptive": "#1f77b4", "robust_adaptive": "#d62728",
    "adaptive_gain_matched": "#17becf", "dob": "#ff7f0e", "adrc": "#e377c2",
    "passivity_adaptive": "#393b79", "passivity_robust_adaptive": "#637939",
}
_MILLI = {"m": ("mm", 1e3), "rad": ("mrad", 1e3)}
_EFFORT = {"m": "N", "rad": "N·m"}
_MAX_POINTS = 20000


#: The file suffixes a figure can be saved to (matplotlib's formats, without a display).
FIGURE_SUFFIXES = tuple(f".{ext}" for ext in ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif",
                                              "tiff", "webp", "pgf"))


def _figure(**kwargs) -> "Figure":
    """A Figure not known to pyplot (nothing global, garbage-collected when dropped)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def _check_path(path, what: str) -> Path | None:
    return None if path is None else check_output_path(path, FIGURE_SUFFIXES, what=what)


def save_figure(fig: "Figure", path: str | Path, *, dpi: float = 110, bbox_inches: str | None = "tight",
                what: str = "figure path") -> Path:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        Used exactly as given; its suffix (one of :data:`FIGURE_SUFFIXES`) picks the format.
    dpi : float
    bbox_inches : str or None
        As for ``Figure.savefig``.
    what : str
        Who the path belongs to, for error messages.

    Returns
    -------
    Path
        ``Path(path)``.

    Raises
    ------
    ValueError
        A path that is a directory, in a missing or read-only directory, or with another suffix.
    """
    path = check_output_path(path, FIGURE_SUFFIXES, what=what)
    with atomic_write(path, "wb", what=what) as fh:
        fig.savefig(fh, format=path.suffix[1:].lower(), dpi=dpi, bbox_inches=bbox_inches)
    return path


def _units(res: SimResult, units: Sequence[str] | None) -> list[str]:
    if units is not None:
        if len(units) != res.n_joints:
            raise ValueError(f"units must have {res.n_joints} entries (one per joint); got {list(units)}")
        for u in units:
            if u not in _MILLI:
                raise ValueError(f"units entries must be 'm' or 'rad'; got {u!r}")
        return list(units)
    return list(res.meta.get("units") or ["rad"] * res.n_joints)


def _stride(n: int) -> int:
    return max(1, int(np.ceil(n / _MAX_POINTS)))


def _joint_names(res: SimResult) -> list[str]:
    return list(res.meta.get("joint_names") or [f"joint {j}" for j in range(res.n_joints)])


def _shade(ax, transient: float) -> None:
    if transient > 0:
        ax.axvspan(0.0, transient, color="0.92", zorder=0, lw=0)


# ------------------------------------------------------------------ comparison
def plot_comparison(results: Mapping[str, SimResult], path: str | Path | None = None, *, transient: float = 0.0,
                    units: Sequence[str] | None = None, title: str | None = None,
                    paper: Mapping[str, Sequence[float]] | None = None, dpi: int = 110) -> "Figure":
    """Tracking error and command per joint for several controllers, and their RMS (Fig. 5).

    Parameters
    ----------
    results : mapping of str to SimResult
        Controller name → its run on the same preset (partial runs are drawn as far as they got).
    path : str or Path, optional
        Also write the figure there (PNG, PDF, SVG… by suffix), atomically; checked
        before anything is drawn.
    transient : float
        s; shaded, and excluded from the RMS bars.
    units : sequence of {"m", "rad"}, optional
        Per joint; errors are drawn in mm or mrad. Default: ``meta["units"]`` or rad.
    title : str, optional
    paper : mapping of str to sequence of float, optional
        The paper's RMS per joint (SI) by controller, drawn as black ticks on the bars.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not results:
        raise ValueError("plot_comparison.results must hold at least one run; got none")
    path = _check_path(path, "plot_comparison.path")
    first = next(iter(results.values()))
    n = first.n_joints
    units = _units(first, units)
    names = _joint_names(first)
    fig = _figure(figsize=(12, 2.6 * n + 3.0), layout="constrained")
    grid = fig.add_gridspec(n + 1, 2, height_ratios=[1.0] * n + [1.1])
    ax_bar = fig.add_subplot(grid[n, :])
    for j in range(n):
        label, scale = _MILLI[units[j]]
        ax_e = fig.add_subplot(grid[j, 0])
        ax_u = fig.add_subplot(grid[j, 1], sharex=ax_e)
        lo, hi, clipped, wide = _command_limits(results, j, transient)
        for cname, res in results.items():
            color = CONTROLLER_COLORS.get(cname)
            k = _stride(res.n_steps)
            e = np.abs(scale * res.error[::k, j])
            floor = _log_floor(results, j, scale)
            ax_e.semilogy(res.t[::k], np.maximum(e, floor), color=color, lw=0.9, label=cname)
            label_u = cname
            if cname in clipped:
                label_u = f"{cname} (clipped: {clipped[cname][0]:.3g} … {clipped[cname][1]:.3g} {_EFFORT[units[j]]})"
            if cname in wide:  # its chattering would hide the rest: its 50 ms mean is drawn
                t_m, u_m = _moving_mean(res, j, 0.05)
                ax_u.plot(t_m, u_m, color=color, lw=1.0, ls="--", zorder=1, label=label_u + ", 50 ms mean")
            else:
                ax_u.plot(res.t[::k], res.u[::k, j], color=color, lw=0.7, zorder=2, label=label_u)
        if hi > lo:
            ax_u.set_ylim(lo, hi)
        for ax in (ax_e, ax_u):
            _shade(ax, transient)
            ax.grid(alpha=0.3, which="both" if ax is ax_e else "major")
        ax_e.set_ylabel(f"|e| [{label}]")
        ax_e.text(0.01, 0.96, names[j], transform=ax_e.transAxes, va="top", ha="left", fontsize=9, weight="bold",
                  bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1.5})
        ax_u.set_ylabel(f"u [{_EFFORT[units[j]]}]")
        if clipped:
            ax_u.legend(fontsize=7, loc="upper right", handlelength=1.2)
        if j == 0:
            ax_e.set_title("tracking error |e| = |q − q_d|, log scale (shaded: transient)")
            ax_u.set_title("command u (scale: each controller's 1–99 % after the transient)")
        if j == n - 1:
            ax_e.set_xlabel("t [s]")
            ax_u.set_xlabel("t [s]")
    _rms_bars(ax_bar, results, transient, units, names, paper)
    if title:
        fig.suptitle(title)
    if path is not None:
        save_figure(fig, path, dpi=dpi, what="plot_comparison.path")
    return fig


def _log_floor(results, j: int, scale: float) -> float:
    """The lower end of a log |e| axis: 1e-3 of the smallest controller's RMS (zeros and noise drawn there)."""
    from .metrics import rms_error

    rms = [scale * rms_error(r)[j] for r in results.values() if r.n_steps]
    rms = [x for x in rms if np.isfinite(x) and x > 0]
    return 1e-3 * min(rms) if rms else 1e-12


def _command_limits(results, j: int, transient: float) -> tuple[float, float, dict[str, tuple[float, float]]]:
    """y limits of a command panel that no single controller can flatten, and the controllers it clips.

    Each controller's 1–99 % range of u after the transient is taken; a controller whose range is
    more than 4× the median of the others' (sign sliding mode's chattering) is left out of the limits
    ("wide"). Returns (lo, hi, {name: (min u, max u) after the transient} of every controller with
    more than 0.5 % of its samples after the transient outside the limits, the wide set).
    """
    ranges, after = {}, {}
    for cname, res in results.items():
        if not res.n_steps:
            continue
        u = res.u[:, j][(res.t >= (transient if res.t[-1] >= transient else 0.0))]
        u = u[np.isfinite(u)]
        if u.size:
            ranges[cname] = tuple(np.percentile(u, [1, 99]))
            after[cname] = u
    if not ranges:
        return 0.0, 0.0, {}, set()
    spans = {c: r[1] - r[0] for c, r in ranges.items()}
    wide = {c for c in spans if len(spans) > 1
            and spans[c] > 4 * max(float(np.median([v for o, v in spans.items() if o != c])), 1e-300)}
    kept = [c for c in ranges if c not in wide] or list(ranges)
    lo, hi = min(ranges[c][0] for c in kept), max(ranges[c][1] for c in kept)
    pad = 0.15 * max(hi - lo, 1e-12)
    lo, hi = lo - pad, hi + pad
    clipped = {c: (float(u.min()), float(u.max())) for c, u in after.items()
               if c in wide or np.mean((u < lo) | (u > hi)) > 0.005}
    return lo, hi, clipped, wide


def _moving_mean(res: SimResult, j: int, window: float) -> tuple[np.ndarray, np.ndarray]:
    """u of joint ``j`` averaged over consecutive ``window`` s blocks: (block centres, means)."""
    dt = res.meta.get("control_dt") or (float(np.mean(np.diff(res.t))) if res.n_steps > 1 else window)
    m = max(1, int(round(window / dt)))
    k = (res.n_steps // m) * m
    if k == 0:
        return res.t, res.u[:, j]
    return res.t[:k].reshape(-1, m).mean(axis=1), res.u[:k, j].reshape(-1, m).mean(axis=1)


def _rms_bars(ax, results, transient, units, names, paper) -> None:
    from .metrics import rms_error

    n = len(names)
    width = 0.8 / len(results)
    for i, (cname, res) in enumerate(results.items()):
        t0 = transient if res.n_steps and res.t[-1] >= transient else 0.0
        rms = rms_error(res, t0) if res.n_steps else np.full(n, np.nan)
        x = np.arange(n) + (i - (len(results) - 1) / 2) * width
        scaled = [_MILLI[units[j]][1] * rms[j] for j in range(n)]
        ax.bar(x, scaled, width * 0.95, color=CONTROLLER_COLORS.get(cname), label=cname)
        if paper and cname in paper:
            ax.plot(x, [_MILLI[units[j]][1] * paper[cname][j] for j in range(n)], "k_", ms=14, mew=2.5)
    ax.set_yscale("log")
    ax.set_xticks(np.arange(n), [f"{names[j]} [{_MILLI[units[j]][0]}]" for j in range(n)],
                  rotation=0 if n <= 4 else 30 if n <= 6 else 90, ha="right" if 4 < n <= 6 else "center",
                  fontsize=8 if n > 6 else None)
    ax.set_ylabel(f"RMS error, t ≥ {transient:g} s\n[mm or mrad]")
    ax.grid(axis="y", alpha=0.3, which="both")
    extra = " (black ticks: the paper)" if paper else ""
    ax.set_title(f"RMS tracking error per joint, log scale{extra}")
    ax.legend(fontsize=8, ncol=min(len(results), 7), loc="upper center",
              bbox_to_anchor=(0.5, -0.18 if n <= 4 else -0.42 if n <= 6 else -0.75))


# ------------------------------------------------------------------- tradeoff
def _as_results(comparison_or_results):
    """(name -> SimResult, transient or None, units or None) from a Comparison or a mapping."""
    outcomes = getattr(comparison_or_results, "outcomes", None)
    if outcomes is not None:  # experiments.Comparison
        results = {name: o.result for name, o in outcomes.items()}
        preset = getattr(comparison_or_results, "preset", None)
        sim = getattr(preset, "simulation", None) or {}
        transient = float(sim["transient"]) if "transient" in sim else None
        return results, transient
    if not hasattr(comparison_or_results, "items"):
        raise TypeError("plot_tradeoff.comparison_or_results must be an experiments.Comparison or a mapping of "
                        f"controller name to SimResult; got {type(comparison_or_results).__name__}")
    results = {name: getattr(r, "result", r) for name, r in comparison_or_results.items()}
    return results, None


def plot_tradeoff(comparison_or_results, path: str | Path | None = None, *, transient: float | None = None,
                  units: Sequence[str] | None = None, title: str | None = None, dpi: int = 110) -> "Figure":
    """Error against chattering, per joint: one marker per controller, log axes.

    Parameters
    ----------
    comparison_or_results : experiments.Comparison or mapping of str to SimResult
        The runs of one preset (a mapping's values may also be ``RunOutcome`` objects).
    path : str or Path, optional
        Also write the figure there, atomically; checked before anything is drawn.
    transient : float, optional
        s excluded from both figures. Default: the comparison's preset's, else 0.
    units : sequence of {"m", "rad"}, optional
        Per joint; the error is drawn in mm or mrad. Default: ``meta["units"]`` or rad.
    title : str, optional
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    x: :func:`adaptive_rb.metrics.chattering` (total variation of u per second, N/s or N·m/s);
    y: :func:`adaptive_rb.metrics.rms_error` after the transient (mm or mrad). Down and to the
    left is better on both. A run that ended inside the transient is measured over all its
    steps (as the terminal's table does) and marked hollow; a run with no step, or a value
    that is zero or not finite (no log position), is listed under the axes instead.
    """
    from .metrics import chattering, rms_error

    path = _check_path(path, "plot_tradeoff.path")
    results, default_transient = _as_results(comparison_or_results)
    results = {k: v for k, v in results.items()}
    if not results:
        raise ValueError("plot_tradeoff.comparison_or_results must hold at least one run; got none")
    if transient is None:
        transient = default_transient if default_transient is not None else 0.0
    if not (np.isfinite(transient) and transient >= 0):
        raise ValueError(f"plot_tradeoff.transient must be a finite number of seconds >= 0; got {transient!r}")
    first = next(iter(results.values()))
    n = first.n_joints
    units = _units(first, units)
    names = _joint_names(first)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig = _figure(figsize=(3.6 * cols + 1.6, 3.2 * rows + 0.8), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    left_out: dict[str, str] = {}
    points = {}
    for cname, res in results.items():
        if not res.n_steps:
            left_out[cname] = "no logged step"
            continue
        whole = res.t[-1] < transient
        t0 = 0.0 if whole else transient
        points[cname] = (chattering(res, t0), rms_error(res, t0), whole)
    for j in range(rows * cols):
        ax = axes[j // cols, j % cols]
        if j >= n:
            ax.set_visible(False)
            continue
        label, scale = _MILLI[units[j]]
        for cname, (chat, rms, whole) in points.items():
            x, y = chat[j], scale * rms[j]
            if not (np.isfinite(x) and np.isfinite(y) and x > 0 and y > 0):
                left_out[cname] = f"no log position (chattering {x:.3g}, RMS {y:.3g})"
                continue
            color = CONTROLLER_COLORS.get(cname, "k")
            ax.plot([x], [y], "o", ms=7, color=color, mfc="none" if whole else color, label=cname)
            ax.annotate(cname, (x, y), xytext=(4, 3), textcoords="offset points", fontsize=7, color=color)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.margins(0.25)
        ax.grid(alpha=0.3, which="both")
        ax.set_title(names[j], fontsize=9)
        ax.set_xlabel(f"chattering: total variation of u [{_EFFORT[units[j]]}/s]", fontsize=8)
        ax.set_ylabel(f"RMS error, t ≥ {transient:g} s [{label}]", fontsize=8)
    note = "; ".join(f"{c}: {why}" for c, why in left_out.items())
    fig.suptitle((title or "error against chattering (down and left is better)") + (f"\nnot drawn: {note}" if note
                                                                                      else ""), fontsize=10)
    if path is not None:
        save_figure(fig, path, dpi=dpi, what="plot_tradeoff.path")
    return fig


# ------------------------------------------------------------------------ run
_RUN_COLUMNS = 6  # joints side by side in plot_run; more wrap into another block of rows
_RUN_ROWS = ("error", "sliding", "bound_estimate", "friction_estimate", "deadzone", "funnel_gain", "u")


def _truth(plant, n):
    """True Tustin θ_f = [F_c, F_s, F_v] (n, 3) and deadzone (d_r, d_l), or None."""
    fr = getattr(plant, "friction", None)
    theta = None
    if fr is not None and all(hasattr(fr, k) for k in ("coulomb", "static", "viscous")):
        theta = np.column_stack([np.broadcast_to(getattr(fr, k), (n,)) for k in ("coulomb", "static", "viscous")])
    dz = getattr(plant, "deadzone", None)
    dead = None if dz is None else (np.broadcast_to(dz.right, (n,)), np.broadcast_to(dz.left, (n,)))
    return theta, dead


def _draw_row(ax, row: str, res: SimResult, j: int, unit: str, truth) -> bool:
    """Draw panel ``row`` of joint ``j``; False if the run has no such data."""
    d = res.diagnostics
    k = _stride(res.n_steps)
    t = res.t[::k]
    label, scale = _MILLI[unit]
    eff = _EFFORT[unit]
    if row == "error":
        ax.plot(t, scale * res.error[::k, j], color="C0", lw=0.9)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"e [{label}]")
    elif row == "sliding":
        if "s" not in d:
            return False
        s = np.abs(d["s"][::k, j])
        ax.semilogy(t, np.maximum(s, 1e-12), color="C0", lw=0.8, label="|s|")
        if "funnel_boundary" in d and np.any(d["funnel_boundary"][:, j] > 0):
            ax.semilogy(t, d["funnel_boundary"][::k, j], "k--", lw=1.2, label="F(t)")
            out = d.get("outside_funnel")
            if out is not None and np.any(out[:, j] > 0):
                mask = out[::k, j] > 0
                ax.plot(t[mask], np.maximum(s[mask], 1e-12), ".", color="C3", ms=2, label="outside F")
        ax.set_ylabel(f"|s| [{label}/s]".replace("mm/s", "m/s").replace("mrad/s", "rad/s"))
        ax.legend(fontsize=7, loc="upper right")
    elif row == "bound_estimate":
        if "bound_estimate" not in d:
            return False
        K = d["bound_estimate"][::k, j]
        for c in range(K.shape[-1]):
            ax.plot(t, K[:, c], lw=0.9, label=f"K̂{c} [{_bound_unit(c, unit)}]")
        ax.set_ylabel(f"K̂ (K̂·φ in {eff})")
        ax.legend(fontsize=7, ncol=K.shape[-1], loc="upper left")
    elif row == "friction_estimate":
        if "friction_estimate" not in d or not np.any(d["friction_estimate"][:, j]):
            return False
        th = d["friction_estimate"][::k, j]
        for c, (name, col) in enumerate(zip(("F̂_c", "F̂_s", "F̂_v"), ("C0", "C1", "C2"))):
            ax.plot(t, th[:, c], color=col, lw=0.9, label=name)
            if truth[0] is not None:
                ax.axhline(truth[0][j, c], color=col, ls="--", lw=1.0)
        ax.set_ylabel(f"θ̂_f [{eff}, {eff}·s/{unit}]")
        ax.legend(fontsize=7, ncol=3, loc="upper left", title="dashed: true", title_fontsize=7)
    elif row == "deadzone":
        if "deadzone_right" not in d or not (np.any(d["deadzone_right"][:, j]) or np.any(d["deadzone_left"][:, j])):
            return False
        ax.plot(t, d["deadzone_right"][::k, j], color="C0", lw=0.9, label="d̂_r")
        ax.plot(t, d["deadzone_left"][::k, j], color="C1", lw=0.9, label="d̂_l")
        if truth[1] is not None:
            ax.axhline(truth[1][0][j], color="C0", ls="--", lw=1.0)
            ax.axhline(truth[1][1][j], color="C1", ls="--", lw=1.0)
        ax.set_ylabel(f"deadzone [{eff}]")
        ax.legend(fontsize=7, ncol=2, loc="upper left", title="dashed: true", title_fontsize=7)
    elif row == "funnel_gain":
        if "funnel_gain" not in d or not np.any(d["funnel_boundary"][:, j] if "funnel_boundary" in d else 0):
            return False
        ax.plot(t, d["funnel_gain"][::k, j], color="C3", lw=0.9)
        ax.set_ylabel(f"ρ̂ [{eff}]")
    elif row == "u":
        ax.plot(t, res.u[::k, j], color="C0", lw=0.7, label="u (command)")
        ax.plot(t, res.tau[::k, j], color="C1", lw=0.7, alpha=0.8, label="τ (after deadzone)")
        ax.set_ylabel(f"u [{eff}]")
        _clip_spikes(ax, res.u[:, j])
        ax.legend(fontsize=7, ncol=2, loc="upper right")
    else:  # pragma: no cover - rows are fixed above
        raise ValueError(f"unknown panel {row!r}")
    return True


def _bound_unit(c: int, unit: str) -> str:
    """Unit of K̂_c for φ = [‖q̈_r‖, ‖q̇_r‖, 1, 1] (:class:`adaptive_rb.terms.bounds.BoundAdaptation`)."""
    eff = _EFFORT[unit]
    return (f"{eff}·s²/{unit}", f"{eff}·s/{unit}", eff, eff)[c] if c < 4 else f"{eff} per φ_{c}"


def _clip_spikes(ax, u: np.ndarray) -> None:
    """Limit the y axis to the 0.1–99.9 % range of u when rare spikes would flatten the trace."""
    u = u[np.isfinite(u)]
    if u.size < 100:
        return
    lo, hi = np.percentile(u, [0.1, 99.9])
    pad = 0.25 * max(hi - lo, 1e-12)
    if u.min() < lo - 4 * pad or u.max() > hi + 4 * pad:
        ax.set_ylim(lo - pad, hi + pad)
        ax.text(0.01, 0.03, f"spikes clipped (range {u.min():.3g} … {u.max():.3g})", transform=ax.transAxes,
                fontsize=7, color="0.35")


def _has(res: SimResult, row: str) -> bool:
    """Whether the run logged what panel ``row`` draws (non-zero for optional estimates)."""
    d = res.diagnostics
    if row in ("error", "u"):
        return True
    if row == "sliding":
        return "s" in d
    if row == "deadzone":
        return "deadzone_right" in d and bool(np.any(d["deadzone_right"]) or np.any(d["deadzone_left"]))
    if row == "funnel_gain":
        return "funnel_gain" in d and "funnel_boundary" in d and bool(np.any(d["funnel_boundary"] > 0))
    if row == "friction_estimate":
        return row in d and bool(np.any(d[row]))
    return row in d


def _run_figure(res: SimResult, rows: Sequence[str], plant, transient: float, units, width: float,
                row_height: float, title: str | None):
    n = res.n_joints
    units = _units(res, units)
    names = _joint_names(res)
    truth = _truth(plant, n)
    present = [row for row in rows if _has(res, row)]
    cols = min(n, _RUN_COLUMNS)  # more joints wrap into blocks of columns, so no column is a sliver
    blocks = int(np.ceil(n / cols))
    fig = _figure(figsize=(width, row_height * len(present) * blocks + 0.6), layout="constrained")
    axes = fig.subplots(len(present) * blocks, cols, sharex=True, squeeze=False)
    for j in range(blocks * cols):
        b, c = divmod(j, cols)
        for i, row in enumerate(present):
            ax = axes[b * len(present) + i, c]
            if j >= n:
                ax.set_visible(False)
                continue
            if not _draw_row(ax, row, res, j, units[j], truth):
                ax.text(0.5, 0.5, "—", ha="center", va="center", transform=ax.transAxes, color="0.5")
            _shade(ax, transient)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(names[j])
        if j < n:
            axes[b * len(present) + len(present) - 1, c].set_xlabel("t [s]")
    status = "" if res.status == "ok" else f" — {res.status}"
    fig.suptitle((title or f"{res.meta.get('robot', '')}: {res.meta.get('controller', '')}") + status)
    return fig


def plot_run(res: SimResult, path: str | Path | None = None, *, plant=None, transient: float = 0.0,
             units: Sequence[str] | None = None, title: str | None = None, dpi: int = 110) -> "Figure":
    """One run, one column per joint (Fig. 7): e, |s| with F(t), K̂, θ̂_f, d̂, ρ̂ and u.

    Parameters
    ----------
    res : SimResult
    path : str or Path, optional
        Also write the figure there (PNG, PDF, SVG… by suffix), atomically; checked
        before anything is drawn.
    plant : Plant, optional
        The true plant: its Tustin friction [F_c, F_s, F_v] and deadzone (d_r, d_l)
        are drawn dashed beside the estimates.
    transient : float
        s, shaded.
    units : sequence of {"m", "rad"}, optional
        Per joint; errors are drawn in mm or mrad.
    title : str, optional
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    Rows a run has no data for (a PD run has no s, no estimates) are left out.
    """
    path = _check_path(path, "plot_run.path")
    fig = _run_figure(res, _RUN_ROWS, plant, transient, units, width=4.6 * min(res.n_joints, _RUN_COLUMNS) + 0.4,
                      row_height=1.9, title=title)
    if path is not None:
        save_figure(fig, path, dpi=dpi, what="plot_run.path")
    return fig
