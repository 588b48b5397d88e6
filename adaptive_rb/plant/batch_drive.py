"""The drive effects and hard stops of a batch: input delay, current loop, two-mass transmission, stops.

Run k of a batch with a drive is :class:`~adaptive_rb.plant.transmission.Drive` on ``plant.plant(k)``, with
the same laws (:func:`~adaptive_rb.plant.transmission.delay_pieces`, :func:`~adaptive_rb.plant.transmission.lag_mean`,
:func:`~adaptive_rb.plant.transmission.lag_end`, and the compiled two-mass segment
:func:`~adaptive_rb.plant.transmission.two_mass_rows` that Drive calls on its one row) evaluated on ``(B, n)``
arrays:

* the delay line is one ring buffer of the held commands for every run, ``(depth, B, n)``; each plant
  step is split at every run's own switching times, the pieces of all runs taken in lockstep, each
  run with its own piece lengths (a run without a piece at that rank sits it out);
* without a transmission, each piece applies the current loop's exact mean through the rigid batch
  step (:class:`~adaptive_rb.plant.batch_dynamics.BatchDynamics`, stick–slip included), as Drive does
  through its rigid Plant;
* with a transmission, the load and motor of every such run are integrated together, the load's ABA
  by ``abaInParallel`` on the robot without its armature (or one ``pin.aba`` per run on per-run
  models), J_m and the resonance check from each run's own Drive. A batch whose every run has a
  transmission and none a delay (the margins' resonance batch) takes each plant step in one call of the
  kernels on all rows (a row that has stopped keeps its state there): 5 compiled calls and 4 ABA calls
  a step for RK4, whatever B.

Hard stops (``Plant.joint_limits == "stop"``, friction None, no drive) are stepped run by run by the
run's own :meth:`~adaptive_rb.plant.Plant.step` (the impact law :func:`~adaptive_rb.plant.stop_impulse`
and its contact search): exact, not vectorised.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .rigid import PlantState
from .transmission import (N_TM_WORK, delay_pieces, lag_end, lag_mean, two_mass_parameters, two_mass_rows,
                            two_mass_stages)

__all__ = ["BatchDrive", "BatchStops"]


class BatchDrive:
    """The drive state and step of the runs of a :class:`~adaptive_rb.batch.BatchPlant` that have one.

    Parameters
    ----------
    plant : BatchPlant
    q0, v0 : ndarray, shape (B, n)
        The initial load state.
    control_dt : float
        T, s (a delay's control period must equal it).
    h : float
        The plant step, s (the transmission's resonance and the current loop checked against it).
    """

    def __init__(self, plant, q0: np.ndarray, v0: np.ndarray, control_dt: float, h: float):
        B, n = plant.batch, plant.n_joints
        self.p, self.B, self.n = plant, B, n
        self.has = plant.has_drive.copy()  # (B,) runs with a drive
        dl, cl, tr = plant.delay, plant.current_loop, plant.transmission
        self.T = float(control_dt)
        if dl is not None:
            bad = self.has & (np.abs(dl["control_period"] - control_dt) > 1e-9 * control_dt)
            if bad.any():
                r = int(np.flatnonzero(bad)[0])
                raise ValueError(f"simulate_batch: run {r}: InputDelay.control_period = {dl['control_period'][r]:g} s, "
                                 f"but the loop's control period is {control_dt:g} s; build the delay with the "
                                 f"loop's control_dt")
            ratio = dl["time"] / control_dt
            whole = np.floor(ratio + 1e-9)  # as InputDelay
            self.periods = whole.astype(int)
            self.switch = np.where(ratio - whole < 1e-9, 0.0, ratio - whole) * control_dt
        else:
            self.periods, self.switch = np.zeros((B, n), int), np.zeros((B, n))
        self.omega = np.full((B, n), np.inf) if cl is None else 2.0 * np.pi * cl["bandwidth"]
        self.depth = int(self.periods.max()) + 2
        self.history = np.zeros((self.depth, B, n))
        self.head = 0
        self.applied = np.zeros((B, n))
        self.elapsed = 0.0
        self.torque = np.zeros((B, n))
        self.rows, self.cols = np.arange(B)[:, None], np.arange(n)[None, :]
        # the two-mass runs: their initial motor state, J_m and step checks from each run's own Drive
        self.two_mass = np.zeros(B, bool) if tr is None else tr["present"].copy()
        self.q_motor, self.v_motor = q0.copy(), v0.copy()
        self.stuck0 = None
        self._tm_cache = None
        self._h_rows = None
        self.every_two_mass = bool(self.two_mass.all())
        self.all_rows = np.arange(B)
        self.alpha = None if np.all(plant.inertia_scale == 1.0) else plant.inertia_scale[:, None]
        tm = np.flatnonzero(self.two_mass)
        if tm.size:
            self.motor_inertia = np.ones((B, n))
            self.stuck0 = np.zeros((B, n), bool)
            for r in tm:
                drive = plant.plant(r).drive
                s = drive.initial_state(q0[r], v0[r])
                drive._check_step(h)
                self.q_motor[r], self.v_motor[r], self.stuck0[r] = s.q_motor, s.v_motor, s.stuck
                self.motor_inertia[r] = drive.motor_inertia
            self.stiffness, self.damping = tr["stiffness"], tr["damping"]
            self.half = 0.5 * tr["backlash"]
            self.motor_encoder = self.two_mass & (tr["encoder"] == "motor")
            fr = None
            if plant.friction == "tustin":
                fr = (plant.coulomb, plant.static, plant.static - plant.coulomb, plant.viscous,
                      plant.stribeck_velocity)
            # the two-mass kernels' parameters of every run, once (rows without a transmission unused)
            self.tm_params = two_mass_parameters(self.stiffness, self.damping, self.half, self.motor_inertia,
                                                 self.omega, fr)
            free = plant.robot.model.copy()
            free.armature = np.zeros(free.nv)  # the rotor inertia is on the motor side
            self.load_model = free
            if plant.models is None:
                self.load_pool = pin.ModelPool(free, plant.num_threads)
                self.load_models = None
            else:
                self.load_pool = None
                self.load_models = []
                for m in plant.models:
                    m0 = m.copy()
                    m0.armature = np.zeros(m0.nv)
                    self.load_models.append((m0, m0.createData()))
        else:
            self.motor_encoder = np.zeros(B, bool)
        for r in np.flatnonzero(self.has & ~self.two_mass):  # the current loop's step check, as Drive
            plant.plant(r).drive._check_step(h)

    # ------------------------------------------------------------ commands and sensing
    def command(self, applied: np.ndarray) -> None:
        """Record D(sat(u_k)) of every run, the commands of the control period that starts now."""
        self.head = (self.head - 1) % self.depth
        self.history[self.head] = applied
        self.applied = applied
        self.elapsed = 0.0

    def sensed(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) the encoders read: the motor's on the runs with a motor-side encoder, else the load's."""
        if not self.motor_encoder.any():
            return q, v
        m = self.motor_encoder[:, None]
        return np.where(m, self.q_motor, q), np.where(m, self.v_motor, v)

    def initial_stuck(self, stuck: np.ndarray) -> np.ndarray:
        """The stick state at the start: the motors' on the two-mass runs (Drive.initial_state)."""
        if self.stuck0 is None:
            return stuck
        return np.where(self.two_mass[:, None], self.stuck0, stuck)

    # ------------------------------------------------------------ step
    def _load_aba(self, rows: np.ndarray, alpha):
        """``aba(q, v, tau) -> q̈`` of the load on ``rows`` (C-contiguous (R, n) inputs), into one buffer it
        reuses: the two-mass kernels read each result before the next call."""
        a = np.empty((rows.size, self.n))
        threads, pool = self.p.num_threads, self.load_pool

        def aba(q, v, tau):
            tau = tau if alpha is None else tau / alpha
            if pool is not None:
                pin.abaInParallel(threads, pool, q.T, v.T, tau.T, a.T)
                return a
            for i, r in enumerate(rows):
                m, d = self.load_models[r]
                a[i] = pin.aba(m, d, q[i], v[i], tau[i])
            return a
        return aba

    def _two_mass(self, r: np.ndarray, alpha):
        """(aba, workspace) of the two-mass rows ``r``, kept while the same rows step."""
        key = r.tobytes()
        if self._tm_cache is None or self._tm_cache[0] != key:
            self._tm_cache = (key, self._load_aba(r, None if alpha is None else alpha[r]),
                              np.empty((N_TM_WORK, r.size, self.n)))
        return self._tm_cache[1:]

    def step(self, dyn, q, v, z, stuck, direction, net, h: float, integrator: str, active: np.ndarray):
        """Advance every active run by ``h`` under ``net`` = D(u_k) − F_d (Drive.step on each run with a drive;
        the others take the rigid batch step as they would without). Returns (q, v, z, stuck, direction)."""
        p = self.p
        rigid = active & ~self.has  # the runs without a drive: the whole step with the first pieces
        drive = active & self.has
        if not drive.any():
            self.elapsed += h
            return dyn.step(q, v, z, stuck, direction, net, h, integrator, rigid)
        disturbance = self.applied - net
        if self.every_two_mass and p.delay is None:  # the margins' resonance batch: one call of the kernels
            return self._two_mass_step(q, v, stuck, direction, disturbance, z, h, integrator, drive)
        if p.delay is None:  # delay_pieces without a delay: one piece, lag 0
            lengths, lags = np.full((self.B, 1), (self.elapsed + h) - self.elapsed), None
        else:
            lengths, lags = delay_pieces(self.periods, self.switch, self.elapsed, h, self.T)
        alpha = self.alpha
        for j in range(lengths.shape[1]):
            s = lengths[:, j]
            on = drive & (s > 0.0)
            if not on.any() and not (j == 0 and rigid.any()):
                continue
            cmd = self.history[self.head] if lags is None else \
                self.history[(self.head + lags[:, j]) % self.depth, self.rows, self.cols]
            lag_rows = on & ~self.two_mass
            if j == 0 and rigid.any():
                lag_rows = lag_rows | rigid
            if lag_rows.any():
                force = lag_mean(cmd, self.torque, self.omega, s[:, None]) - disturbance
                if j == 0 and rigid.any():
                    force = np.where(rigid[:, None], net, force)
                    s = np.where(rigid, h, s)
                q, v, z, stuck, direction = dyn.step(q, v, z, stuck, direction, force, s, integrator, lag_rows)
            two = on & self.two_mass
            if two.any():
                P, tustin = self.tm_params
                if self.every_two_mass:  # every row through the kernels, those outside ``two`` as they are
                    aba, work = self._two_mass(self.all_rows, alpha)
                    out = two_mass_rows(two, q, v, self.q_motor, self.v_motor, stuck, direction, self.torque, cmd,
                                        disturbance, np.ascontiguousarray(s), aba, P, tustin,
                                        two_mass_stages(integrator), work)
                    q, v, self.q_motor, self.v_motor, direction = out[0], out[1], out[2], out[3], out[5]
                    stuck = out[4] > 0.0
                else:
                    r = np.flatnonzero(two)
                    aba, work = self._two_mass(r, alpha)
                    sel = (lambda x: np.ascontiguousarray(x[r]))
                    out = two_mass_rows(
                        np.ones(r.size, bool), sel(q), sel(v), sel(self.q_motor), sel(self.v_motor), sel(stuck),
                        sel(direction), sel(self.torque), sel(cmd), sel(disturbance), sel(s), aba,
                        np.ascontiguousarray(P[:, r]), tustin, two_mass_stages(integrator), work)
                    q, v, stuck, direction = q.copy(), v.copy(), stuck.copy(), direction.copy()
                    q[r], v[r], self.q_motor[r], self.v_motor[r], stuck[r], direction[r] = out[:6]
            self.torque = np.where(on[:, None], lag_end(cmd, self.torque, self.omega, s[:, None]), self.torque)
        self.elapsed += h
        return q, v, z, stuck, direction


    def _two_mass_step(self, q, v, stuck, direction, disturbance, z, h: float, integrator: str, on: np.ndarray):
        """The step of a batch whose every run has a transmission and none a delay: one piece (delay_pieces'
        length, (t0 + h) − t0), every row through the kernels (those not ``on`` as they are)."""
        s = (self.elapsed + h) - self.elapsed
        if self._h_rows is None or self._h_rows[0] != s:
            self._h_rows = np.full(self.B, s)
        cmd = self.history[self.head]
        P, tustin = self.tm_params
        aba, work = self._two_mass(self.all_rows, self.alpha)
        out = two_mass_rows(on, q, v, self.q_motor, self.v_motor, stuck, direction, self.torque, cmd, disturbance,
                            self._h_rows, aba, P, tustin, two_mass_stages(integrator), work)
        torque = lag_end(cmd, self.torque, self.omega, s)
        self.torque = torque if on.all() else np.where(on[:, None], torque, self.torque)
        self.q_motor, self.v_motor = out[2], out[3]
        self.elapsed += h
        return out[0], out[1], z, out[4] > 0.0, out[5]


class BatchStops:
    """The runs with hard stops, each stepped by its own Plant (friction None and no drive there)."""

    def __init__(self, plant, q0: np.ndarray, v0: np.ndarray):
        self.rows = np.flatnonzero(plant.stops)
        self.plants = {int(r): plant.plant(r) for r in self.rows}
        self.held = {int(r): self.plants[int(r)].initial_state(q0[r], v0[r]).stuck for r in self.rows}

    def step(self, q, v, active, net, h: float, integrator: str):
        """Advance the active stop runs by ``h`` (in place on copies); returns (q, v)."""
        q, v = q.copy(), v.copy()
        for r in self.rows:
            r = int(r)
            if not active[r]:
                continue
            state = PlantState(q[r], v[r], None, self.held[r], np.sign(v[r]))
            state, _ = self.plants[r].step(state, net[r], h, integrator)
            q[r], v[r], self.held[r] = state.q, state.v, state.stuck
        return q, v
