"""A tuned controller as dependency-free C99: one ``.h``, one ``.c``, fixed n, no allocation.

PD/PID (without gravity compensation) are exported from the laws of
:mod:`adaptive_rb.controllers.pd` in :func:`_pid_row`, the DOB from ``dob_law`` in :func:`_dob_row`,
ADRC and eso_compensated from the observer's step ``eso_update`` and the laws they call in the rows
of :mod:`.eso` (one law per joint, a per-joint state); the sliding-variable laws as follows.

The update is the fused kernel of :mod:`adaptive_rb.controllers._fused` (``run_row``: the input
check, the sliding surface, every term's torque and estimate step, the deadzone inverse last)
translated from its Python source by :mod:`._translate`, with every law it calls. The terms that
are on and their options are folded into the code (a term that is off is absent); the gains are a
parameter struct whose fields are the terms' kernel blocks (``KERNEL_BLOCK``), named
``TERM_COLUMN``, with the tuned values as the initializer; the adaptive state is a struct the
caller owns. See docs/export.md for the calling convention.
"""
from __future__ import annotations

import copy
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__ as _VERSION
from ..controllers import _fused
from ..controllers import dob as _dobm
from ..controllers import pd as _pdm
from ..controllers.adrc import ADRCController
from ..controllers.dob import DisturbanceObserverController
from ..controllers.eso_compensated import ESOCompensatedController
from ..controllers.adaptive import SlidingLawController
from ..controllers.pd import PDController, PIDController
from ..terms import funnel as _fu
from ..terms import sliding as _sl
from ._translate import C_HELPERS, ArraySpec, Translator
from .eso import eso_family

__all__ = ["EXPORTABLE", "NOT_EXPORTABLE", "CExport", "export_c", "check_exportable", "write_export"]

#: Controller names whose built controller is exported (a SlidingLawController, PD/PID without G(q), the DOB,
#: ADRC and eso_compensated).
EXPORTABLE = ("pd", "pid", "dob", "adrc", "eso_compensated", "sliding_mode", "adaptive_no_comp", "adaptive",
              "robust_adaptive", "adaptive_gain_matched")

#: The other registered controllers, and why the export refuses them.
NOT_EXPORTABLE = {
    "model_based": "needs the robot's M(q), C(q, q̇), G(q) (Pinocchio) at run time",
    "passivity_adaptive": "Slotine–Li needs Pinocchio's joint-torque regressor Y(q, q̇, q̇_r, q̈_r) at run time",
    "passivity_robust_adaptive": "Slotine–Li needs Pinocchio's joint-torque regressor Y(q, q̇, q̇_r, q̈_r) at "
                                 "run time",
}

_AUTO = -1.0  # span entry of a joint whose ε_0 is chosen at the first update


def _first_span(q, v, q_d, v_d, a_d, P, span):
    """ε_0 − ε_∞ from the first sample where ε_0 is left to s(0) (FunnelBoundary.resolve)."""
    for i in range(q.shape[0]):
        e, e_dot, s, v_r, a_r = _sl.sliding_errors(q[i], v[i], q_d[i], v_d[i], a_d[i], P[i, _fused._LAM])
        final = P[i, _fused._FU_FINAL]
        span[i] = _fu.funnel_initial(abs(s), final) - final


@dataclass(frozen=True)
class CExport:
    """The generated C of one controller, and what a binding needs to drive it.

    Attributes
    ----------
    prefix : str
        C identifier prefix (``PREFIX_update``, ``PREFIX_params`` ...).
    n_joints : int
    dt : float
        Control period T the gains were tuned for, s.
    header, source : str
        The ``.h`` and ``.c`` text.
    fields : tuple of (str, tuple of int)
        The parameter struct's ``double`` fields in order, with their shapes.
    auto_initial : bool
        Whether ε_0 is chosen from s(0) at the first update (``funnel.initial`` left to the run).
    controller : str
    family : {"sliding", "pid", "dob", "adrc", "eso"}
        The state and signal layout (``SlidingLawController``'s, PD/PID's, the DOB's, ADRC's, eso_compensated's).
    parameters : tuple of float
        The tuned parameter struct's doubles in memory order (the fields flattened, C order).
    signals : tuple of str
        The rows of the state's ``sig`` (the Python controller's diagnostics keys) of a per-joint family.
    state_columns : int
        The per-joint state's width of a per-joint family (``state[N]`` if 1, else ``state[N][N_STATE]``).
    """

    prefix: str
    n_joints: int
    dt: float
    header: str
    source: str
    fields: tuple[tuple[str, tuple[int, ...]], ...]
    auto_initial: bool
    controller: str
    family: str = "sliding"
    parameters: tuple = ()
    signals: tuple = ()
    state_columns: int = 1


