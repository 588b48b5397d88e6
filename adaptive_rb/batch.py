"""Batched simulation: B plants in lockstep, one vectorised controller, batched rigid-body dynamics.

Every run k of a batch is the closed loop of :func:`~adaptive_rb.simulate.simulate`
on its own plant: same sensing, zero-order hold, actuation D(sat(u)), the same
Karnopp-like stick–slip algorithm of :class:`~adaptive_rb.plant.Plant` and the same
divergence test, with the arithmetic done on ``(B, n)`` arrays.

Which perturbations keep the fast path
--------------------------------------
The rigid-body step goes through Pinocchio's ``ModelPool`` and ``abaInParallel``,
which share **one** model. Per-run parameters that stay on that path:

* friction (Tustin F_c, F_s, F_v, v_s or LuGre σ_0, σ_1, σ_2), deadzone widths and
  slopes, saturation limits, disturbance components, sensor resolution, noise
  levels and noise seeds: all act on τ or on the measurement, outside the model;
* a uniform inertia scale α per run: with every link mass and inertia **and** the
  armature multiplied by α, M → αM, C → αC, G → αG (gravity scales with the
  masses), so q̈ = ABA_nominal(q, q̇, τ_net/α), where τ_net = D(sat(u)) − F_d − F_f
  (friction and deadzone act in τ_net, before the division). Holding forces of
  stuck joints are computed on the nominal model with τ_net/α and multiplied by α.

Any other model change (a payload on the last link, one link heavier than the
others) needs a model per run: pass ``models=[...]``; ABA then runs one
``pin.aba`` per run (the slower path, a Python loop), still vectorised elsewhere.

Round-off
---------
``abaInParallel`` evaluates ABA in Pinocchio's WORLD convention while ``pin.aba``
(used by :class:`~adaptive_rb.plant.Plant`) defaults to LOCAL; both are exact
algorithms, so the two differ by round-off (≈1e-15 relative per call). The
per-run-model path and the stuck-joint solves use the very calls of ``Plant``
and agree with it bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from ._kernels import E_DELTA, E_JOINT, N_EVENT, crossing_accept, crossing_start, max_events, tustin_sliding
from ._validate import positive_scalar
from .integrators import INTEGRATORS
from .model import Robot
from .nonlinearities import (Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction)
from .plant import Plant, breakaway_joint, constrained_acceleration
from .simulate import divergence_bounds, step_settings

__all__ = ["BatchPlant", "BatchResult", "simulate_batch", "scaled_robot", "default_threads"]


def _rows(name: str, value, batch: int, n: int) -> np.ndarray:
    """Broadcast a scalar, ``(n,)`` or ``(B, n)`` to a C-contiguous float ``(B, n)`` array."""
    arr = np.asarray(value, dtype=float)
    try:
        arr = np.broadcast_to(arr, (batch, n))
    except ValueError:
        raise ValueError(f"BatchPlant.{name} must be a scalar, shape ({n},) or ({batch}, {n}); "
                         f"got shape {arr.shape}") from None
    out = np.ascontiguousarray(arr, dtype=float).copy()
    if not np.all(np.isfinite(out)) and name not in ("saturation", "disturbance.step_time"):
        raise ValueError(f"BatchPlant.{name} must be finite")
    return out


def default_threads(batch: int) -> int:
    """Threads for ``abaInParallel``: the idle cores, one per 500 runs, at least 1.

    OpenMP threads that share a core with another busy process spin and slow the
    step down several-fold, so cores already loaded (1-minute load average) are
    not counted. Results do not depend on the thread count.
    """
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        idle = cores - int(round(os.getloadavg()[0]))
    except (OSError, AttributeError):
        idle = cores
    return max(1, min(idle, cores, 1 + batch // 500))


def scaled_robot(robot: Robot, alpha: float) -> Robot:
    """A copy of ``robot`` with every link inertia (mass, first and second moments) and the armature × α.

    Its dynamics are M → αM, C → αC, G → αG: the reference for the fast path's
    q̈ = ABA(q, q̇, τ/α) on the nominal model.
    """
    alpha = positive_scalar("scaled_robot.alpha", alpha)
    model = robot.model.copy()
    for i in range(1, model.njoints):
        I = model.inertias[i]
        model.inertias[i] = pin.Inertia(alpha * I.mass, I.lever.copy(), alpha * I.inertia)
    model.armature = alpha * np.array(model.armature)
    out = Robot(model, robot.name, robot.visual_model, source=robot.source)
    out.limits = robot.limits
    return out


class BatchPlant:
    """B plants of one robot, each with its own nonlinearity parameters (arrays ``(B, n)``).

    Parameters
    ----------
    robot : Robot
        The nominal robot (its model is shared by the ModelPool; its limits give
        the divergence bounds).
    batch : int
        B.
    friction : {"tustin", "lugre", None}
        Friction model shared by the batch (parameters differ per run).
    coulomb, static, viscous, stribeck_velocity : array_like, (B, n), (n,) or scalar
        Tustin (or LuGre) parameters, as in :class:`~adaptive_rb.nonlinearities.TustinFriction`.
    stiffness, damping : array_like
        LuGre σ_0, σ_1.
    deadzone : dict, optional
        ``right``, ``left``, ``slope_right``, ``slope_left`` (each broadcast to (B, n)).
    saturation : array_like, optional
        |u| ≤ limit, (B, n) (``inf`` for none).
    disturbance : dict, optional
        ``constant``, ``amplitude``, ``frequency``, ``phase``, ``step``, ``step_time``.
    sensor : dict, optional
        ``resolution``, ``position_noise``, ``velocity_noise`` (per run), ``velocity``
        ("true" or "difference") and ``velocity_cutoff`` (shared), ``seed`` (int per run, shape (B,)).
    inertia_scale : array_like, shape (B,), optional
        α > 0 per run (fast path; see the module notes).
    models : sequence of pinocchio.Model, optional
        One model per run (slower path), e.g. with a payload; ``inertia_scale`` still applies.
    num_threads : int, optional
        Threads of ``abaInParallel`` (default :func:`default_threads`).
    stick_solver : {"batched", "exact"}
        How stuck joints are held on the ModelPool path. "batched": the columns of
        M⁻¹ for the stuck joints come from extra ``abaInParallel`` calls at v = 0
        without gravity, and the holding forces from W f_S = q̈⁰_S with W = (M⁻¹)_SS,
        all runs at once; "exact": Plant's own arithmetic (crba, nonLinearEffects,
        a solve on M_FF) run by run, which agrees with Plant bit for bit on those
        steps but costs a Python loop per stuck run. Both are exact algorithms.
    """

    def __init__(self, robot: Robot, batch: int, *, friction: str | None = None, coulomb=0.0, static=0.0,
                 viscous=0.0, stribeck_velocity=1.0, stiffness=1e4, damping=0.0,
                 deadzone: dict | None = None, saturation=None, disturbance: dict | None = None,
                 sensor: dict | None = None, inertia_scale=None, models: Sequence[pin.Model] | None = None,
                 num_threads: int | None = None, stick_solver: str = "batched"):
        if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
            raise ValueError(f"BatchPlant.batch must be an integer >= 1; got {batch!r}")
        B, n = self.batch, self.n_joints = int(batch), robot.nv
        self.robot = robot
        if friction not in ("tustin", "lugre", None):
            raise ValueError(f"BatchPlant.friction must be 'tustin', 'lugre' or None; got {friction!r}")
        self.friction = friction
        self.coulomb = _rows("coulomb", coulomb, B, n)
        self.static = _rows("static", static, B, n)
        self.viscous = _rows("viscous", viscous, B, n)
        self.stribeck_velocity = _rows("stribeck_velocity", stribeck_velocity, B, n)
        self.stiffness = _rows("stiffness", stiffness, B, n)
        self.damping = _rows("damping", damping, B, n)
        if friction is not None:
            if np.any(self.coulomb < 0) or np.any(self.viscous < 0) or np.any(self.stribeck_velocity <= 0):
                raise ValueError("BatchPlant friction must have coulomb >= 0, viscous >= 0, stribeck_velocity > 0")
            if np.any(self.static < self.coulomb):
                bad = np.argwhere(self.static < self.coulomb)[0]
                raise ValueError(f"BatchPlant.static must be >= coulomb; got static {self.static[tuple(bad)]} < "
                                 f"coulomb {self.coulomb[tuple(bad)]} at run {bad[0]}, joint {bad[1]}")
        self.deadzone = None
        if deadzone is not None:
            dz = {"right": 0.0, "left": 0.0, "slope_right": 1.0, "slope_left": 1.0, **deadzone}
            self.deadzone = {k: _rows(f"deadzone.{k}", dz[k], B, n) for k in
                             ("right", "left", "slope_right", "slope_left")}
            if np.any(self.deadzone["right"] < 0) or np.any(self.deadzone["left"] > 0):
                raise ValueError("BatchPlant.deadzone must have right >= 0 >= left")
        self.saturation = None if saturation is None else _rows("saturation", saturation, B, n)
        dist = {"constant": 0.0, "amplitude": 0.0, "frequency": 0.0, "phase": 0.0, "step": 0.0,
                "step_time": np.inf, **(disturbance or {})}
        self.disturbance = {k: _rows(f"disturbance.{k}", dist[k], B, n) for k in
                            ("constant", "amplitude", "frequency", "phase", "step", "step_time")}
        self.disturbance_is_zero = not (np.any(self.disturbance["constant"]) or np.any(self.disturbance["amplitude"])
                                        or np.any(self.disturbance["step"]))
        sen = {"resolution": 0.0, "position_noise": 0.0, "velocity_noise": 0.0, "velocity": "true",
               "velocity_cutoff": float("inf"), "seed": 0, **(sensor or {})}
        if sen["velocity"] not in ("true", "difference"):
            raise ValueError(f"BatchPlant.sensor velocity must be 'true' or 'difference'; got {sen['velocity']!r}")
        self.sensor = {k: _rows(f"sensor.{k}", sen[k], B, n) for k in
                       ("resolution", "position_noise", "velocity_noise")}
        self.sensor["velocity"] = sen["velocity"]
        self.sensor["velocity_cutoff"] = float(sen["velocity_cutoff"])
        self.sensor["seed"] = np.broadcast_to(np.asarray(sen["seed"], dtype=np.int64), (B,)).copy()
        alpha = np.ones(B) if inertia_scale is None else np.broadcast_to(
            np.asarray(inertia_scale, dtype=float), (B,)).copy()
        if not np.all(np.isfinite(alpha) & (alpha > 0)):
            raise ValueError(f"BatchPlant.inertia_scale must be > 0; got {alpha}")
        self.inertia_scale = alpha
        self.models = None
        if models is not None:
            models = list(models)
            if len(models) != B:
                raise ValueError(f"BatchPlant.models must hold {B} models (one per run); got {len(models)}")
            for k, m in enumerate(models):
                if m.nv != n:
                    raise ValueError(f"BatchPlant.models[{k}] has nv = {m.nv}; the robot has {n}")
            self.models = models
        if num_threads is None:
            num_threads = default_threads(B)
        if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)) or num_threads < 1:
            raise ValueError(f"BatchPlant.num_threads must be an integer >= 1; got {num_threads!r}")
        self.num_threads = int(num_threads)
        if stick_solver not in ("batched", "exact"):
            raise ValueError(f"BatchPlant.stick_solver must be 'batched' or 'exact'; got {stick_solver!r}")
        self.stick_solver = stick_solver

    # ------------------------------------------------------------ builders
    @classmethod
    def from_plants(cls, plants: Sequence[Plant], inertia_scale=None, num_threads: int | None = None,
                    stick_solver: str = "batched") -> "BatchPlant":
        """Stack single plants (same robot structure). Plants sharing the first plant's model keep the fast
        path; otherwise each run gets its own model."""
        plants = list(plants)
        if not plants:
            raise ValueError("BatchPlant.from_plants needs at least one plant")
        p0 = plants[0]
        B = len(plants)
        kinds = {type(p.friction) for p in plants}
        if len(kinds) > 1:
            raise ValueError(f"BatchPlant.from_plants: every plant needs the same friction model; got {kinds}")
        vel = {p.sensor.velocity for p in plants}
        cut = {float(p.sensor.velocity_cutoff) for p in plants}
        if len(vel) > 1 or len(cut) > 1:
            raise ValueError("BatchPlant.from_plants: every plant needs the same sensor velocity mode and cutoff")
        if any(p.joint_limits != "none" for p in plants):
            raise ValueError("BatchPlant.from_plants: Plant.joint_limits='stop' is not supported in a batch")
        if any(getattr(p, "unmodelled", False) for p in plants):
            raise ValueError("BatchPlant.from_plants: Plant.delay, current_loop and transmission are not supported "
                             "in a batch; simulate such plants one by one (adaptive_rb.simulate)")
        if any(p.disturbance.function is not None for p in plants):
            raise ValueError("BatchPlant.from_plants: Disturbance.function is not supported in a batch")
        kind = {TustinFriction: "tustin", LuGreFriction: "lugre", type(None): None}[kinds.pop()]
        stack = lambda get: np.array([get(p) for p in plants], dtype=float)  # noqa: E731
        kw: dict[str, Any] = {}
        if kind is not None:
            for k in ("coulomb", "static", "viscous", "stribeck_velocity"):
                kw[k] = stack(lambda p: getattr(p.friction, k))
            if kind == "lugre":
                kw["stiffness"] = stack(lambda p: p.friction.stiffness)
                kw["damping"] = stack(lambda p: p.friction.damping)
        if any(p.deadzone is not None for p in plants):
            kw["deadzone"] = {k: stack(lambda p: getattr(p.deadzone, k) if p.deadzone is not None
                                       else (1.0 if k.startswith("slope") else 0.0))
                              for k in ("right", "left", "slope_right", "slope_left")}
        if any(p.saturation is not None for p in plants):
            kw["saturation"] = stack(lambda p: p.saturation.limit if p.saturation is not None else np.inf)
        kw["disturbance"] = {k: stack(lambda p: getattr(p.disturbance, k)) for k in
                             ("constant", "amplitude", "frequency", "phase", "step", "step_time")}
        kw["sensor"] = {k: stack(lambda p: getattr(p.sensor, k)) for k in
                        ("resolution", "position_noise", "velocity_noise")}
        kw["sensor"].update(velocity=vel.pop(), velocity_cutoff=cut.pop(),
                            seed=np.array([p.sensor.seed for p in plants], dtype=np.int64))
        models = None
        if any(p.robot.model is not p0.robot.model for p in plants):
            models = [p.robot.model for p in plants]
        return cls(p0.robot, B, friction=kind, inertia_scale=inertia_scale, models=models,
                   num_threads=num_threads, stick_solver=stick_solver, **kw)

    def plant(self, k: int) -> Plant:
        """The single :class:`Plant` of run ``k`` (α applied by :func:`scaled_robot`, or run k's own model)."""
        k = int(k)
        n = self.n_joints
        robot = self.robot
        if self.models is not None:
            robot = Robot(self.models[k].copy(), self.robot.name, source=self.robot.source)
            robot.limits = self.robot.limits
        if self.inertia_scale[k] != 1.0:
            robot = scaled_robot(robot, self.inertia_scale[k])
        friction = None
        if self.friction == "tustin":
            friction = TustinFriction(self.coulomb[k], self.static[k], self.viscous[k], self.stribeck_velocity[k], n)
        elif self.friction == "lugre":
            friction = LuGreFriction(self.coulomb[k], self.static[k], self.stribeck_velocity[k], self.stiffness[k],
                                     self.damping[k], self.viscous[k], n)
        dz = None if self.deadzone is None else Deadzone(
            self.deadzone["right"][k], self.deadzone["left"][k], n, self.deadzone["slope_right"][k],
            self.deadzone["slope_left"][k])
        sat = None if self.saturation is None else Saturation(self.saturation[k], n)
        s = self.sensor
        sensor = Sensor(n, s["resolution"][k], s["position_noise"][k], s["velocity_noise"][k], s["velocity"],
                        s["velocity_cutoff"], int(s["seed"][k]))
        dist = Disturbance(n, **{key: val[k] for key, val in self.disturbance.items()})
        return Plant(robot, friction=friction, deadzone=dz, saturation=sat, sensor=sensor, disturbance=dist)

    def take(self, index) -> "BatchPlant":
        """The sub-batch of runs ``index`` (an integer array or slice)."""
        idx = np.arange(self.batch)[index]
        sub = object.__new__(BatchPlant)
        sub.__dict__.update(self.__dict__)
        sub.batch = int(idx.size)
        for name in ("coulomb", "static", "viscous", "stribeck_velocity", "stiffness", "damping", "inertia_scale"):
            setattr(sub, name, getattr(self, name)[idx].copy())
        sub.deadzone = None if self.deadzone is None else {k: v[idx].copy() for k, v in self.deadzone.items()}
        sub.saturation = None if self.saturation is None else self.saturation[idx].copy()
        sub.disturbance = {k: v[idx].copy() for k, v in self.disturbance.items()}
        sub.sensor = {k: (v[idx].copy() if isinstance(v, np.ndarray) else v) for k, v in self.sensor.items()}
        sub.models = None if self.models is None else [self.models[i] for i in idx]
        return sub

    def __repr__(self) -> str:
        path = "per-run models" if self.models is not None else "ModelPool"
        return f"BatchPlant({self.robot.name!r}, batch={self.batch}, friction={self.friction}, {path})"

    # ------------------------------------------------------------- actuator
    def actuate(self, u: np.ndarray) -> np.ndarray:
        """D(sat(u)) per run, shape (B, n)."""
        if self.saturation is not None:
            lim = self.saturation
            u = np.clip(u, -lim, lim)
        dz = self.deadzone
        if dz is not None:
            u = np.where(u >= dz["right"], dz["slope_right"] * (u - dz["right"]),
                         np.where(u <= dz["left"], dz["slope_left"] * (u - dz["left"]), 0.0))
        return u

    def disturbance_at(self, t: float) -> np.ndarray:
        """F_d(t) per run, shape (B, n)."""
        d = self.disturbance
        return d["constant"] + d["amplitude"] * np.sin(d["frequency"] * t + d["phase"]) \
            + np.where(t >= d["step_time"], d["step"], 0.0)


@dataclass
class BatchResult:
    """Figures of merit of every run of a batch (computed online, no full log unless ``record``).

    Attributes
    ----------
    rms_error, max_error : ndarray, shape (B, n)
        Over t ≥ transient, from the true position (as :mod:`adaptive_rb.metrics`); NaN when no sample.
    control_effort : ndarray, shape (B, n)
        RMS of u over t ≥ transient.
    funnel_violations : ndarray of int, shape (B, n)
        Control steps outside the funnel over t ≥ transient.
    diverged : ndarray of bool, shape (B,)
    failure_time : ndarray, shape (B,)
        s (NaN for runs that did not diverge).
    steps : ndarray of int, shape (B,)
        Control steps logged (N, or up to the divergence).
    messages : list of str
        "" or the divergence message of each run.
    trace : dict of str to ndarray (N, B, n)
        With ``record=True``: q, v, q_meas, v_meas, u, tau, q_d (shared, (N, n)).
    meta : dict
    """

    rms_error: np.ndarray
    max_error: np.ndarray
    control_effort: np.ndarray
    funnel_violations: np.ndarray
    diverged: np.ndarray
    failure_time: np.ndarray
    steps: np.ndarray
    messages: list
    trace: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def batch(self) -> int:
        return int(self.diverged.shape[0])



class _Dynamics:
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

    # per-run model and data
    def md(self, r: int):
        if self.datas is None:
            return self.model, self.data
        return self.p.models[r], self.datas[r]

    def aba(self, rows: np.ndarray, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ for runs ``rows`` (arrays (R, n)), τ already divided by α."""
        if self.pool is not None:
            a = np.empty_like(q)
            pin.abaInParallel(self.p.num_threads, self.pool, q.T, v.T, tau.T, a.T)
            return a
        a = np.empty_like(q)
        for i, r in enumerate(rows):
            m, d = self.p.models[r], self.datas[r]
            a[i] = pin.aba(m, d, q[i], v[i], tau[i])
        return a

    def sliding_friction(self, rows, v, direction):
        p = self.p
        return tustin_sliding(v, direction, p.coulomb[rows], p.static[rows] - p.coulomb[rows], p.viscous[rows],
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
        while stuck.any():
            stuck_idx = np.flatnonzero(stuck)
            free_idx = np.flatnonzero(~stuck)
            net = tau - f
            if alpha != 1.0:
                net = net / alpha
            _, hold = self.constrained(r, q, v, net, free_idx, stuck_idx)
            if alpha != 1.0:
                hold = alpha * hold
            k = breakaway_joint(hold, fs[stuck_idx])
            if k is None:
                f[stuck_idx] = hold
                break
            j = stuck_idx[k]
            stuck[j] = False
            direction[j] = np.sign(hold[k])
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
            st = stR[i]
            fs_i = fs[i]
            excess = np.abs(hold) - fs_i
            ratio = np.where(fs_i > 0, excess / np.where(fs_i > 0, fs_i, 1), np.where(excess > 0, np.inf, 0.0))
            ratio = np.where(st, ratio, -np.inf)
            k = np.argmax(ratio, axis=1)
            ar = np.arange(i.size)
            release = excess[ar, k] > 0.0
            rel = i[release]
            stR[rel, k[release]] = False
            dirR[rel, k[release]] = np.sign(hold[release, k[release]])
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
        """One plant step of every active run; returns (q, v, z, stuck, direction)."""
        p = self.p
        step_fn = INTEGRATORS[integrator]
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
        qn, vn, zn, a0, an = self.integrate(rows, sel, q, v, z, stuck, direction, tau, h, step_fn, cols0, rows_stuck)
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
                    qn, out = qn.copy(), self.segments(rows[c], q, v, stuck, direction, tau, h, step_fn, q1[c], v1[c],
                                                       a0[c], an[c])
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

    def segments(self, R, q, v, stuck, direction, tau, h, step_fn, q1, v1, a0, a1):
        """Plant._tustin_step for the runs ``R`` whose first segment (from q, v, stuck, direction at
        rows R, resolved, to q1, v1; a0, a1 the integrator's first and last accelerations) has a sliding joint crossing zero: the crossings located by the
        shared kernels, all runs in lockstep with their own trial lengths. Returns the end
        (q, v, stuck, direction) of those runs, each (len(R), n)."""
        m, budget = R.size, max_events(self.n)
        qS, vS, stS, dirS = q.copy(), v.copy(), stuck.copy(), direction.copy()  # segment starts at rows R
        E = np.zeros((m, N_EVENT))
        rem, t, events = np.full(m, float(h)), np.empty(m), np.zeros(m, np.int64)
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
        while True:
            i = np.flatnonzero(t > 0.0)
            if i.size == 0:
                break
            rr = R[i]
            s = t[i].copy()
            qx, vx, _, _, ax = self.integrate(rr, rr, qS, vS, None, stS, dirS, tau, s[:, None], step_fn)
            vx = np.where(stS[rr], 0.0, vx)
            hit = []
            for k, (ii, r) in enumerate(zip(i, rr)):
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
            cols = self.resolve(rr, qS, vS, stS, dirS, tau)  # at the crossing: reverse or stay
            held = stS[rr].all(axis=1)
            for ii in hit[held]:
                r = R[ii]
                out[0][ii], out[1][ii], out[2][ii], out[3][ii] = qS[r], vS[r], stS[r], dirS[r]
            go = hit[~held]
            if go.size:
                rg = R[go]
                if cols is not None:
                    cols = cols[~held]
                qe, ve, _, a0e, ae = self.integrate(rg, rg, qS, vS, None, stS, dirS, tau, rem[go][:, None], step_fn,
                                               cols, rg)
                start(go, qe, np.where(stS[rg], 0.0, ve), a0e, ae)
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

            def deriv(qq, vv, zz):
                if stuck_local.size:
                    vv = vv * moving
                net = tauR - self.sliding_friction(sel, vv, dirR)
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
        last = [None, None]

        def recorded(qq, vv, zz):
            a, zd = deriv(qq, vv, zz)
            if last[0] is None:
                last[0] = a
            last[1] = a
            return a, zd
        return (*step_fn(qR, vR, zR, h, recorded), *last)

    def _z_dot(self, sel, z, v):
        p = self.p
        x = v / p.stribeck_velocity[sel]
        g = p.coulomb[sel] + (p.static[sel] - p.coulomb[sel]) * np.exp(-x * x)
        return v - p.stiffness[sel] * np.abs(v) * z / g


def _noise_streams(plant: BatchPlant):
    """Per-run generators and which of (position, velocity) noise each run draws, as simulate() does."""
    s = plant.sensor
    pos = np.any(s["position_noise"] != 0, axis=1)
    vel = np.any(s["velocity_noise"] != 0, axis=1)
    rows = np.flatnonzero(pos | vel)
    gens = {int(r): np.random.default_rng(int(s["seed"][r])) for r in rows}
    return rows, pos, vel, gens


def _outside_counts(ctrls, slices, B: int, n: int) -> np.ndarray:
    """Cumulative control steps outside the funnel per run and joint (zeros without a funnel)."""
    out = np.zeros((B, n), dtype=np.int64)
    for c, sl in zip(ctrls, slices):
        state = getattr(c, "state", None)
        cnt = getattr(state, "outside_count", None)
        if cnt is not None:
            out[sl] = np.broadcast_to(cnt, (sl.stop - sl.start, n))
    return out


def simulate_batch(plant: BatchPlant, controllers, reference, duration: float, *, control_dt: float | None = None,
                   substeps: int = 1, integrator: str = "rk4", q0=None, v0=None, transient: float = 0.0,
                   groups: Sequence[int] | None = None, record: bool = False, noise_block: int = 1000) -> BatchResult:
    """Run B closed loops in lockstep; run k is :func:`~adaptive_rb.simulate.simulate` on ``plant.plant(k)``.

    Parameters
    ----------
    plant : BatchPlant
    controllers : controller or sequence of controllers
        One controller vectorised over the whole batch, or one per group of
        consecutive runs (``groups`` sizes; equal split by default), e.g. one per
        gain set of a sweep or one per law of a study. Each gets ``reset(batch=size)``.
    reference : Trajectory
        Shared by every run.
    duration : float
        s.
    control_dt : float, optional
        Defaults to the controllers' ``dt`` (all equal).
    substeps : int
    integrator : {"rk4", "euler"}
    q0, v0 : array_like, shape (n,) or (B, n), optional
        Default: on the reference at t = 0, at rest.
    transient : float
        s excluded from the figures of merit.
    groups : sequence of int, optional
        Runs per controller.
    record : bool
        Keep the full trajectories in ``trace`` (memory N·B·n per array).
    noise_block : int
        Steps of sensor noise drawn at once per noisy run (same stream as simulate's
        per-step draws).

    Returns
    -------
    BatchResult
        A run that diverges (NaN/inf, q or v far outside the limits, a non-finite
        command) is frozen and flagged with its time; the others go on.
    """
    B, n = plant.batch, plant.n_joints
    ctrls = list(controllers) if isinstance(controllers, (list, tuple)) else [controllers]
    if groups is None:
        if B % len(ctrls):
            raise ValueError(f"simulate_batch: {B} runs do not split evenly over {len(ctrls)} controllers; "
                             f"pass groups=")
        groups = [B // len(ctrls)] * len(ctrls)
    groups = [int(g) for g in groups]
    if len(groups) != len(ctrls) or sum(groups) != B or min(groups) < 1:
        raise ValueError(f"simulate_batch.groups must give one size >= 1 per controller summing to {B}; got {groups}")
    bounds = np.cumsum([0] + groups)
    slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
    duration = positive_scalar("simulate_batch.duration", duration)
    dts = {float(getattr(c, "dt", np.nan)) for c in ctrls}
    if len(dts) > 1:
        raise ValueError(f"simulate_batch: every controller must have the same dt; got {sorted(dts)}")
    control_dt, substeps = step_settings("simulate_batch", dts.pop() if dts else np.nan, control_dt, substeps,
                                         integrator)
    for c in ctrls:
        if getattr(c, "n_joints", n) != n:
            raise ValueError(f"controller has n_joints = {c.n_joints}, plant {plant.robot.name!r} has {n}")

    N = int(round(duration / control_dt))
    ref0 = reference(0.0)
    q = np.ascontiguousarray(np.broadcast_to(np.asarray(ref0.q if q0 is None else q0, dtype=float), (B, n))).copy()
    v = np.ascontiguousarray(np.broadcast_to(np.asarray(0.0 if v0 is None else v0, dtype=float), (B, n))).copy()
    stuck = (v == 0.0) if plant.friction == "tustin" else np.zeros((B, n), bool)
    direction = np.sign(v)
    z = np.zeros((B, n)) if plant.friction == "lugre" else None
    for c, sl in zip(ctrls, slices):
        c.reset(batch=sl.stop - sl.start)
    dyn = _Dynamics(plant)
    lo, hi, vmax = divergence_bounds(plant.robot)
    h = control_dt / substeps

    sen = plant.sensor
    diff_vel = sen["velocity"] == "difference"
    quantize = bool(np.any(sen["resolution"] > 0))
    res = sen["resolution"]
    res_safe = np.where(res > 0, res, 1.0)
    cutoff = sen["velocity_cutoff"]
    lp = 1.0 - np.exp(-cutoff * control_dt) if np.isfinite(cutoff) else 1.0
    noise_rows, pos_noisy, vel_noisy, gens = _noise_streams(plant)
    pos_sigma, vel_sigma = sen["position_noise"], sen["velocity_noise"]
    noise_pos = np.zeros((B, n))
    noise_vel = np.zeros((B, n))
    blocks: dict[int, np.ndarray] = {}
    ideal = not diff_vel and not quantize and noise_rows.size == 0
    q_prev = None
    v_filt = np.zeros((B, n))
    zero = np.zeros((B, n))
    no_dist = plant.disturbance_is_zero

    active = np.ones(B, bool)
    diverged = np.zeros(B, bool)
    failure_time = np.full(B, np.nan)
    messages = [""] * B
    steps = np.full(B, N, dtype=np.int64)
    sum_e2 = np.zeros((B, n))
    sum_u2 = np.zeros((B, n))
    max_e = np.zeros((B, n))
    count = np.zeros(B, dtype=np.int64)
    outside = np.zeros((B, n), dtype=np.int64)
    trace: dict[str, np.ndarray] = {}
    if record:
        trace = {k: np.full((N, B, n), np.nan) for k in ("q", "v", "q_meas", "v_meas", "u", "tau")}
        trace["q_d"] = np.full((N, n), np.nan)
    names = plant.robot.joint_names
    u = np.zeros((B, n))
    count_start = None  # the controllers' cumulative steps outside the funnel when t reaches the transient
    count_frozen = np.zeros((B, n), dtype=np.int64)

    with np.errstate(all="ignore"):
        for k in range(N):
            t = k * control_dt
            ref = reference(t)
            # ------------------------------------------------------ sensing
            if ideal:
                qm, vm = q, v
            else:
                qm = np.where(res > 0, np.round(q / res_safe) * res, q) if quantize else q
                if noise_rows.size:
                    j = k % noise_block
                    if j == 0:
                        left = min(noise_block, N - k)
                        for r in noise_rows:
                            m = n * (int(pos_noisy[r]) + int(vel_noisy[r]))
                            blocks[int(r)] = gens[int(r)].standard_normal((left, m))
                    for r in noise_rows:
                        blk = blocks[int(r)][j]
                        if pos_noisy[r]:
                            noise_pos[r] = blk[:n]
                            if vel_noisy[r]:
                                noise_vel[r] = blk[n:]
                        else:
                            noise_vel[r] = blk
                    qm = np.where(pos_noisy[:, None], qm + pos_sigma * noise_pos, qm)
                if diff_vel:
                    raw = zero if q_prev is None else (qm - q_prev) / control_dt
                    v_filt = v_filt + lp * (raw - v_filt)
                    vm = v_filt
                    q_prev = qm
                else:
                    vm = v
                if noise_rows.size:
                    vm = np.where(vel_noisy[:, None], vm + vel_sigma * noise_vel, vm)
            if not active.all():  # frozen runs feed their last finite measurement
                qm = np.where(active[:, None], qm, q)
                vm = np.where(active[:, None], vm, 0.0)
            if t >= transient and count_start is None:
                count_start = _outside_counts(ctrls, slices, B, n)
            # ---------------------------------------------------- control
            if len(ctrls) == 1:
                u = np.asarray(ctrls[0].update(t, qm, vm, ref), dtype=float)
            else:
                u = np.empty((B, n))
                for c, sl in zip(ctrls, slices):
                    u[sl] = c.update(t, qm[sl], vm[sl], ref)
            bad_u = active & ~np.isfinite(u).all(axis=1)
            if bad_u.any():
                for r in np.flatnonzero(bad_u):
                    j = int(np.flatnonzero(~np.isfinite(u[r]))[0])
                    messages[r] = (f"controller returned a non-finite command at joint {j} ({names[j]}), "
                                   f"t = {t:.6g} s")
                    failure_time[r] = t
                    steps[r] = k
                if count_start is not None:
                    count_frozen[bad_u] = _outside_counts(ctrls, slices, B, n)[bad_u]
                diverged |= bad_u
                active &= ~bad_u
                stuck[bad_u], v[bad_u], direction[bad_u] = True, 0.0, 0.0
            if not active.all():
                u = np.where(active[:, None], u, 0.0)
            tau_applied = plant.actuate(u)
            # ---------------------------------------------------- metrics
            e = q - ref.q
            if t >= transient:
                if active.all():
                    sum_e2 += e * e
                    sum_u2 += u * u
                    np.maximum(max_e, np.abs(e), out=max_e)
                    count += 1
                else:
                    act = active[:, None]
                    sum_e2 += np.where(act, e * e, 0.0)
                    sum_u2 += np.where(act, u * u, 0.0)
                    np.maximum(max_e, np.where(act, np.abs(e), 0.0), out=max_e)
                    count += active
            if record:
                trace["q"][k], trace["v"][k], trace["q_meas"][k], trace["v_meas"][k] = q, v, qm, vm
                trace["u"][k], trace["tau"][k], trace["q_d"][k] = u, tau_applied, ref.q
            # ------------------------------------------------------ plant
            q_old = q
            net = tau_applied if no_dist else tau_applied - plant.disturbance_at(t)
            for i in range(substeps):
                if not no_dist and i:
                    net = tau_applied - plant.disturbance_at(t + i * h)
                q, v, z, stuck, direction = dyn.step(q, v, z, stuck, direction, net, h, integrator, active)
            # ------------------------------------------------- divergence
            ok = np.isfinite(q) & np.isfinite(v) & (q >= lo) & (q <= hi) & (np.abs(v) <= vmax)
            if not ok.all():
                bad_rows = active & ~ok.all(axis=1)
                for r in np.flatnonzero(bad_rows):
                    j = int(np.flatnonzero(~ok[r])[0])
                    what = "non-finite" if not (np.isfinite(q[r, j]) and np.isfinite(v[r, j])) \
                        else "far outside its limits"
                    messages[r] = (f"simulation diverged at t = {t + control_dt:.6g} s: joint {j} ({names[j]}) "
                                   f"state is {what} (q = {q[r, j]:.6g}, v = {v[r, j]:.6g})")
                    failure_time[r] = t + control_dt
                    steps[r] = k + 1
                if count_start is not None:
                    count_frozen[bad_rows] = _outside_counts(ctrls, slices, B, n)[bad_rows]
                diverged |= bad_rows
                active &= ~bad_rows
                frozen = ~active
                q = np.where(frozen[:, None], q_old, q)
                v = np.where(frozen[:, None], 0.0, v)
                if z is not None:
                    z = np.where(frozen[:, None], 0.0, z)
                stuck = stuck | frozen[:, None]
                direction = np.where(frozen[:, None], 0.0, direction)

    if count_start is not None:
        outside = np.where(diverged[:, None], count_frozen, _outside_counts(ctrls, slices, B, n)) - count_start
        outside = np.maximum(outside, 0)
    cnt = np.where(count > 0, count, 1)[:, None]
    nan_rows = (count == 0)[:, None]
    rms = np.where(nan_rows, np.nan, np.sqrt(sum_e2 / cnt))
    effort = np.where(nan_rows, np.nan, np.sqrt(sum_u2 / cnt))
    max_e = np.where(nan_rows, np.nan, max_e)
    meta = {"robot": plant.robot.name, "batch": B, "control_dt": control_dt, "substeps": substeps,
            "integrator": integrator, "duration": duration, "transient": transient, "groups": groups,
            "fast_path": plant.models is None, "num_threads": plant.num_threads}
    if record:
        for r in np.flatnonzero(diverged):
            for key in ("q", "v", "q_meas", "v_meas", "u", "tau"):
                trace[key][steps[r]:, r] = np.nan
    return BatchResult(rms, max_e, effort, outside, diverged, failure_time, steps, messages, trace, meta)
