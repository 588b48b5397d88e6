"""The vectorised plant step of a batch: ABA on the ModelPool (or one model per run) and stick–slip.

Every run follows :meth:`adaptive_rb.plant.Plant.step`: the same Karnopp-like
stick–slip algorithm (holding forces, breakaway, zero crossings located by the
shared kernels of :mod:`adaptive_rb.plant._kernels`) with the arithmetic on ``(B, n)``
arrays.

Round-off
---------
``abaInParallel`` evaluates ABA in Pinocchio's WORLD convention while ``pin.aba``
(used by :class:`~adaptive_rb.plant.Plant`) defaults to LOCAL; both are exact
algorithms, so the two differ by round-off (≈1e-15 relative per call). The
per-run-model path and the stuck-joint solves use the very calls of ``Plant``
and agree with it bit for bit.

Constant dynamics
-----------------
When every joint is prismatic (:func:`~adaptive_rb.plant.batch.constant_inertia`, the one decision;
:attr:`BatchPlant.dynamics_path` ``"constant"``), M does not depend on q, C = 0 and the generalised
gravity is constant, so the step asks Pinocchio once: M⁻¹ (``pin.computeMinverse``) and the bias
b = ``pin.rnea(q₀, 0, 0)`` of the nominal model, and every evaluation is q̈ = M⁻¹ (τ/α − b), run r's
own constant (αᵣ M)⁻¹ through the same τ/α as ABA's; the stuck joints' M⁻¹ columns are columns of that
matrix. This is still Pinocchio's dynamics (crba-level quantities computed once, not re-derived); it
agrees with ABA to round-off (``tests/test_constant_dynamics.py``: 1e-12 of each signal's size).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import nonlinearities as _nl
from . import _kernels as _k
from ._kernels import E_DELTA, E_JOINT, N_EVENT, crossing_accept, crossing_start, max_events
from .integrators import INTEGRATORS, recording, rk4_step, semi_implicit_euler_step
from .rigid import constrained_acceleration
from . import _rowstep as _rs
from .batch import BatchPlant, constant_inertia

__all__ = ["BatchDynamics"]

#: The integrators the compiled per-run step writes out (any other runs on the vectorised path).
_ROW_STEPS = (rk4_step, semi_implicit_euler_step)
#: A round of the compiled step asks for this many rows a thread before it uses more than one ABA thread.
_ROWS_PER_THREAD = 64


def constant_dynamics(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """M⁻¹ and the bias b = RNEA(q₀, 0, 0) of a model with :func:`constant_inertia`, from Pinocchio.

    Returns
    -------
    minv : ndarray, shape (n, n)
        M⁻¹ (``pin.computeMinverse`` at the neutral configuration, its upper triangle mirrored), 1/kg
        for prismatic joints.
    bias : ndarray, shape (n,)
        The generalised gravity at rest, N.
    """
    if not constant_inertia(model):
        raise ValueError("constant_dynamics: the model's M depends on q (a joint off batch.PRISMATIC_JOINTS); "
                         f"got joints {[j.shortname() for j in list(model.joints)[1:]]}")
    data = model.createData()
    q0 = pin.neutral(model)
    upper = np.triu(pin.computeMinverse(model, data, q0))
    minv = np.ascontiguousarray(upper + np.triu(upper, 1).T)
    bias = np.ascontiguousarray(pin.rnea(model, data, q0, np.zeros(model.nv), np.zeros(model.nv)), dtype=float)
    return minv, bias


class BatchDynamics:
    """The vectorised plant step of a :class:`BatchPlant` (mirrors :meth:`Plant.step`)."""

    def __init__(self, plant: BatchPlant):
        self.p = plant
        robot = plant.robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.n = plant.n_joints
        self.alpha = plant.inertia_scale
        self.unit_alpha = bool(np.all(plant.inertia_scale == 1.0))
        if plant.models is None:
            self.pool = pin.ModelPool(self.model, plant.num_threads)
            free_fall = self.model.copy()
            free_fall.gravity.setZero()
            self.pool0 = pin.ModelPool(free_fall, plant.num_threads)  # ABA(q, 0, e_j) = M⁻¹ e_j
            self.datas = None
        else:
            self.pool = None
            self.datas = [m.createData() for m in plant.models]
        self.rows = None  # the work arrays of step_rows, made at its first call
        #: Tustin stick–slip on the ModelPool by the compiled per-run state machine (:meth:`step_rows`);
        #: False: the vectorised numpy path (:meth:`integrate`, :meth:`segments`), the same numbers.
        self.compiled = _k.AVAILABLE and self.pool is not None
        #: Every joint prismatic (:func:`constant_inertia`): M (and so M⁻¹) does not depend on q, and the
        #: compiled step computes the M⁻¹ columns of the stuck joints once a segment instead of at every
        #: stage when it calls ABA. False: at every stage.
        self.constant_mass = constant_inertia(self.model)
        #: :attr:`BatchPlant.dynamics_path` of this batch; ``"constant"``: q̈ = M⁻¹ (τ/α − b) (the module
        #: notes). Setting :attr:`constant` False takes the ABA path on the same batch (the tests compare both).
        self.path = plant.dynamics_path
        self._constant = self.path == "constant"
        self.minv, self.bias = constant_dynamics(self.model) if self.constant else (np.zeros((self.n, self.n)),
                                                                                    np.zeros(self.n))

    @property
    def constant(self) -> bool:
        """Whether the step takes q̈ = M⁻¹ (τ/α − b) (the module notes); True on the ``"constant"`` path.
        Settable to False (the ABA path on the same batch); True is refused on any other path."""
        return self._constant

    @constant.setter
    def constant(self, on: bool) -> None:
        if on and self.path != "constant":
            raise ValueError(f"BatchDynamics.constant can be True only on the 'constant' dynamics path "
                             f"(plant.batch.constant_inertia); this batch's path is {self.path!r}")
        self._constant = bool(on)

    # per-run model and data
    def md(self, r: int):
        if self.datas is None:
            return self.model, self.data
        return self.p.models[r], self.datas[r]

    def aba(self, rows: np.ndarray, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ for runs ``rows`` (arrays (R, n)), τ already divided by α."""
        if self.constant:
            return self.constant_aba(tau)
        if self.pool is not None:
            a = np.empty_like(q)
            pin.abaInParallel(self.p.num_threads, self.pool, q.T, v.T, tau.T, a.T)
            return a
        a = np.empty_like(q)
        for i, r in enumerate(rows):
            m, d = self.p.models[r], self.datas[r]
            a[i] = pin.aba(m, d, q[i], v[i], tau[i])
        return a

    def constant_aba(self, tau: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹ (τ − b) of every row of ``tau`` (R, n) (model units, τ ÷ α): the constant path's ABA,
        by the compiled step's own function when numba is present."""
        tau = np.ascontiguousarray(tau, dtype=float)
        if not _k.AVAILABLE:
            return (tau - self.bias) @ self.minv.T
        a = np.empty_like(tau)
        _rs.constant_rows(self.minv, self.bias, tau, a)
        return a

    def sliding_friction(self, rows, v, direction):
        p = self.p
        return _nl.tustin(v, direction, p.coulomb[rows], p.static[rows] - p.coulomb[rows], p.viscous[rows],
                              p.stribeck_velocity[rows])

    def constrained(self, r: int, q, v, tau, free_idx, stuck_idx):
        """Plant._constrained for run r on its (nominal or own) model; τ in the model's units (÷α)."""
        model, data = self.md(r)
        return constrained_acceleration(model, data, q, v, tau, free_idx, stuck_idx)

    def resolve_row(self, r: int, q, v, stuck, direction, tau) -> np.ndarray:
        """Plant._resolve_sticking for run r (``stuck``/``direction`` are updated in place)."""
        p = self.p
        fs = p.static[r]
        alpha = self.alpha[r]
        rr = np.array([r])
        fric = lambda: self.sliding_friction(rr, v[None], direction[None])[0]  # noqa: E731
        f = fric()
        held = np.zeros(self.n)
        while stuck.any():
            stuck_idx = np.flatnonzero(stuck)
            free_idx = np.flatnonzero(~stuck)
            net = tau - f
            if alpha != 1.0:
                net = net / alpha
            _, hold = self.constrained(r, q, v, net, free_idx, stuck_idx)
            if alpha != 1.0:
                hold = alpha * hold
            held[stuck_idx] = hold
            j = _nl.breakaway(held, fs, stuck)  # the one stick/breakaway decision
            if j < 0:
                f[stuck_idx] = hold
                break
            stuck[j] = False
            direction[j] = np.sign(held[j])
            f = fric()
        return f

    # ------------------------------------------------ vectorised stick–slip (ModelPool path)
    def minv_columns(self, q: np.ndarray, stuck: np.ndarray) -> np.ndarray:
        """cols[r, :, j] = M(q_r)⁻¹ e_j where joint j of row r is stuck, else 0; shape (R, n, n)."""
        R, n = q.shape
        r_idx, j_idx = np.nonzero(stuck)
        K = r_idx.size
        cols = np.zeros((R, n, n))
        if K == 0:
            return cols
        if self.constant:  # M⁻¹ does not depend on q
            cols[r_idx, :, j_idx] = self.minv[:, j_idx].T
            return cols
        qs = np.ascontiguousarray(q[r_idx])
        unit = np.zeros((K, n))
        unit[np.arange(K), j_idx] = 1.0
        a = np.empty((K, n))
        pin.abaInParallel(self.p.num_threads, self.pool0, qs.T, np.zeros((n, K), order="F"), unit.T, a.T)
        cols[r_idx, :, j_idx] = a
        return cols

    @staticmethod
    def holding(cols: np.ndarray, stuck: np.ndarray, a0: np.ndarray) -> np.ndarray:
        """Holding forces f_S = W⁻¹ a0_S, W = (M⁻¹)_SS (zeros on the free joints), model units.

        With the stuck joints held, a = a0 + M⁻¹ E_S λ and a_S = 0 give W λ = −a0_S;
        f_S = −λ equals Plant's τ_S − h_S − M_SF q̈_F.
        """
        s = stuck.astype(float)
        n = s.shape[1]
        W = cols * s[:, :, None]
        W = W * s[:, None, :]
        idx = np.arange(n)
        W[:, idx, idx] += 1.0 - s
        return np.linalg.solve(W, (a0 * s)[..., None])[..., 0]

    def resolve_rows(self, rows, q, v, stuck, direction, tau):
        """Plant._resolve_sticking on every run of ``rows`` at once; updates stuck/direction in place.

        Returns the M⁻¹ columns of the initially stuck joints at q (reused by the first stage).
        """
        p = self.p
        qR, vR, tauR = q[rows], v[rows], tau[rows]
        stR, dirR = stuck[rows], direction[rows]
        cols = self.minv_columns(qR, stR)
        fs = p.static[rows]
        alpha = None if self.unit_alpha else self.alpha[rows][:, None]
        pending = np.ones(rows.size, bool)
        while True:
            i = np.flatnonzero(pending)
            if i.size == 0:
                break
            f = self.sliding_friction(rows[i], vR[i], dirR[i])
            net = tauR[i] - f
            a0 = self.aba(rows[i], qR[i], vR[i], net if alpha is None else net / alpha[i])
            hold = self.holding(cols[i], stR[i], a0)
            if alpha is not None:
                hold = alpha[i] * hold
            k = _nl.breakaway_rows(np.ascontiguousarray(hold), fs[i], stR[i])  # the one decision, per run
            release = k >= 0
            rel, kr = i[release], k[release]
            stR[rel, kr] = False
            dirR[rel, kr] = np.sign(hold[release, kr])
            pending[i[~release]] = False
            pending &= stR.any(axis=1)
        stuck[rows], direction[rows] = stR, dirR
        return cols

    def resolve(self, rows, q, v, stuck, direction, tau):
        """Plant._resolve_sticking on the runs ``rows`` (stuck/direction updated in place); returns the
        M⁻¹ columns of their initially stuck joints on the batched path, else None."""
        if not rows.size:
            return None
        if self.pool is not None and self.p.stick_solver == "batched":
            return self.resolve_rows(rows, q, v, stuck, direction, tau)
        for r in rows:
            self.resolve_row(r, q[r], v[r], stuck[r], direction[r], tau[r])
        return None

    def step(self, q, v, z, stuck, direction, tau, h, integrator, active):
        """One plant step of every active run; returns (q, v, z, stuck, direction).

        ``h``: s, a scalar or one length per run, shape (B,) (a drive's delayed-hold pieces differ by run)."""
        p = self.p
        per_run = np.ndim(h) > 0
        step_fn = INTEGRATORS[integrator]
        if self.compiled and p.friction == "tustin" and p.stick_solver == "batched" and step_fn in _ROW_STEPS:
            if not per_run:
                return self.step_rows(q, v, z, stuck, direction, tau, h, step_fn is rk4_step, active)
            h = np.asarray(h, dtype=float)
            for length in np.unique(h[active]):  # the runs of one step length at a time (a drive's hold pieces)
                q, v, z, stuck, direction = self.step_rows(q, v, z, stuck, direction, tau, float(length),
                                                           step_fn is rk4_step, active & (h == length))
            return q, v, z, stuck, direction
        B, n = q.shape
        stuck, direction = stuck.copy(), direction.copy()
        cols0 = rows_stuck = None
        if p.friction == "tustin":
            rows_stuck = np.flatnonzero(stuck.any(axis=1) & active)
            cols0 = self.resolve(rows_stuck, q, v, stuck, direction, tau)
            moving_rows = ~stuck.all(axis=1) & active
        else:
            moving_rows = active
        rows = np.flatnonzero(moving_rows)
        if rows.size == 0:
            return q, v, z, stuck, direction
        all_rows = rows.size == B
        sel = slice(None) if all_rows else rows
        hR = np.asarray(h, dtype=float)[rows][:, None] if per_run else h
        qn, vn, zn, a0, an = self.integrate(rows, sel, q, v, z, stuck, direction, tau, hR, step_fn, cols0, rows_stuck)
        if p.friction == "tustin":
            stR, dirR = stuck[sel], direction[sel]
            if stR.any():
                vn = np.where(stR, 0.0, vn)
            crossed = ~stR & (dirR * vn <= 0.0)
            if crossed.any():
                inside = (crossed & (dirR * v[sel] > 0.0)).any(axis=1)  # runs whose crossing may be inside
                q1, v1 = qn, vn
                vn = np.where(crossed, 0.0, vn)
                stR = stR | crossed
                dirR = np.where(crossed, 0.0, dirR)
                if inside.any():
                    c = np.flatnonzero(inside)
                    qn, out = qn.copy(), self.segments(rows[c], q, v, stuck, direction, tau,
                                                       np.asarray(h, dtype=float)[rows[c]] if per_run else h,
                                                       step_fn, q1[c], v1[c], a0[c], an[c])
                    qn[c], vn[c], stR[c], dirR[c] = out
        if all_rows:
            q, v, z = qn, vn, zn
            if p.friction == "tustin":
                stuck, direction = stR, dirR
        else:
            q, v = q.copy(), v.copy()
            q[rows], v[rows] = qn, vn
            if z is not None:
                z = z.copy()
                z[rows] = zn
            if p.friction == "tustin":
                stuck[rows], direction[rows] = stR, dirR
        return q, v, z, stuck, direction

    def step_rows(self, q, v, z, stuck, direction, tau, h, rk4, active):
        """:meth:`step` with stick–slip on the ModelPool: every run its own state machine
        (:func:`adaptive_rb.plant._rowstep.advance`), one ``abaInParallel`` call a round for the
        accelerations every waiting run asks for and one for the M⁻¹ columns of its stuck joints.
        The same arithmetic as :meth:`integrate` and :meth:`segments`, with the first stage of a
        segment computed once (the resolution's last ABA, reused by the segment and every trial
        of its reversal search). On the constant path every run answers its own requests (no round)."""
        p = self.p
        B, n = q.shape
        w = self.rows
        if w is None:
            fc = np.ascontiguousarray(p.coulomb, dtype=float)
            w = self.rows = {
                "X": np.zeros((B, _rs.N_X, n)), "S": np.zeros((B, _rs.N_S)), "I": np.zeros((B, _rs.N_I), np.int64),
                "E": np.zeros((B, N_EVENT)), "cols": np.zeros((B, n, n)),
                "fc": fc, "span": np.ascontiguousarray(p.static - p.coulomb, dtype=float),
                "fv": np.ascontiguousarray(p.viscous, dtype=float),
                "vs": np.ascontiguousarray(p.stribeck_velocity, dtype=float),
                "fs": np.ascontiguousarray(p.static, dtype=float),
                "alpha": np.ascontiguousarray(self.alpha, dtype=float),
                "Aa": np.zeros((B, n)), "Ac": np.zeros((B * n, n)), "slot_a": np.zeros(B, np.int64),
                "slot_c": np.zeros((B, n), np.int64), "Qa": np.zeros((B, n)), "Va": np.zeros((B, n)),
                "Ta": np.zeros((B, n)), "Qc": np.zeros((B * n, n)), "Uc": np.zeros((B * n, n)),
                "Zc": np.zeros((B * n, n)), "counts": np.zeros(2, np.int64), "W": np.zeros((n, n)),
                "b": np.zeros(n), "idx": np.zeros(n, np.int64), "hold": np.zeros(n)}
        X = w["X"]
        _rs.load_rows(X, q, v, np.ascontiguousarray(tau, dtype=float), stuck, direction)
        rows = np.flatnonzero(active).astype(np.int64)
        args = (w["X"], w["S"], w["I"], w["E"], w["cols"], w["fc"], w["span"], w["fv"], w["vs"], w["fs"], w["alpha"],
                self.unit_alpha, w["Aa"], w["Ac"], w["slot_a"], w["slot_c"], w["Qa"], w["Va"], w["Ta"], w["Qc"],
                w["Uc"], w["counts"], w["W"], w["b"], w["idx"], w["hold"])
        budget, threads = max_events(n), p.num_threads
        Qa, Va, Ta, Aa, Qc, Uc, Zc, Ac, counts = (w[k] for k in ("Qa", "Va", "Ta", "Aa", "Qc", "Uc", "Zc", "Ac",
                                                                 "counts"))
        const, inline = self.constant_mass, self.constant and self.constant_mass
        m = _rs.advance(rows, True, float(h), rk4, budget, const, inline, self.minv, self.bias, *args)
        while m:
            na, nc = int(counts[0]), int(counts[1])
            # the late rounds serve a few runs: more threads there would only start and wait (same numbers)
            if na:
                pin.abaInParallel(threads if na >= _ROWS_PER_THREAD * threads else 1, self.pool, Qa[:na].T,
                                  Va[:na].T, Ta[:na].T, Aa[:na].T)
            if nc:
                pin.abaInParallel(threads if nc >= _ROWS_PER_THREAD * threads else 1, self.pool0, Qc[:nc].T,
                                  Zc[:nc].T, Uc[:nc].T, Ac[:nc].T)
            m = _rs.advance(rows[:m], False, float(h), rk4, budget, const, inline, self.minv, self.bias, *args)
        q, v, stuck, direction = _rs.step_end(X, active, q, v, stuck, direction)
        return q, v, z, stuck, direction

    def segments(self, R, q, v, stuck, direction, tau, h, step_fn, q1, v1, a0, a1):
        """Plant._tustin_step for the runs ``R`` whose first segment (from q, v, stuck, direction at
        rows R, resolved, to q1, v1; a0, a1 the integrator's first and last accelerations) has a sliding joint crossing zero: the crossings located by the
        shared kernels, all runs in lockstep with their own trial lengths. Returns the end
        (q, v, stuck, direction) of those runs, each (len(R), n)."""
        m, budget = R.size, max_events(self.n)
        qS, vS, stS, dirS = q.copy(), v.copy(), stuck.copy(), direction.copy()  # segment starts at rows R
        E = np.zeros((m, N_EVENT))
        rem, t, events = np.array(np.broadcast_to(np.asarray(h, dtype=float), (m,))), np.empty(m), np.zeros(m, np.int64)
        out = [np.empty((m, self.n)) for _ in range(2)] + [np.empty((m, self.n), bool), np.empty((m, self.n))]

        def finish(i, qe, ve):  # the step-end rule on the segment end of run R[i]
            r = R[i]
            crossed = ~stS[r] & (dirS[r] * ve <= 0.0)
            out[0][i], out[1][i] = qe, np.where(crossed, 0.0, ve)
            out[2][i], out[3][i] = stS[r] | crossed, np.where(crossed, 0.0, dirS[r])

        def start(ii, qe, ve, a0e, ae):  # a whole segment of runs R[ii] ended at qe, ve: a search, or the end
            for k, i in enumerate(ii):
                r = R[i]
                t[i] = crossing_start(vS[r], ve[k], a0e[k], ae[k], dirS[r], stS[r], rem[i], E[i]) \
                    if events[i] < budget else -1.0
                if t[i] < 0.0:
                    finish(i, qe[k], ve[k])

        start(np.arange(m), q1, v1, a0, a1)
        # One integration a round for every run that needs one: a trial of its crossing search (t > 0),
        # or the rest of its step from a crossing it has just left (``rest``), each with its own length.
        # Each run's arithmetic is row by row, so grouping the two kinds changes no number; it saves the
        # separate call of the rests (a few rows each: the per-call cost, not the rows, dominates). XY
        # table, 50 plants x 3 s, RK4: 21 781 -> 16 986 integrations, about 1.2x less CPU time.
        rest = np.zeros(m, bool)
        while True:
            i = np.flatnonzero((t > 0.0) | rest)
            if i.size == 0:
                break
            rr = R[i]
            is_rest = rest[i]
            s = np.where(is_rest, rem[i], t[i])
            qx, vx, _, a0x, ax = self.integrate(rr, rr, qS, vS, None, stS, dirS, tau, s[:, None], step_fn)
            vx = np.where(stS[rr], 0.0, vx)
            if is_rest.any():  # a whole segment from a crossing: a new search, or the end of the step
                kr = np.flatnonzero(is_rest)
                rest[i[kr]] = False
                start(i[kr], qx[kr], vx[kr], a0x[kr], ax[kr])
            hit = []
            for k in np.flatnonzero(~is_rest):
                ii, r = i[k], rr[k]
                t[ii] = crossing_accept(vS[r], vx[k], ax[k], dirS[r], stS[r], s[k], E[ii])
                if t[ii] == 0.0:  # the crossing: as Plant (kernels' shift_to_crossing and commit_event)
                    d = E[ii, E_DELTA]
                    if d != 0.0:
                        qx[k], vx[k], s[k] = qx[k] + d * vx[k], vx[k] + d * ax[k], s[k] + d
                    crossed = ~stS[r] & (dirS[r] * vx[k] <= 0.0)
                    crossed[int(E[ii, E_JOINT])] = True
                    qS[r], vS[r] = qx[k], np.where(crossed, 0.0, vx[k])
                    stS[r] |= crossed
                    dirS[r] = np.where(crossed, 0.0, dirS[r])
                    rem[ii] -= s[k]
                    events[ii] += 1
                    t[ii] = -1.0
                    hit.append(ii)
            if not hit:
                continue
            hit = np.array(hit)
            rr = R[hit]
            self.resolve(rr, qS, vS, stS, dirS, tau)  # at the crossing: reverse or stay
            held = stS[rr].all(axis=1)
            for ii in hit[held]:
                r = R[ii]
                out[0][ii], out[1][ii], out[2][ii], out[3][ii] = qS[r], vS[r], stS[r], dirS[r]
            rest[hit[~held]] = True  # the rest of the step, in the next round
        return out

    def integrate(self, rows, sel, q, v, z, stuck, direction, tau, h, step_fn, cols0=None, cols_rows=None):
        """One integrator step of length ``h`` (s, scalar or (R, 1)) of the runs ``rows`` (``sel``: the
        same as an index, or slice(None) for all) with their modes held; ``cols0``: M⁻¹ columns at q of
        the stuck joints of the runs ``cols_rows`` (from the resolution). Returns (q, v, z, a0, a1), (R, n),
        with a0, a1 the integrator's first and last accelerations (for the crossing search)."""
        p = self.p
        fast = self.pool is not None and p.stick_solver == "batched"
        qR, vR, tauR = q[sel], v[sel], tau[sel]
        alphaR = None if self.unit_alpha else self.alpha[sel][:, None]
        zR = None if z is None else z[sel]
        if p.friction == "tustin":
            stR, dirR = stuck[sel], direction[sel]
            stuck_local = np.flatnonzero(stR.any(axis=1))
            moving = (~stR).astype(float)
            st_rows = rows[stuck_local]
            if fast:
                st_mask = stR[stuck_local]
                first = {"q": qR, "cols": None}
                if stuck_local.size and cols0 is not None:
                    # stage 1 is at the step start: reuse the resolve's columns (the stuck set only shrank)
                    pos = np.searchsorted(cols_rows, st_rows)
                    first["cols"] = cols0[pos] * st_mask[:, None, :]
            else:
                st_info = [(np.flatnonzero(stR[i]), np.flatnonzero(~stR[i])) for i in stuck_local]

            # the runs' friction parameters, gathered once for the integrator's stages
            fc, span, fv, vs = p.coulomb[sel], p.static[sel] - p.coulomb[sel], p.viscous[sel], p.stribeck_velocity[sel]

            def deriv(qq, vv, zz):
                if stuck_local.size:
                    vv = vv * moving
                net = tauR - _nl.tustin(vv, dirR, fc, span, fv, vs)
                a = self.aba(rows, qq, vv, net if alphaR is None else net / alphaR)
                if not stuck_local.size:
                    return a, None
                if fast:
                    qs = qq[stuck_local]
                    cols = first["cols"] if qq is first["q"] and first["cols"] is not None \
                        else self.minv_columns(qs, st_mask)
                    a0 = a[stuck_local]
                    hold = self.holding(cols, st_mask, a0)
                    a_s = a0 - np.einsum("rij,rj->ri", cols, hold)
                    a[stuck_local] = np.where(st_mask, 0.0, a_s)
                    return a, None
                for i, r, (s_idx, f_idx) in zip(stuck_local, st_rows, st_info):
                    t_i = net[i] if alphaR is None else net[i] / alphaR[i, 0]
                    a[i], _ = self.constrained(r, qq[i], vv[i], t_i, f_idx, s_idx)
                return a, None
        elif p.friction == "lugre":
            def deriv(qq, vv, zz):
                zd = self._z_dot(sel, zz, vv)
                f = p.stiffness[sel] * zz + p.damping[sel] * zd + p.viscous[sel] * vv
                net = tauR - f
                return self.aba(rows, qq, vv, net if alphaR is None else net / alphaR), zd
        else:
            def deriv(qq, vv, zz):
                return self.aba(rows, qq, vv, tauR if alphaR is None else tauR / alphaR), None
        recorded, last = recording(deriv)
        return (*step_fn(qR, vR, zR, h, recorded), *last)

    def _z_dot(self, sel, z, v):
        """LuGre's ż of the runs ``sel`` (:func:`~adaptive_rb.plant.nonlinearities.lugre_z_dot`), (R, n)."""
        p = self.p
        return _nl.lugre_z_dot(z, v, p.coulomb[sel], p.static[sel] - p.coulomb[sel], p.stiffness[sel],
                               p.stribeck_velocity[sel])