def _pid_row(dt, q, v, q_d, v_d, a_d, P, integral, first, out, integral_new):
    """PD/PID at every joint, in PIDController.update's order (PD: K_i = 0, I = 0, so u − I is u)."""
    for i in range(q.shape[0]):
        e, e_dot, u_pd = _pdm.pd_law(q[i], v[i], q_d[i], v_d[i], P[i, 0], P[i, 1])
        u, nxt = _pdm.pid_integral(u_pd, integral[i], e, dt, P[i, 2], P[i, 3])
        out[0, i] = e
        out[1, i] = e_dot
        out[2, i] = -integral[i]
        out[3, i] = u
        integral_new[i] = nxt


def _dob_row(dt, q, v, q_d, v_d, a_d, P, x, first, out, x_new):
    """The disturbance observer at every joint (:func:`adaptive_rb.controllers.dob.dob_law`)."""
    for i in range(q.shape[0]):
        e, e_dot, u_fb, d_hat, u, nxt = _dobm.dob_law(q[i], v[i], q_d[i], v_d[i], a_d[i], x[i], first, P[i, 0],
                                                     P[i, 1], P[i, 2], P[i, 3], P[i, 4])
        out[0, i] = e
        out[1, i] = e_dot
        out[2, i] = u_fb
        out[3, i] = d_hat
        out[4, i] = u
        x_new[i] = nxt


#: The signal rows of the PD/PID and DOB exports.
PID_SIGNALS = ("e", "e_dot", "u_integral", "u")
DOB_SIGNALS = ("e", "e_dot", "u_feedback", "disturbance_estimate", "u")


def check_exportable(name: str, ctrl=None) -> None:
    """Raise ``NotImplementedError`` unless controller ``name`` (built as ``ctrl``) is exportable."""
    if name not in EXPORTABLE:
        why = NOT_EXPORTABLE.get(name, "not a built-in controller of the exportable allow-list")
        raise NotImplementedError(f"export: controller {name!r} cannot be exported ({why}); exportable: "
                                  f"{', '.join(EXPORTABLE)}")
    if ctrl is not None:
        _check_instance(ctrl)


def _check_instance(ctrl) -> None:
    if isinstance(ctrl, SlidingLawController):
        if getattr(ctrl, "gravity", None) is not None:  # the model's G(q_d), G(q) or RNEA: Pinocchio at run time
            raise NotImplementedError(f"export: a {type(ctrl).__name__} with feedforward = "
                                      f"{ctrl.gravity.at!r} needs the robot's model (Pinocchio) at run time; "
                                      f"export it with feedforward = 'none'")
        return
    if type(ctrl) in (DisturbanceObserverController, ADRCController, ESOCompensatedController):
        return
    if type(ctrl) in (PDController, PIDController):
        if ctrl.robot is not None:
            raise NotImplementedError(f"export: a {type(ctrl).__name__} with gravity_compensation needs the robot's "
                                      f"G(q) (Pinocchio) at run time; export it with gravity_compensation = false")
        return
    raise NotImplementedError(f"export: a {type(ctrl).__name__} cannot be exported; only the sliding-variable laws "
                              f"(SlidingLawController), PD/PID without gravity compensation, the DOB, ADRC and "
                              f"eso_compensated ({', '.join(EXPORTABLE)})")


def _identifier(owner: str, value: str) -> str:
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,40}", value or ""):
        raise ValueError(f"{owner} must be a C identifier (a letter, then letters, digits, _; at most 41); "
                         f"got {value!r}")
    return value


