"""What the HTML replay plots beside the scene: per joint the min–max envelopes of e, |s| against the
funnel F(t), u and τ, their axis limits and labels, and the side panel's table of figures of merit.

Used by :func:`adaptive_rb.visualize.export_html`; :mod:`adaptive_rb.visualize` re-exports the public names.
"""
from __future__ import annotations

import base64
import html
from typing import Sequence

import numpy as np

from ._meshcat_scene import DEFAULT_FPS, _frames
from .log import SimResult

__all__ = ["replay_data", "PLOT_BUCKETS"]

#: Points per plotted series in the HTML replay: each is the min and max of its slice of the log,
#: so spikes and chattering stay visible at any decimation.
PLOT_BUCKETS = 1000


def _metrics_rows(res: SimResult, transient: float, units: Sequence[str]) -> str:
    """The side panel's table: :func:`adaptive_rb.metrics.summarize` after ``transient``, and the window it used.

    A run that ended inside the transient (diverged or stopped) is summarised over all its
    steps, as the terminal's table does, and the page says so.
    """
    from .metrics import summarize

    if res.n_steps == 0:
        return ""
    t0 = transient if res.t[-1] >= transient else 0.0
    m = summarize(res, t0)
    names = res.meta.get("joint_names") or [str(j) for j in range(res.n_joints)]
    rows = ["<tr><th>joint</th><th>RMS e</th><th>max |e|</th><th>steps outside F</th></tr>"]
    for j, name in enumerate(names):
        u = {"m": "mm", "rad": "mrad"}[units[j]]
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{1e3 * m['rms_error'][j]:.4g} {u}</td>"
                    f"<td>{1e3 * m['max_error'][j]:.4g} {u}</td><td>{m['funnel_violations'][j]}</td></tr>")
    if t0 == transient:
        window = f"over t &ge; {t0:g} s" + (f" (the first {transient:g} s, the transient, excluded)" if t0 > 0
                                               else " (the whole run, no transient excluded)")
    else:
        window = (f"over the whole run: it ended at t = {res.t[-1]:g} s, inside the transient of {transient:g} s")
    return f'<p id="metrics-window">RMS and max |e| {window}</p><table>{"".join(rows)}</table>'


def _b64f32(x) -> str:
    return base64.b64encode(np.ascontiguousarray(x, dtype=np.float32).tobytes()).decode("ascii")


