"""The batched plant: B plants of one robot, their parameters as ``(B, n)`` arrays.

Which perturbations keep the fast path
--------------------------------------
The rigid-body step (:mod:`adaptive_rb.plant.batch_dynamics`) goes through Pinocchio's
``ModelPool`` and ``abaInParallel``, which share **one** model. Per-run parameters
that stay on that path:

* friction (Tustin F_c, F_s, F_v, v_s or LuGre σ_0, σ_1, σ_2), deadzone widths and
  slopes, saturation limits, disturbance components, sensor resolution, noise
  levels and noise seeds: all act on τ or on the measurement, outside the model;
* a uniform inertia scale α per run: with every link mass and inertia **and** the
  armature multiplied by α, M → αM, C → αC, G → αG (gravity scales with the
  masses), so q̈ = ABA_nominal(q, q̇, τ_net/α), where τ_net = D(sat(u)) − F_d − F_f
  (friction and deadzone act in τ_net, before the division). Holding forces of
  stuck joints are computed on the nominal model with τ_net/α and multiplied by α.

The drive effects (input delay, current loop, two-mass transmission with backlash), the hard stops
and a disturbance function are per run too (:mod:`adaptive_rb.plant.batch_drive`): a run without them
takes the rigid step as before.

Any other model change (a payload on the last link, one link heavier than the
others) needs a model per run: pass ``models=[...]``; ABA then runs one
``pin.aba`` per run (the slower path, a Python loop), still vectorised elsewhere.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from . import nonlinearities as _nl
from . import stages as _stages
from .._validate import positive_scalar
from ..model import Robot
from .nonlinearities import Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction
from .rigid import Plant
from .transmission import CurrentLoop, InputDelay, Transmission

__all__ = ["BatchPlant", "scaled_robot", "default_threads", "constant_inertia", "PRISMATIC_JOINTS"]

#: Pinocchio's joint models that translate their child along an axis fixed in the parent, without turning
#: it: the allow-list of :func:`constant_inertia` (any other joint, revolute, spherical, free flyer, planar,
#: helical, universal, composite or mimic, turns a body with q).
PRISMATIC_JOINTS = frozenset({"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"})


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


def constant_inertia(model: pin.Model) -> bool:
    """Whether the joint-space dynamics of ``model`` do not depend on the configuration.

    True when the model has at least one joint and every joint is on :data:`PRISMATIC_JOINTS` (decided
    from the joint types, not from numbers). No body then turns with q: M(q) is one constant matrix
    (the link inertias seen through fixed axes, plus Pinocchio's armature, a constant per joint),
    C(q, q̇) = 0 (the Christoffel symbols of a constant M vanish) and the generalised gravity is constant
    (the potential energy is linear in q). The batch's "constant" dynamics path
    (:attr:`BatchPlant.dynamics_path`) rests on this one decision.

    Parameters
    ----------
    model : pinocchio.Model

    Returns
    -------
    bool
    """
    joints = list(model.joints)[1:]  # joint 0 is the universe
    return bool(joints) and model.nq == model.nv and all(j.shortname() in PRISMATIC_JOINTS for j in joints)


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
        Tustin (or LuGre) parameters, as in :class:`~adaptive_rb.plant.nonlinearities.TustinFriction`.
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
    delay : dict, optional
        ``time`` (d ≥ 0 s, (B, n)) and ``control_period`` (T, s, shape (B,) or scalar), as
        :class:`~adaptive_rb.plant.transmission.InputDelay`; a run with ``time`` 0 everywhere has none.
    current_loop : dict, optional
        ``bandwidth`` (f_c > 0 Hz, (B, n); ``inf``: ideal), as :class:`~adaptive_rb.plant.transmission.CurrentLoop`.
    transmission : dict, optional
        ``stiffness``, ``damping``, ``backlash``, ``motor_inertia`` ((B, n); NaN: the robot's armature),
        ``encoder`` ("motor" or "load", per run) and ``present`` (bool, (B,): the runs that have one), as
        :class:`~adaptive_rb.plant.transmission.Transmission`.
    stops : array_like of bool, shape (B,), optional
        Hard stops at the URDF limits (``Plant.joint_limits == "stop"``; needs ``friction=None`` and no drive).
    restitution : array_like, shape (B,)
        e ∈ [0, 1] of the stops.
    disturbance_function : sequence of callables or None, length B, optional
        Each run's ``Disturbance.function`` (``f(t) -> (n,)``), added to its F_d.
    stick_solver : {"batched", "exact"}
        How stuck joints are held on the ModelPool path. "batched": the columns of
        M⁻¹ for the stuck joints come from extra ``abaInParallel`` calls at v = 0
        without gravity, and the holding forces from W f_S = q̈⁰_S with W = (M⁻¹)_SS,
        all runs at once; "exact": Plant's own arithmetic (crba, nonLinearEffects,
        a solve on M_FF) run by run, which agrees with Plant bit for bit on those
        steps but costs a Python loop per stuck run. Both are exact algorithms. On a robot of
        prismatic joints only (:func:`constant_inertia`), "batched" takes the constant M⁻¹ instead
        of both ABA calls (:attr:`dynamics_path`); "exact" keeps ABA and Plant's arithmetic.
    """

    def __init__(self, robot: Robot, batch: int, *, friction: str | None = None, coulomb=0.0, static=0.0,
                 viscous=0.0, stribeck_velocity=1.0, stiffness=1e4, damping=0.0,
                 deadzone: dict | None = None, saturation=None, disturbance: dict | None = None,
                 sensor: dict | None = None, inertia_scale=None, models: Sequence[pin.Model] | None = None,
                 num_threads: int | None = None, stick_solver: str = "batched", delay: dict | None = None,
                 current_loop: dict | None = None, transmission: dict | None = None, stops=None, restitution=0.0,
                 disturbance_function: Sequence | None = None):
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
        self._drive_effects(delay, current_loop, transmission, stops, restitution, disturbance_function)

    def _drive_effects(self, delay, current_loop, transmission, stops, restitution, functions) -> None:
        """Validate and store the drive effects, the stops and the disturbance functions (see the class)."""
        B, n = self.batch, self.n_joints
        self.delay = self.current_loop = self.transmission = None
        if delay is not None:
            unknown = set(delay) - {"time", "control_period"}
            if unknown or "control_period" not in delay:
                raise ValueError(f"BatchPlant.delay must have the keys 'time' and 'control_period'; got {sorted(delay)}")
            time = _rows("delay.time", delay.get("time", 0.0), B, n)
            period = np.broadcast_to(np.asarray(delay["control_period"], dtype=float), (B,)).copy()
            if np.any(time < 0) or not np.all(np.isfinite(period) & (period > 0)):
                raise ValueError("BatchPlant.delay must have time >= 0 and control_period > 0")
            self.delay = {"time": time, "control_period": period}
        if current_loop is not None:
            if set(current_loop) != {"bandwidth"}:
                raise ValueError(f"BatchPlant.current_loop must have the one key 'bandwidth'; got {sorted(current_loop)}")
            bw = np.ascontiguousarray(np.broadcast_to(np.asarray(current_loop["bandwidth"], dtype=float), (B, n))).copy()
            if np.any(np.isnan(bw)) or np.any(bw <= 0):
                raise ValueError("BatchPlant.current_loop.bandwidth must be > 0 Hz (inf: ideal)")
            self.current_loop = {"bandwidth": bw}
        if transmission is not None:
            keys = {"stiffness", "damping", "backlash", "motor_inertia", "encoder", "present"}
            if set(transmission) - keys:
                raise ValueError(f"BatchPlant.transmission keys must be among {sorted(keys)}; got "
                                 f"{sorted(set(transmission) - keys)}")
            tr = {"backlash": 0.0, "motor_inertia": np.nan, "encoder": "motor", "present": True, **transmission}
            out = {k: _rows(f"transmission.{k}", tr[k], B, n) for k in ("stiffness", "damping", "backlash")}
            out["motor_inertia"] = np.ascontiguousarray(np.broadcast_to(np.asarray(tr["motor_inertia"], float),
                                                                        (B, n))).copy()
            out["encoder"] = np.array(np.broadcast_to(np.asarray(tr["encoder"], dtype=object), (B,)))
            out["present"] = np.broadcast_to(np.asarray(tr["present"], dtype=bool), (B,)).copy()
            if np.any(out["stiffness"] <= 0) or np.any(out["damping"] < 0) or np.any(out["backlash"] < 0):
                raise ValueError("BatchPlant.transmission must have stiffness > 0, damping >= 0, backlash >= 0")
            if not set(out["encoder"]) <= {"motor", "load"}:
                raise ValueError(f"BatchPlant.transmission.encoder must be 'motor' or 'load'; got "
                                 f"{sorted(set(out['encoder']))}")
            if out["present"].any() and self.friction == "lugre":
                raise ValueError("BatchPlant.transmission needs Tustin friction or none on the motor side; got lugre")
            self.transmission = out
        self.stops = np.broadcast_to(np.asarray(False if stops is None else stops, dtype=bool), (B,)).copy()
        self.restitution = np.broadcast_to(np.asarray(restitution, dtype=float), (B,)).copy()
        if not np.all((self.restitution >= 0) & (self.restitution <= 1)):
            raise ValueError(f"BatchPlant.restitution must be in [0, 1]; got {self.restitution}")
        has = np.zeros(B, bool)
        if self.delay is not None:
            has |= np.any(self.delay["time"] > 0, axis=1)
        if self.current_loop is not None:
            has |= np.any(np.isfinite(self.current_loop["bandwidth"]), axis=1)
        if self.transmission is not None:
            has |= self.transmission["present"]
        self.has_drive = has
        if self.stops.any() and (self.friction is not None or np.any(has & self.stops)):
            raise ValueError("BatchPlant.stops needs friction=None and no delay, current loop or transmission on "
                             "the same run (as Plant.joint_limits='stop')")
        self.disturbance_function = None
        if functions is not None:
            functions = list(functions)
            if len(functions) != B or not all(f is None or callable(f) for f in functions):
                raise ValueError(f"BatchPlant.disturbance_function must hold {B} callables or None (one per run)")
            if any(f is not None for f in functions):
                self.disturbance_function = functions
                self.disturbance_is_zero = False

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
        for k, p in enumerate(plants):  # the batch's allow-list of stages (stages.SUPPORTS["batch"])
            refused = _stages.refusal(p, "batch", plant_type=Plant)
            if refused is not None:
                raise ValueError(f"BatchPlant.from_plants: plant {k}: {refused}")
        kinds = {type(p.friction) for p in plants}
        if len(kinds) > 1:
            raise ValueError(f"BatchPlant.from_plants: every plant needs the same friction model; got {kinds}")
        vel = {p.sensor.velocity for p in plants}
        cut = {float(p.sensor.velocity_cutoff) for p in plants}
        if len(vel) > 1 or len(cut) > 1:
            raise ValueError("BatchPlant.from_plants: every plant needs the same sensor velocity mode and cutoff")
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
        kw.update(_stacked_drives(plants, stack))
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
        fn = None if self.disturbance_function is None else self.disturbance_function[k]
        dist = Disturbance(n, **{key: val[k] for key, val in self.disturbance.items()}, function=fn)
        drive = {}
        if self.delay is not None and np.any(self.delay["time"][k] > 0):
            drive["delay"] = InputDelay(self.delay["time"][k], float(self.delay["control_period"][k]), n)
        if self.current_loop is not None and np.any(np.isfinite(self.current_loop["bandwidth"][k])):
            drive["current_loop"] = CurrentLoop(self.current_loop["bandwidth"][k], n)
        tr = self.transmission
        if tr is not None and tr["present"][k]:
            jm = tr["motor_inertia"][k]
            drive["transmission"] = Transmission(tr["stiffness"][k], tr["damping"][k], n,
                                                 motor_inertia=None if np.all(np.isnan(jm)) else jm,
                                                 backlash=tr["backlash"][k], encoder=str(tr["encoder"][k]))
        return Plant(robot, friction=friction, deadzone=dz, saturation=sat, sensor=sensor, disturbance=dist,
                     joint_limits="stop" if self.stops[k] else "none", restitution=float(self.restitution[k]),
                     **drive)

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
        for name in ("delay", "current_loop", "transmission"):
            value = getattr(self, name)
            setattr(sub, name, None if value is None else {k: v[idx].copy() for k, v in value.items()})
        sub.stops, sub.restitution, sub.has_drive = self.stops[idx].copy(), self.restitution[idx].copy(), \
            self.has_drive[idx].copy()
        if self.disturbance_function is not None:
            sub.disturbance_function = [self.disturbance_function[i] for i in idx]
            sub.disturbance_is_zero = self.disturbance_is_zero if any(f is not None for f in
                                                                       sub.disturbance_function) else \
                not (np.any(sub.disturbance["constant"]) or np.any(sub.disturbance["amplitude"])
                     or np.any(sub.disturbance["step"]))
        return sub

    @property
    def dynamics_path(self) -> str:
        """How the batch's rigid-body step gets its accelerations.

        ``"constant"``: the shared model has :func:`constant_inertia` and the stick solver is
        ``"batched"``: q̈ = M⁻¹ (τ/α − b) with M⁻¹ and b = RNEA(q₀, 0, 0) computed once by Pinocchio
        (:class:`~adaptive_rb.plant.batch_dynamics.BatchDynamics`), and the stuck joints' M⁻¹ columns
        are its columns; ``"abaInParallel"``: Pinocchio's ABA on the ``ModelPool`` at every evaluation;
        ``"aba per run"``: one ``pin.aba`` per run on its own model (``models``).
        """
        if self.models is not None:
            return "aba per run"
        if self.stick_solver == "batched" and constant_inertia(self.robot.model):
            return "constant"
        return "abaInParallel"

    def __repr__(self) -> str:
        path = "per-run models" if self.models is not None else "ModelPool"
        return f"BatchPlant({self.robot.name!r}, batch={self.batch}, friction={self.friction}, {path})"

    # ------------------------------------------------------------- actuator
    def actuate(self, u: np.ndarray) -> np.ndarray:
        """D(sat(u)) per run, shape (B, n)."""
        if self.saturation is not None:  # the laws of nonlinearities, as Plant and the kernels
            u = _nl.saturate(u, self.saturation)
        dz = self.deadzone
        if dz is not None:
            u = _nl.deadzone(u, dz["right"], dz["left"], dz["slope_right"], dz["slope_left"])
        return u

    def disturbance_at(self, t: float) -> np.ndarray:
        """F_d(t) per run, shape (B, n): the law of nonlinearities plus each run's function, as Disturbance."""
        d = self.disturbance
        out = _nl.disturbance(t, d["constant"], d["amplitude"], d["frequency"], d["phase"], d["step"], d["step_time"])
        if self.disturbance_function is not None:
            out = np.array(out, dtype=float)
            for r, fn in enumerate(self.disturbance_function):
                if fn is not None:
                    extra = np.asarray(fn(t), dtype=float)
                    if extra.shape != (self.n_joints,) or not np.all(np.isfinite(extra)):
                        raise ValueError(f"Disturbance.function of run {r} must return a finite array of shape "
                                         f"({self.n_joints},); got {extra!r} at t = {t:.6g} s")
                    out[r] = out[r] + extra
        return out


def _stacked_drives(plants, stack) -> dict:
    """BatchPlant keywords of the plants' drives (delay, current loop, transmission), stops and functions."""
    kw: dict[str, Any] = {}
    drives = [p.drive for p in plants]
    n = plants[0].n_joints
    delays = [None if d is None else d.delay for d in drives]
    if any(x is not None for x in delays):
        kw["delay"] = {"time": np.array([np.zeros(n) if x is None else x.time for x in delays]),
                       "control_period": np.array([np.nan if x is None else x.control_period for x in delays])}
        T = kw["delay"]["control_period"]
        kw["delay"]["control_period"] = np.where(np.isnan(T), np.nanmax(T), T)  # no delay: any period
    loops = [None if d is None else d.current_loop for d in drives]
    if any(x is not None for x in loops):
        kw["current_loop"] = {"bandwidth": np.array([np.full(n, np.inf) if x is None else x.bandwidth
                                                     for x in loops])}
    trs = [None if d is None else d.transmission for d in drives]
    if any(x is not None for x in trs):
        get = lambda name, default: np.array([default if x is None else  # noqa: E731
                                              (getattr(x, name) if getattr(x, name) is not None else np.full(n, np.nan))
                                              for x in trs], dtype=float)
        kw["transmission"] = {"stiffness": get("stiffness", np.ones(n)), "damping": get("damping", np.zeros(n)),
                              "backlash": get("backlash", np.zeros(n)),
                              "motor_inertia": get("motor_inertia", np.full(n, np.nan)),
                              "encoder": np.array(["motor" if x is None else x.encoder for x in trs], dtype=object),
                              "present": np.array([x is not None for x in trs])}
    if any(p.joint_limits == "stop" for p in plants):
        kw["stops"] = np.array([p.joint_limits == "stop" for p in plants])
        kw["restitution"] = stack(lambda p: p.restitution)
    if any(p.disturbance.function is not None for p in plants):
        kw["disturbance_function"] = [p.disturbance.function for p in plants]
    return kw