def _initial_estimates(ctrl: SlidingLawController) -> np.ndarray:
    """The packed estimates after ``reset()`` (the kernel's layout, :data:`_fused.N_EST` columns); ``ctrl`` untouched."""
    fresh = copy.copy(ctrl)  # reset and _init_state assign new arrays: the original keeps its own
    fresh.reset()
    fresh._init_state((fresh.n_joints,))
    return fresh._est.copy()


def _c_array(values: np.ndarray) -> str:
    from ._translate import _lit
    if values.ndim == 1:
        return "{" + ", ".join(_lit(x) for x in values) + "}"
    return "{" + ", ".join(_c_array(row) for row in values) + "}"


def _calls(prefix: str, up: str, t_note: str) -> str:
    """The calling convention every exported header declares (init, reset, update), one text for both forms."""
    return f"""/* The tuned gains. */
extern const {prefix}_params {prefix}_tuned;

/* p = the tuned gains. */
void {prefix}_init({prefix}_params *p);
/* Back to the initial state of p. */
void {prefix}_reset(const {prefix}_params *p, {prefix}_state *s);
/* u (n) for time t (s), measured q, v and the reference q_d, v_d, a_d (each n).{t_note}
 * Returns 0, or 1 (nothing written, state untouched) if an input is NaN or infinite. */
int {prefix}_update(const {prefix}_params *p, {prefix}_state *s, double t, const double q[{up}_N],
                    const double v[{up}_N], const double q_d[{up}_N], const double v_d[{up}_N],
                    const double a_d[{up}_N], double u[{up}_N]);
"""


def _prologue(prefix: str, init: str, tr) -> str:
    """The start of every exported .c: its banner, includes, the tuned gains, the helpers, the translated
    laws and ``PREFIX_init``."""
    return f"""\
/* {prefix}.c: generated by adaptive_rb {_VERSION} from its law definitions; do not edit (re-export). */
#include <math.h>
#include <string.h>
#include "{prefix}.h"

const {prefix}_params {prefix}_tuned = {{
{init}
}};

{C_HELPERS}
{tr.source()}
void {prefix}_init({prefix}_params *p)
{{
    *p = {prefix}_tuned;
}}

"""