def _envelope(x: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per bucket (rows ``starts[i]:starts[i+1]``) the min and max of ``x``, NaN-free."""
    x = np.where(np.isfinite(x), x, np.nan)
    filled = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
    return np.minimum.reduceat(filled, starts, axis=0), np.maximum.reduceat(filled, starts, axis=0)


def _limits(values: np.ndarray, window: np.ndarray, what: str) -> tuple[float, float, str]:
    """y limits of a linear axis: the whole range, unless a part (the transient, rare spikes) flattens the rest.

    Returns (lo, hi, note): the note says what was cut off, for the axis label.
    """
    v = values[np.isfinite(values)]
    if v.size == 0:
        return -1.0, 1.0, ""
    lo, hi = float(v.min()), float(v.max())
    note = ""
    w = values[window & np.isfinite(values)]
    if w.size >= 10:
        plo, phi = np.percentile(w, [0.5, 99.5])
        if hi - lo > 5 * max(phi - plo, 1e-300):
            lo, hi = float(plo), float(phi)
            note = f" ({what} clipped: range {v.min():.3g} … {v.max():.3g})"
    pad = 0.08 * max(hi - lo, abs(hi) * 1e-3, 1e-12)
    return lo - pad, hi + pad, note


def replay_data(res: SimResult, *, transient: float, units: Sequence[str], fps: float = DEFAULT_FPS,
                buckets: int = PLOT_BUCKETS) -> dict:
    """The HTML replay's plot data: per joint the e, |s| and F(t), u and τ envelopes, and their values at each frame.

    Parameters
    ----------
    res : SimResult
    transient : float
        s; shaded, and the axes' scale is chosen over t ≥ transient when the transient would flatten the rest.
    units : sequence of {"m", "rad"}
    fps : float
        Frames per simulated second of the animation (the cursor reads frame ``round(t · fps)``).
    buckets : int
        Points per series: each is the min and max of its slice of the log.

    Returns
    -------
    dict
        JSON-ready: ``t`` (buckets,) s, float32 base64; ``joints``: per joint ``name`` and ``axes``
        (``signal``, ``label``, ``unit``, ``log``, ``lo``, ``hi``, ``frame`` values and ``series``
        with ``lo``/``hi`` envelopes); ``signals``; ``fps``, ``nframes``, ``t0``, ``t1``, ``transient``.
    """
    n_steps = res.n_steps
    b = int(min(max(buckets, 1), n_steps))
    starts = np.unique(np.linspace(0, n_steps, b + 1).astype(int)[:-1])
    ends = np.append(starts[1:], n_steps)
    t_mid = res.t[(starts + ends - 1) // 2]
    frames = _frames(res, fps)
    window = res.t >= (transient if res.t[-1] >= transient else 0.0)
    names = res.meta.get("joint_names") or [f"joint {j}" for j in range(res.n_joints)]
    d = res.diagnostics
    milli = {"m": "mm", "rad": "mrad"}
    effort = {"m": "N", "rad": "N·m"}
    rate = {"m": "m/s", "rad": "rad/s"}
    has_s = "s" in d
    has_f = "funnel_boundary" in d and bool(np.any(d["funnel_boundary"] > 0))
    e_all, e_hi_all = _envelope(1e3 * res.error, starts)
    u_lo_all, u_hi_all = _envelope(res.u, starts)
    tau_lo_all, tau_hi_all = _envelope(res.tau, starts)
    joints = []
    for j in range(res.n_joints):
        unit = units[j]
        axes = []
        e = 1e3 * res.error[:, j]
        lo, hi, note = _limits(e, window, "transient")
        axes.append({"signal": "e", "label": f"e = q − q_d [{milli[unit]}]{note}", "unit": milli[unit],
                     "log": False, "lo": lo, "hi": hi, "frame": _b64f32(e[frames]),
                     "series": [{"name": "e", "color": "#1f77b4", "dash": False,
                                 "lo": _b64f32(e_all[:, j]), "hi": _b64f32(e_hi_all[:, j])}]})
        if has_s:
            s_abs = np.abs(d["s"][:, j])
            series = []
            slo, shi = _envelope(s_abs, starts)
            series.append({"name": "|s|", "color": "#1f77b4", "dash": False, "lo": _b64f32(slo), "hi": _b64f32(shi)})
            top = [float(np.nanmax(s_abs))] if np.isfinite(s_abs).any() else [1.0]
            if has_f:
                fb = d["funnel_boundary"][:, j]
                flo, fhi = _envelope(fb, starts)
                series.append({"name": "F(t)", "color": "#000000", "dash": True, "lo": _b64f32(flo),
                               "hi": _b64f32(fhi)})
                top.append(float(np.nanmax(fb)))
            pos = s_abs[window & (s_abs > 0) & np.isfinite(s_abs)]
            floor = float(np.percentile(pos, 1)) if pos.size else 1e-9
            hi_s = max(max(top), floor * 10)
            axes.append({"signal": "s", "label": f"|s| and the funnel F(t) [{rate[unit]}], log scale",
                         "unit": rate[unit], "log": True, "lo": floor / 2, "hi": hi_s * 1.5,
                         "frame": _b64f32(s_abs[frames]), "series": series})
        u = res.u[:, j]
        lo, hi, note = _limits(np.concatenate([u, res.tau[:, j]]), np.concatenate([window, window]), "spikes")
        axes.append({"signal": "u", "label": f"u (command), τ (after the deadzone) [{effort[unit]}]{note}",
                     "unit": effort[unit], "log": False, "lo": lo, "hi": hi, "frame": _b64f32(u[frames]),
                     "series": [{"name": "u", "color": "#1f77b4", "dash": False, "lo": _b64f32(u_lo_all[:, j]),
                                 "hi": _b64f32(u_hi_all[:, j])},
                                {"name": "τ", "color": "#ff7f0e", "dash": False, "lo": _b64f32(tau_lo_all[:, j]),
                                 "hi": _b64f32(tau_hi_all[:, j])}]})
        joints.append({"name": str(names[j]), "axes": axes})
    signals = [["e", "error e"]] + ([["s", "|s| and F"]] if has_s else []) + [["u", "command u"]]
    return {"t": _b64f32(t_mid), "t0": float(res.t[0]), "t1": float(max(res.t[-1], res.t[0] + 1e-9)),
            "transient": float(transient), "fps": float(fps), "nframes": int(len(frames)),
            "joints": joints, "signals": signals}