def export_c(ctrl: SlidingLawController, *, prefix: str = "arb", controller: str = "controller",
             robot: str = "robot") -> CExport:
    """Generate the C99 of ``ctrl`` (a built :class:`SlidingLawController`).

    Parameters
    ----------
    ctrl : SlidingLawController
        The tuned controller; its terms, options, gains, initial estimates and ``dt`` are exported.
    prefix : str
        C identifier prefix of every exported name.
    controller, robot : str
        Recorded in the header comment.

    Returns
    -------
    CExport
    """
    _check_instance(ctrl)
    prefix = _identifier("export.prefix", prefix)
    if not isinstance(ctrl, SlidingLawController):
        return _export_rowwise(ctrl, prefix, controller, robot)
    n, up = ctrl.n_joints, prefix.upper()
    P = _fused.pack_parameters(ctrl)
    flags = tuple(int(f) for f in _fused.pack_flags(ctrl))
    funnel = ctrl.funnel
    auto = funnel is not None and not funnel.boundary.resolved
    span = np.zeros(n) if funnel is None else np.full(n, _AUTO) if auto else np.asarray(funnel.boundary._span)
    if span.shape != (n,):  # a batch of ε_0 (one per plant) has no single export
        raise ValueError(f"export: funnel.initial must be one ε_0 per joint, shape ({n},); got {span.shape}")

    # the parameter struct: a named field per declared kernel column of every term that is on
    fields, columns, values = [], {}, []
    for attr, cls in _fused.BLOCKS:
        if getattr(ctrl, attr, None) is None:
            continue
        for name, width in cls.KERNEL_BLOCK:
            col = _fused.OFFSETS[f"{attr}.{name}"]
            fld = f"{attr}_{name}"
            for k in range(width):
                columns[col + k] = (fld, None if width == 1 else k)
            block = P[:, col:col + width]
            fields.append((fld, (n,) if width == 1 else (n, width)))
            values.append(block[:, 0] if width == 1 else block)
    est0 = _initial_estimates(ctrl)
    fields += [("funnel_span", (n,)), ("initial_estimate", (n, _fused.N_EST))]
    values += [span, est0]

    arrays = {name: ArraySpec("double", readonly=True) for name in ("q", "v", "q_d", "v_d", "a_d", "ff")}
    arrays.update(span=ArraySpec("double"), est=ArraySpec("double", f"{up}_N_EST"),
                  est_new=ArraySpec("double", f"{up}_N_EST"), out=ArraySpec("double", f"{up}_N"),
                  count=ArraySpec("long long", readonly=True), count_new=ArraySpec("long long"))
    tr = Translator(prefix, f"{up}_N", arrays, "P", f"{prefix}_params", columns, {"flags": flags})
    step = tr.function(_fused.run_row)
    first = tr.function(_first_span) if auto else None

    digest = hashlib.sha256(tr.source().encode()).hexdigest()[:16]
    sig_defs = "\n".join(f"#define {up}_SIG_{s.upper()} {k}" for k, s in enumerate(_fused.SIGNALS))
    est_defs = "\n".join([f"#define {up}_EST_K {_fused.EST_K.start}          /* bound estimates K_hat, 4 columns */",
                          f"#define {up}_EST_THETA {_fused.EST_THETA.start}      /* friction theta_f = [Fc, Fs, Fv], 3 columns */",
                          f"#define {up}_EST_DR {_fused.EST_DR}         /* deadzone right width d_r >= 0 */",
                          f"#define {up}_EST_DL {_fused.EST_DL}         /* deadzone left width d_l <= 0 */",
                          f"#define {up}_EST_RHO {_fused.EST_RHO}        /* funnel gain rho */",
                          f"#define {up}_EST_SIDE {_fused.EST_SIDE}      /* side p of the previous u_d (1, 0; -1 before the first) */"])
    widths = {f: "" if len(shape) == 1 else f"[{shape[1]}]" for f, shape in fields}
    widths["initial_estimate"] = f"[{up}_N_EST]"
    struct_fields = "\n".join(f"    double {f}[{up}_N]{widths[f]};" for f, _ in fields)
    terms_on = [attr for attr, _ in _fused.BLOCKS if getattr(ctrl, attr, None) is not None]
    guard = f"{up}_H"
    header = f"""\
/* {prefix}.h: {controller} on {robot}, exported by adaptive_rb {_VERSION} (adaptive-rb export).
 *
 * Dependency-free C99, fixed n = {n}, no dynamic allocation, not thread-safe per state.
 * Terms: {', '.join(terms_on)}; translated law source digest {digest}.
 * Units: SI (m or rad, m/s or rad/s, m/s^2 or rad/s^2; u in N or N*m); t in s.
 * Timing: call {prefix}_update once per control period dt = {ctrl.dt!r} s, at t = k dt, with the
 * measured state sampled at t; hold u until the next call. The estimates it returns were
 * advanced by one explicit-Euler step of dt (the gains were tuned for this dt).
 */
#ifndef {guard}
#define {guard}

#define {up}_N {n}
#define {up}_N_EST {_fused.N_EST}
#define {up}_N_SIG {_fused.N_SIG}
#define {up}_DT {ctrl.dt!r}
{est_defs}
{sig_defs}

/* The gains: each term's per-joint kernel block, named TERM_COLUMN (see docs/export.md). */
typedef struct {{
{struct_fields}
}} {prefix}_params;

/* The adaptive state, owned by the caller. */
typedef struct {{
    double est[{up}_N][{up}_N_EST];      /* estimates the next update uses */
    double est_used[{up}_N][{up}_N_EST]; /* estimates the last update used */
    double sig[{up}_N_SIG][{up}_N];      /* the last update's signals, rows {up}_SIG_* */
    long long outside_count[{up}_N];     /* control steps outside the funnel */
    double span[{up}_N];                 /* eps_0 - eps_inf in use */
    int started;
}} {prefix}_state;

{_calls(prefix, up, '')}
#endif
"""
    init = ",\n".join(f"    .{f} = {_c_array(np.asarray(val, dtype=float))}" for (f, _), val in zip(fields, values))
    first_call = (f"""    if (!s->started) {{
        {first.cname}(q, v, q_d, v_d, a_d, p, s->span);
    }}
""" if auto else "")
    source = _prologue(prefix, init, tr) + f"""\
void {prefix}_reset(const {prefix}_params *p, {prefix}_state *s)
{{
    memcpy(s->est, p->initial_estimate, sizeof s->est);
    memcpy(s->est_used, p->initial_estimate, sizeof s->est_used);
    memset(s->sig, 0, sizeof s->sig);
    memset(s->outside_count, 0, sizeof s->outside_count);
    memcpy(s->span, p->funnel_span, sizeof s->span);
    s->started = 0;
}}

int {prefix}_update(const {prefix}_params *p, {prefix}_state *s, double t, const double q[{up}_N],
                    const double v[{up}_N], const double q_d[{up}_N], const double v_d[{up}_N],
                    const double a_d[{up}_N], double u[{up}_N])
{{
    static const double ff[{up}_N] = {{0.0}};  /* the model's feed-forward: none is exported */
    double est_new[{up}_N][{up}_N_EST];
    long long count_new[{up}_N];
    int i;
{first_call}    if ({step.cname}(t, {up}_DT, q, v, q_d, v_d, a_d, ff, p, s->span, s->est, s->outside_count, s->sig, est_new,
             count_new) == 0.0) {{
        return 1;
    }}
    s->started = 1;
    memcpy(s->est_used, s->est, sizeof s->est);
    memcpy(s->est, est_new, sizeof s->est);
    memcpy(s->outside_count, count_new, sizeof s->outside_count);
    for (i = 0; i < {up}_N; ++i) {{
        u[i] = s->sig[{up}_SIG_U][i];
    }}
    return 0;
}}
"""
    return CExport(prefix, n, ctrl.dt, header, source, tuple(fields), auto, controller, "sliding", _flat(values))


def _flat(values) -> tuple:
    return tuple(float(x) for v in values for x in np.asarray(v, dtype=float).ravel())


def _rowwise_family(ctrl):
    """(family, row, signals, state name, state columns, fields, values, flags, law text) of a per-joint export."""
    n = ctrl.n_joints
    if isinstance(ctrl, (ADRCController, ESOCompensatedController)):
        family, row, signals, width, fields, values, flags, law_doc = eso_family(ctrl)
        return family, row, signals, "x", width, fields, values, flags, law_doc
    if isinstance(ctrl, DisturbanceObserverController):
        fields = tuple((f, (n,)) for f in ("nominal_inertia", "kp", "kd", "observer_gain", "alpha"))
        values = (ctrl.nominal_inertia, ctrl._kp, ctrl._kd, ctrl._gain, ctrl._alpha)
        law_doc = ("u = J_n a_d - Kd de - Kp e + d_hat, d_hat = x - J_n w' v, x <- alpha x + (1 - alpha)(u + J_n w' v)"
                   " (x = J_n w' v at the first update)")
        return "dob", _dob_row, DOB_SIGNALS, "x", 1, fields, values, None, law_doc
    pid = isinstance(ctrl, PIDController)
    fields = (("kp", (n,)), ("kd", (n,)), ("ki", (n,)), ("integral_limit", (n,)))
    values = (ctrl.kp, ctrl.kd, ctrl.ki if pid else np.zeros(n), ctrl.integral_limit if pid else np.full(n, np.inf))
    law_doc = "u = -Kp e - Kd de - I, I <- clip(I + dt Ki e, +-I_max) after u (anti-windup)"
    return "pid", _pid_row, PID_SIGNALS, "integral", 1, fields, values, None, law_doc


def _export_rowwise(ctrl, prefix: str, controller: str, robot: str) -> CExport:
    """PD/PID (:func:`_pid_row`), the DOB (:func:`_dob_row`), ADRC and eso_compensated (:mod:`.eso`): one law per
    joint, a per-joint state of one or more values."""
    n, up = ctrl.n_joints, prefix.upper()
    family, row, signals, state, width, fields, values, flags, law_doc = _rowwise_family(ctrl)
    columns, col = {}, 0
    for f, shape in fields:
        for k in range(1 if len(shape) == 1 else shape[1]):
            columns[col] = (f, None if len(shape) == 1 else k)
            col += 1
    state_row = None if width == 1 else f"{up}_N_STATE"
    arrays = {name: ArraySpec("double", readonly=True) for name in ("q", "v", "q_d", "v_d", "a_d")}
    arrays.update({state: ArraySpec("double", state_row, readonly=True), f"{state}_new": ArraySpec("double", state_row),
                   "out": ArraySpec("double", f"{up}_N")})
    tr = Translator(prefix, f"{up}_N", arrays, "P", f"{prefix}_params", columns, {} if flags is None else
                    {"flags": flags})
    step = tr.function(row)
    digest = hashlib.sha256(tr.source().encode()).hexdigest()[:16]
    sig_defs = "\n".join(f"#define {up}_SIG_{s.upper()} {k}" for k, s in enumerate(signals))
    widths = {f: "" if len(shape) == 1 else f"[{shape[1]}]" for f, shape in fields}
    struct_fields = "\n".join(f"    double {f}[{up}_N]{widths[f]};" for f, _ in fields)
    init = ",\n".join(f"    .{f} = {_c_array(np.asarray(val, dtype=float))}" for (f, _), val in zip(fields, values))
    dims = f"[{up}_N]" + ("" if width == 1 else f"[{up}_N_STATE]")
    call = {"t": "t", "dt": f"{up}_DT", "q": "q", "v": "v", "q_d": "q_d", "v_d": "v_d", "a_d": "a_d", "P": "p",
            state: f"s->{state}", "first": "s->started ? 0.0 : 1.0", "out": "s->sig", f"{state}_new": "state_new"}
    args = ", ".join(call[a] for a in step.params)
    header = f"""\
/* {prefix}.h: {controller} on {robot}, exported by adaptive_rb {_VERSION} (adaptive-rb export).
 *
 * Dependency-free C99, fixed n = {n}, no dynamic allocation. Per joint: {law_doc}.
 * Translated law source digest {digest}.
 * Units: SI (m or rad, m/s or rad/s; u in N or N*m); t in s.
 * Timing: call {prefix}_update once per control period dt = {ctrl.dt!r} s with the state sampled then;
 * hold u until the next call.
 */
#ifndef {up}_H
#define {up}_H

#define {up}_N {n}
#define {up}_N_SIG {len(signals)}
#define {up}_N_STATE {width}
#define {up}_DT {ctrl.dt!r}
{sig_defs}

typedef struct {{
{struct_fields}
}} {prefix}_params;

typedef struct {{
    double {state}{dims};  /* the per-joint state the next update uses */
    double sig[{up}_N_SIG][{up}_N];      /* the last update's signals, rows {up}_SIG_* */
    int started;
}} {prefix}_state;

{_calls(prefix, up, ' t is unused by this law (kept for the common calling convention).')}
#endif
"""
    source = _prologue(prefix, init, tr) + f"""\
void {prefix}_reset(const {prefix}_params *p, {prefix}_state *s)
{{
    (void)p;
    memset(s, 0, sizeof *s);
}}

int {prefix}_update(const {prefix}_params *p, {prefix}_state *s, double t, const double q[{up}_N],
                    const double v[{up}_N], const double q_d[{up}_N], const double v_d[{up}_N],
                    const double a_d[{up}_N], double u[{up}_N])
{{
    double state_new{dims};
    int i;
    (void)t;
    for (i = 0; i < {up}_N; ++i) {{
        if (!isfinite(q[i]) || !isfinite(v[i]) || !isfinite(q_d[i]) || !isfinite(v_d[i]) || !isfinite(a_d[i])) {{
            return 1;
        }}
    }}
    {step.cname}({args});
    memcpy(s->{state}, state_new, sizeof s->{state});
    s->started = 1;
    for (i = 0; i < {up}_N; ++i) {{
        u[i] = s->sig[{up}_SIG_U][i];
    }}
    return 0;
}}
"""
    return CExport(prefix, n, ctrl.dt, header, source, fields, False, controller, family, _flat(values),
                   tuple(signals), width)


def write_export(exp: CExport, directory: str | Path) -> tuple[Path, Path]:
    """Write ``PREFIX.h`` and ``PREFIX.c`` into ``directory`` (created if missing); returns their paths."""
    from .._atomic import write_text

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return (write_text(d / f"{exp.prefix}.h", exp.header, what="export -o"),
            write_text(d / f"{exp.prefix}.c", exp.source, what="export -o"))
