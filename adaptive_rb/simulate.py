"""The closed-loop simulation loop: zero-order hold at the control period, plant substeps."""
from __future__ import annotations

import sys
import warnings

import numpy as np
import pinocchio as pin

from .plant import _kernels
from .plant import nonlinearities as _nl
from .plant import stages as _stages
from ._text import printable
from ._validate import positive_scalar, state_vector
from .plant.integrators import INTEGRATORS
from .log import SimResult
from .plant import Disturbance, Plant, PlantState
from .reference import Reference, Trajectory

__all__ = ["simulate", "SimulationDiverged", "ExitInsideRun", "compiled_loop_applies", "command_array",
           "shares_inputs"]


class SimulationDiverged(RuntimeError):
    """The run left the finite or physical range; ``result`` holds the log up to then.

    Attributes
    ----------
    result : SimResult
    t : float
        s.
    joint : int
    """

    def __init__(self, message: str, result: SimResult, t: float, joint: int):
        super().__init__(message)
        self.result, self.t, self.joint = result, t, joint


class ExitInsideRun(RuntimeError):
    """``SystemExit`` raised by user code (controller, reference, disturbance) during a run.

    A run is not a process: ``sys.exit()`` inside ``update`` ends the run as a failure (status
    "error", the log so far on ``.result``), never the program with exit status 0 and no output.
    The original ``SystemExit`` is the ``__cause__``.
    """


#: dtype kinds a command may have: real numbers (float, signed and unsigned int). Complex, str,
#: bytes, bool, object, datetime and structured commands are refused by name.
COMMAND_KINDS = "fiu"


def shares_inputs(controller) -> bool:
    """Whether the loops may hand ``controller`` the log's own rows rather than copies: only a
    controller of adaptive_rb itself (its class and its ``update`` defined in the package, which
    :func:`~adaptive_rb.controllers.check_controller` holds to leaving its inputs untouched, tested
    for every built-in controller). Any other one, a subclass overriding ``update`` or defined
    elsewhere included, gets fresh copies (5 small arrays a step, about 1 µs)."""
    cls = type(controller)
    update = getattr(cls, "update", None)
    return (cls.__module__ or "").startswith("adaptive_rb.") and \
        (getattr(update, "__module__", "") or "").startswith("adaptive_rb.")


def command_array(u, t: float, owner: str = "controller") -> np.ndarray:
    """``u`` as a float64 array, or TypeError naming its dtype unless it holds real numbers.

    Parameters
    ----------
    u : array_like
        What ``update`` returned.
    t : float
        s, for the message.
    owner : str
        Who returned it, for the message.

    Raises
    ------
    TypeError
        ``u``'s dtype kind is not one of :data:`COMMAND_KINDS` (``np.asarray(u, dtype=float)`` would
        drop an imaginary part with a warning, or parse strings, silently).
    """
    a = np.asarray(u)
    if a.dtype.kind not in COMMAND_KINDS:
        raise TypeError(f"{owner} returned a command of dtype {a.dtype} at t = {t:.6g} s; a command must hold "
                        f"real numbers (float or int), got {np.array2string(a.ravel()[:4], threshold=4)}")
    return np.asarray(a, dtype=float)


def divergence_bounds(robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What counts as diverged: q beyond its limits by more than their span, |v| over 100× its limit.

    Unbounded joints get ±1e6; returns (q_low, q_high, v_max), each shape (n,).
    """
    lim = robot.limits
    span = np.where(np.isfinite(lim.upper - lim.lower), lim.upper - lim.lower, np.inf)
    margin = np.where(np.isfinite(span), np.maximum(span, 1e-3), np.inf)
    lo = np.where(np.isfinite(lim.lower), lim.lower - margin, -1e6)
    hi = np.where(np.isfinite(lim.upper), lim.upper + margin, 1e6)
    vmax = np.where(np.isfinite(lim.velocity), 100.0 * lim.velocity, 1e6)
    return lo, hi, vmax


def step_settings(owner: str, controller_dt: float, control_dt: float | None, substeps, integrator: str):
    """Check the control period (defaults to, and must equal, the controller's dt), substeps and integrator.

    Returns ``(control_dt, substeps)``; ``controller_dt`` is NaN when the controllers disagree or have none.
    """
    if control_dt is None:
        control_dt = controller_dt
    control_dt = positive_scalar(f"{owner}.control_dt", control_dt)
    if np.isfinite(controller_dt) and abs(controller_dt - control_dt) > 1e-12 * control_dt:
        raise ValueError(f"{owner}.control_dt must equal the controller's dt ({controller_dt}); got {control_dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"{owner}.substeps must be an integer >= 1; got {substeps!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"{owner}.integrator must be one of {sorted(INTEGRATORS)}; got {integrator!r}")
    return control_dt, int(substeps)


def simulate(plant: Plant, controller, reference: Trajectory, duration: float, control_dt: float | None = None,
             substeps: int = 1, integrator: str = "rk4", q0=None, v0=None, progress: bool | None = None,
             controller_name: str | None = None, compiled: bool | None = None) -> SimResult:
    """Run ``controller`` on ``plant`` tracking ``reference`` for ``duration`` seconds.

    Parameters
    ----------
    plant : Plant
    controller : object with ``reset()``, ``update(t, q, v, ref) -> u`` and ``diagnostics``
    reference : Trajectory
        ``reference(t) -> Reference``.
    duration : float
        s.
    control_dt : float, optional
        Control period T, s (zero-order hold on u); defaults to ``controller.dt`` and must equal it.
    substeps : int
        Plant integration steps per control period (h = control_dt / substeps). The disturbance
        is evaluated at each plant step's start and held over it: first order in h for a
        time-varying F_d (:class:`~adaptive_rb.plant.nonlinearities.Disturbance`, Notes).
    integrator : {"rk4", "euler"}
        RK4 or semi-implicit Euler.
    q0, v0 : array_like, shape (n,), optional
        Initial state; default: on the reference's start position, at rest.
    progress : bool, optional
        A tqdm bar; default on for runs over 5000 steps when stderr is a terminal.
    controller_name : str, optional
        Recorded in ``meta``.
    compiled : bool, optional
        Run the step around Pinocchio's ``aba`` (sensor, actuator, friction, integrator,
        stick detection, divergence test, logging) as compiled kernels
        (:mod:`adaptive_rb.plant._kernels`). Default: whenever it applies, i.e. numba is
        importable and the plant is a :class:`Plant` whose stages are all in the compiled
        loop's allow-list (``adaptive_rb.plant.stages.SUPPORTS["compiled"]``: no LuGre friction,
        stops or drive effects); True on any other plant raises, naming the stage. False runs the same step in Python, one numpy operation at a time; both give the
        same log bit for bit. A step that starts with a joint stuck holds it in either loop
        (the compiled one solves the holding forces in its own kernels, on ``crba`` and
        ``nonLinearEffects``).

    Returns
    -------
    SimResult
        ``meta["status"]`` is "ok", or "interrupted" after Ctrl-C (the log so far is kept).

    Raises
    ------
    SimulationDiverged
        NaN/inf, or q or v far outside the robot's limits; ``.result`` keeps the log so far.
    ValueError
        A command of a shape other than (n,), with the log of the steps before it as ``.result``.
    TypeError
        A command that is not real numbers (complex, str, bool, object: :func:`command_array`),
        with the log of the steps before it as ``.result``.
    ExitInsideRun
        ``SystemExit`` raised by the controller, the reference or the disturbance (the log so
        far as ``.result``, ``meta["status"]`` "error").
    Exception
        Whatever the controller (``reset()`` or ``update``), the reference or the disturbance
        raised mid-run, with the log of the steps before it as ``.result`` (``meta["status"]``
        "error").

    Notes
    -----
    ``update`` receives fresh float64 copies of the measured ``q``, ``v`` and of the reference's
    arrays at every step (:mod:`adaptive_rb.controllers.base`): editing them in place changes
    neither the plant nor the log. Only adaptive_rb's own controllers get the log's rows
    (:func:`shares_inputs`).
    """
    n = plant.n_joints
    duration = positive_scalar("simulate.duration", duration)
    dt = float(getattr(controller, "dt", control_dt if control_dt is not None else np.nan))
    control_dt, substeps = step_settings("simulate", dt, control_dt, substeps, integrator)
    if getattr(controller, "n_joints", n) != n:
        raise ValueError(f"controller has n_joints = {controller.n_joints}, plant {plant.robot.name!r} has {n}")
    if getattr(reference, "n_joints", n) != n:
        raise ValueError(f"reference has n_joints = {reference.n_joints}, plant {plant.robot.name!r} has {n}")
    refused = compiled_loop_refusal(plant)
    if compiled is None:
        compiled = refused is None
    elif compiled and refused is not None:
        raise ValueError(f"simulate.compiled=True: {refused}")
    if not compiled and type(plant) is Plant:  # another plant class runs its own methods in the Python loop
        refused = _stages.refusal(plant, "python")
        if refused is not None:
            raise ValueError(f"simulate: {refused}")

    ref0 = reference(0.0)
    q = state_vector("q0", ref0.q if q0 is None else q0, n, robot=plant.robot.name).copy()
    v = state_vector("v0", np.zeros(n) if v0 is None else v0, n, robot=plant.robot.name).copy()
    run = _Run(plant, controller, reference, int(round(duration / control_dt)), control_dt, substeps, integrator,
               {"robot": plant.robot.name, "joint_names": plant.robot.joint_names, "control_dt": control_dt,
                "substeps": substeps, "integrator": integrator, "duration": duration,
                "controller": controller_name or type(controller).__name__, "status": "ok", "message": ""})
    if progress is None:
        progress = run.N > 5000 and sys.stderr.isatty()
    if progress:
        from tqdm import tqdm

        run.bar = tqdm(total=run.N, unit="step", desc=printable(plant.robot.name), leave=False, file=sys.stderr)
    return run.drive(run.compiled_loop if compiled else run.python_loop, plant.initial_state(q, v))


def compiled_loop_applies(plant) -> bool:
    """Whether :func:`simulate` can run ``plant`` in its compiled loop: numba is importable and the plant is a
    :class:`Plant` whose every stage is in the compiled loop's allow-list (``stages.SUPPORTS["compiled"]``)."""
    return compiled_loop_refusal(plant) is None


def compiled_loop_refusal(plant) -> str | None:
    """Why the compiled loop cannot run ``plant`` (:func:`adaptive_rb.plant.stages.refusal`), or None."""
    if not _kernels.AVAILABLE:
        return "the compiled loop needs numba, which is not importable; simulate(compiled=False) runs any plant"
    return _stages.refusal(plant, "compiled", plant_type=Plant)


class _Run:
    """One simulation's log, controller diagnostics, failure reports, and its two loops."""

    def __init__(self, plant: Plant, controller, reference: Trajectory, N: int, control_dt: float, substeps: int,
                 integrator: str, meta: dict):
        self.plant, self.controller, self.reference = plant, controller, reference
        self.N, self.n, self.control_dt, self.substeps, self.integrator = N, plant.n_joints, control_dt, substeps, \
            integrator
        self.h = control_dt / substeps
        self.meta = meta
        self.bar = None
        #: the logs, one contiguous (N, n) block per name of LOG_FIELDS
        self.L = np.full((len(_kernels.LOG_FIELDS), N, self.n), np.nan)
        self.log = dict(zip(_kernels.LOG_FIELDS, self.L))
        self.t_log = np.arange(N) * control_dt
        self.bounds = divergence_bounds(plant.robot)
        # a controller may hand its diagnostics over as a few packed arrays (one copy each per step)
        self.packed_fn = getattr(controller, "diagnostics_packed", None)
        self.unpack = getattr(controller, "unpack_diagnostics", None)
        self.packed_logs: list[np.ndarray] | None = None
        self.diags: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------ the log
    def result(self, k: int) -> SimResult:
        """The log of the first ``k`` steps."""
        if self.packed_logs is not None:
            diagnostics = {key: np.ascontiguousarray(val, dtype=float)
                           for key, val in self.unpack(*(a[:k] for a in self.packed_logs)).items()}
        else:
            diagnostics = {key: val[:k] for key, val in self.diags.items()}
        return SimResult(t=self.t_log[:k], **{name: arr[:k] for name, arr in self.log.items()},
                         diagnostics=diagnostics, meta=self.meta)

    def start_diagnostics(self) -> None:
        """Allocate the diagnostics log from the first update's (packed) diagnostics."""
        from ._limits import check_memory

        N, ctrl = self.N, self.controller
        packed = self.packed_fn() if self.packed_fn is not None and self.unpack is not None else None
        shapes = ([np.shape(a) for a in packed] if packed is not None else
                  {key: np.shape(np.asarray(val, dtype=float)) for key, val in ctrl.diagnostics.items()})
        per_step = sum(int(np.prod(s)) for s in (shapes if packed is not None else shapes.values()))
        big = "" if packed is not None or not shapes else max(shapes, key=lambda k: int(np.prod(shapes[k])))
        largest = f", {big!r} of shape {shapes[big]}" if big else ""
        check_memory(f"the controller's diagnostics ({per_step} numbers a step{largest}) logged at {N} steps",
                     8.0 * N * per_step, "Log fewer or smaller diagnostics, or shorten the run")
        if packed is not None:
            self.packed_logs = [np.full((N,) + np.shape(a), np.nan) for a in packed]
        else:
            for key, val in ctrl.diagnostics.items():
                val = np.asarray(val, dtype=float)
                self.diags[key] = np.full((N,) + val.shape, np.nan)

    def diagnostics_logger(self):
        """``log(k)``: :meth:`log_diagnostics`, unrolled for a controller that packs its diagnostics in
        three arrays (after :meth:`start_diagnostics`)."""
        if self.packed_logs is not None and len(self.packed_logs) == 3:
            packed = self.packed_fn
            b0, b1, b2 = self.packed_logs

            def log(k):
                a0, a1, a2 = packed()
                b0[k] = a0
                b1[k] = a1
                b2[k] = a2
            return log
        return self.log_diagnostics

    def log_diagnostics(self, k: int) -> None:
        if self.packed_logs is not None:
            for buf, a in zip(self.packed_logs, self.packed_fn()):
                buf[k] = a
        else:
            diags = self.diags
            for key, val in self.controller.diagnostics.items():
                try:
                    diags[key][k] = val
                except (ValueError, KeyError):  # a diagnostic must keep its key and shape from the first step
                    want = diags[key].shape[1:] if key in diags else "absent at the first step"
                    raise ValueError(f"controller diagnostics[{key!r}] has shape {np.shape(val)} at step {k}, "
                                     f"but {want} at the first: a diagnostic keeps its key and shape "
                                     f"(the log is allocated for it)") from None

    # ------------------------------------------------------------ failures
    def bad_command(self, u: np.ndarray, t: float, k: int):
        """Raise ValueError for a command of the wrong shape (a usage error: the log so far goes with it, as
        for any error of user code), SimulationDiverged for one with NaN/inf."""
        n = self.n
        if u.shape != (n,):
            raise ValueError(f"controller returned shape {u.shape} at t = {t:.6g} s, expected ({n},): one command "
                             f"per joint of {self.plant.robot.name!r}")
        j = int(np.flatnonzero(~np.isfinite(u))[0])
        msg = (f"controller returned a non-finite command at joint {j} "
               f"({self.plant.robot.joint_names[j]}), t = {t:.6g} s")
        self.meta["status"], self.meta["message"] = "diverged", msg
        raise SimulationDiverged(msg, self.result(k), t, j)

    def diverged(self, k: int, q: np.ndarray, v: np.ndarray):
        """Raise SimulationDiverged after step ``k`` left the finite or physical range."""
        lo, hi, vmax = self.bounds
        t = (k + 1) * self.control_dt
        bad = ~(np.isfinite(q) & np.isfinite(v) & (q >= lo) & (q <= hi) & (np.abs(v) <= vmax))
        j = int(np.flatnonzero(bad)[0])
        what = "non-finite" if not (np.isfinite(q[j]) and np.isfinite(v[j])) else "far outside its limits"
        msg = (f"simulation diverged at t = {t:.6g} s: joint {j} "
               f"({self.plant.robot.joint_names[j]}) state is {what} (q = {q[j]:.6g}, v = {v[j]:.6g})")
        self.meta["status"], self.meta["message"] = "diverged", msg
        raise SimulationDiverged(msg, self.result(k + 1), t, j)

    def not_positive_definite(self, k: int, q: np.ndarray):
        """Raise SimulationDiverged (joint −1) when the held-joint solve meets a singular mass matrix."""
        t = k * self.control_dt
        msg = f"simulation stopped at t = {t:.6g} s: the mass matrix of the free joints is not positive " \
              f"definite at q = {np.array2string(np.asarray(q), precision=6)}"
        self.meta["status"], self.meta["message"] = "diverged", msg
        raise SimulationDiverged(msg, self.result(k), t, -1)

    def keep_log(self, exc: Exception, k: int) -> None:
        """An error raised by the controller, reference or disturbance at step ``k`` carries the log so far."""
        if isinstance(exc, SimulationDiverged) or hasattr(exc, "result"):
            return
        self.meta["status"] = "error"
        self.meta["message"] = f"{type(exc).__name__} at t = {k * self.control_dt:.6g} s: {exc}"
        try:
            exc.result = self.result(k)
        except AttributeError:  # an exception type without a __dict__
            return
        note = f"simulate: stopped at t = {k * self.control_dt:.6g} s; the log of the {k} steps before is " \
               f"on this exception's .result"
        if hasattr(exc, "add_note"):
            exc.add_note(note)
        else:  # Python 3.10 has no add_note: set __notes__ as 3.11's add_note does
            exc.__notes__ = [*getattr(exc, "__notes__", ()), note]

    def interrupted(self, k: int) -> SimResult:
        self.meta["status"] = "interrupted"
        self.meta["message"] = f"interrupted at t = {k * self.control_dt:.6g} s"
        warnings.warn(f"simulation {self.meta['message']}; the log up to then is returned", RuntimeWarning,
                      stacklevel=4)
        return self.result(k)

    # ------------------------------------------------------------ loops
    def drive(self, loop, state: PlantState) -> SimResult:
        """Run ``loop(state)`` (which sets ``self.k`` at each step) and return the log, also after Ctrl-C;
        an error from user code (``reset()`` included) carries the log so far, and so does a
        ``SystemExit``, raised again as :class:`ExitInsideRun`."""
        self.k = 0
        try:
            self.controller.reset()
            loop(state)
        except KeyboardInterrupt:
            return self.interrupted(self.k)
        except SystemExit as exit_:
            exc = ExitInsideRun(f"SystemExit({exit_.code!r}) raised inside the run (by the controller, the "
                                f"reference or the disturbance); a run that calls sys.exit() failed")
            self.keep_log(exc, self.k)
            raise exc from exit_
        except Exception as exc:
            self.keep_log(exc, self.k)
            raise
        finally:
            if self.bar is not None:
                self.bar.close()
        return self.result(self.N)

    def python_loop(self, state: PlantState) -> None:
        """The step in numpy, one operation at a time: the reference the compiled loop is tested against."""
        plant, reference, N, n, control_dt = self.plant, self.reference, self.N, self.n, self.control_dt
        substeps, integrator, h = self.substeps, self.integrator, self.h
        sensor = plant.sensor
        rng = np.random.default_rng(sensor.seed)
        ideal = sensor.ideal
        q_prev = None
        v_filt = np.zeros(n)
        alpha = _velocity_filter_gain(sensor, control_dt)
        disturb = plant.disturbance
        no_disturbance = disturb.is_zero
        vectorised = not no_disturbance and _vectorised_disturbance(disturb)  # F_d a block of steps at a time
        D, block, drow = None, _DISTURBANCE_BLOCK, 0
        zero = np.zeros(n)
        res_any = bool(np.any(sensor.resolution > 0))
        resolution = sensor.resolution
        pos_noise = bool(np.any(sensor.position_noise))
        vel_noise = bool(np.any(sensor.velocity_noise))
        differenced = sensor.velocity == "difference"
        log = self.log
        log_q, log_v, log_qm, log_vm = log["q"], log["v"], log["q_meas"], log["v_meas"]
        log_qd, log_vd, log_ad, log_u, log_tau = log["q_d"], log["v_d"], log["a_d"], log["u"], log["tau"]
        log_friction, log_dist = log["friction"], log["disturbance"]
        lo, hi, vmax = self.bounds
        actuate, step = plant.actuate, plant.step
        sensed = plant.sensed if getattr(plant, "unmodelled", False) else None  # a motor-side encoder
        update = self.controller.update
        shared = shares_inputs(self.controller)
        bar = self.bar

        for k in range(N):
            self.k = k
            t = k * control_dt
            ref = reference(t)
            # ------------------------------------------------------ sensing
            sq, sv = (state.q, state.v) if sensed is None else sensed(state)
            if ideal:
                qm, vm = sq, sv
            else:
                # the sensor laws of nonlinearities, as the kernels' sense and the batch
                qm = _nl.quantize(sq, resolution) if res_any else sq
                if pos_noise:
                    qm = qm + sensor.position_noise * rng.standard_normal(n)
                if differenced:
                    raw = zero if q_prev is None else _nl.difference(qm, q_prev, control_dt)
                    v_filt = _nl.lowpass(v_filt, raw, alpha)
                    vm = v_filt
                    q_prev = qm
                else:
                    vm = sv
                if vel_noise:
                    vm = vm + sensor.velocity_noise * rng.standard_normal(n)
            # ---------------------------------------------------- control
            if shared:
                u = update(t, qm, vm, ref)
            else:  # fresh copies: a controller that edits its inputs changes neither the plant nor the log
                u = update(t, np.array(qm, dtype=float), np.array(vm, dtype=float),
                           Reference(np.array(ref.q, dtype=float), np.array(ref.v, dtype=float),
                                     np.array(ref.a, dtype=float)))
            if type(u) is not np.ndarray or u.dtype != np.float64:
                u = command_array(u, t)
            if u.shape != (n,) or not np.isfinite(u).all():
                self.bad_command(u, t, k)
            tau_applied = actuate(u)
            # -------------------------------------------------------- log
            log_q[k], log_v[k] = state.q, state.v
            log_qm[k], log_vm[k] = qm, vm
            log_qd[k], log_vd[k], log_ad[k] = ref.q, ref.v, ref.a
            log_u[k], log_tau[k] = u, tau_applied
            if vectorised:
                if k % block == 0:
                    D = _disturbance_block(disturb, k, min(block, N - k), substeps, control_dt, h)
                drow = (k % block) * substeps
                d = D[drow]
            else:
                d = zero if no_disturbance else disturb(t)
            log_dist[k] = d
            if k == 0:
                self.start_diagnostics()
            self.log_diagnostics(k)
            # ------------------------------------------------------ plant
            net = tau_applied - d
            for i in range(substeps):
                if not no_disturbance and i:
                    net = tau_applied - (D[drow + i] if vectorised else disturb(t + i * h))
                try:
                    state, friction = step(state, net, h, integrator)
                except np.linalg.LinAlgError:
                    self.not_positive_definite(k, state.q)
                if i == 0:
                    log_friction[k] = friction
            # ------------------------------------------------- divergence
            qn, vn = state.q, state.v
            # NaN fails every comparison and vmax is finite; lo or hi may be infinite, hence isfinite(q)
            if not (((qn >= lo) & (qn <= hi) & np.isfinite(qn)).all() and (np.abs(vn) <= vmax).all()):
                self.diverged(k, qn, vn)
            if bar is not None and k % 1000 == 999:
                bar.update(1000)

    def compiled_loop(self, state: PlantState) -> None:
        """The same step with everything but ``aba`` and the controller in compiled kernels (:mod:`._kernels`).

        The state lives in the workspace ``W``; sensing writes the controller's q, v straight
        into the log, whose rows it is handed. A step that starts with a joint stuck calls
        ``crba`` (``computeMinverse`` above DENSE_MAX_JOINTS) and ``nonLinearEffects`` for the
        holding forces and, while joints stay held, at every RK4 stage.
        """
        K = _kernels
        plant, reference, N, n, control_dt = self.plant, self.reference, self.N, self.n, self.control_dt
        substeps, integrator, h = self.substeps, self.integrator, self.h
        model, data = plant.robot.model, plant.robot.data
        aba, nle = pin.aba, pin.nonLinearEffects
        inverse = n > K.DENSE_MAX_JOINTS  # held joints: Schur complement of M⁻¹ rather than Cholesky of M_FF
        mass = pin.computeMinverse if inverse else pin.crba
        sense, actuate, begin_step, end_step = K.sense, K.actuate, K.begin_step, K.end_step
        resolve_sticking, constrained_stage = K.resolve_sticking, K.constrained_stage
        euler_end, rk4_stage, rk4_end = K.euler_end, K.rk4_stage, K.rk4_end
        euler = INTEGRATORS[integrator] is INTEGRATORS["euler"]
        P, flags = K.pack_plant(plant, *self.bounds)
        W = np.zeros((K.N_WORK, n))
        W[K.W_Q], W[K.W_V], W[K.W_STUCK], W[K.W_DIR] = state.q, state.v, state.stuck, state.direction
        Wq, Wv, Wtau, Wd, Wnet, Wf, Wacc, Wqs, Wvs, Wv2, Wv3, Wv4, Wa, Wa1 = (
            W[r] for r in (K.W_Q, K.W_V, K.W_TAU, K.W_D, K.W_NET, K.W_F, K.W_ACC, K.W_QS, K.W_VS, K.W_V2, K.W_V3,
                           K.W_V4, K.W_A, K.W_A1))
        E = np.zeros(K.N_EVENT)  # the bracket of a zero-crossing search
        budget = K.max_events(n) if flags[K.F_TUSTIN] else 0
        L = self.L
        log_qm, log_vm, log_qd, log_vd, log_ad, log_friction = (
            L[r] for r in (K.L_QM, K.L_VM, K.L_QD, K.L_VD, K.L_AD, K.L_FRICTION))
        # the sensor's draws, position then velocity, a chunk of steps at a time (the same stream
        # as one draw per step)
        sensor = plant.sensor
        rng = np.random.default_rng(sensor.seed)
        width = n * (int(flags[K.F_POS_NOISE]) + int(flags[K.F_VEL_NOISE])) if not sensor.ideal else 0
        chunk = 1024
        noise = rng.standard_normal((chunk, width)) if width else np.zeros((1, 1))
        alpha = _velocity_filter_gain(sensor, control_dt)
        disturb = plant.disturbance
        no_disturbance = disturb.is_zero
        vectorised = not no_disturbance and _vectorised_disturbance(disturb)
        D = np.zeros((max(substeps, 1), n))  # F_d of the substeps: a block of steps, or this step's
        block = _DISTURBANCE_BLOCK
        presampled = type(reference).sample is not Trajectory.sample  # a vectorised sample(): all of it at once
        if presampled and N:
            r = reference.sample(self.t_log)
            log_qd[:], log_vd[:], log_ad[:] = r.q, r.v, r.a
        update = self.controller.update
        shared = shares_inputs(self.controller)
        f8 = np.dtype(np.float64)
        bar = self.bar
        # the kernels of the common step, bound to their argument types (all arrays here are C-contiguous
        # float64 but flags; u is made so below, aba returns a fresh vector)
        step_start = K.entry(K.step_start, 0, Wa1, W, P, flags, L, D, 0)
        euler_finish = K.entry(K.euler_finish, 0, N, Wa1, h, W, P, flags, E, alpha, control_dt, noise, 0, L)
        rk4_finish = K.entry(K.rk4_finish, 0, N, Wa1, h, W, P, flags, E, alpha, control_dt, noise, 0, L)
        stage_at = K.entry(K.rk4_stage, 1, Wa1, h, W, P, flags)
        one = substeps == 1
        drow = 0

        if N:
            sense(0, True, W, P, flags, alpha, control_dt, noise, 0, L)
        new = tuple.__new__  # Reference(q, v, a) without NamedTuple's Python-level __new__
        for k, (qm, vm, qd, vd, ad) in enumerate(zip(log_qm, log_vm, log_qd, log_vd, log_ad)):
            self.k = k
            t = k * control_dt
            if presampled:
                ref = new(Reference, (qd, vd, ad))
            else:
                ref = reference(t)
                qd[:], vd[:], ad[:] = ref.q, ref.v, ref.a
            if shared:
                u = update(t, qm, vm, ref)
            else:  # fresh copies of the log's rows: a controller that edits its inputs cannot change the log
                u = update(t, qm.copy(), vm.copy(), new(Reference, (qd.copy(), vd.copy(), ad.copy())))
            if type(u) is not np.ndarray or u.dtype != f8 or not u.flags.c_contiguous:
                u = command_array(u, t)
                if u.ndim:  # the kernels' entry points take C-contiguous vectors (a 0-d u is refused below)
                    u = np.ascontiguousarray(u)
            if u.shape != (n,):
                self.bad_command(u, t, k)
            if vectorised:
                b = k % block
                if b == 0:
                    D = _disturbance_block(disturb, k, min(block, N - k), substeps, control_dt, h)
                drow = b * substeps
            elif not no_disturbance:
                D[0] = disturb(t)
            code = step_start(k, u, W, P, flags, L, D, drow)
            if code >= 0:
                self.bad_command(u, t, k)
            if k == 0:
                self.start_diagnostics()
                log_diagnostics = self.diagnostics_logger()
            log_diagnostics(k)
            if width and (k + 1) % chunk == 0:  # the draws of the next step's sensing
                noise = rng.standard_normal((chunk, width))
            row = (k + 1) % chunk if width else 0
            pending = 0.0  # > 0: the step's first segment is integrated and a crossing search starts there
            if one and code == -1:  # the common step: every joint slides, one substep, in two or five calls
                if euler:
                    r = euler_finish(k, N, aba(model, data, Wq, Wv, Wacc), h, W, P, flags, E, alpha, control_dt,
                                     noise, row, L)
                else:
                    stage_at(1, aba(model, data, Wq, Wv, Wacc), h, W, P, flags)
                    stage_at(2, aba(model, data, Wqs, Wv2, Wacc), h, W, P, flags)
                    stage_at(3, aba(model, data, Wqs, Wv3, Wacc), h, W, P, flags)
                    r = rk4_finish(k, N, aba(model, data, Wqs, Wv4, Wacc), h, W, P, flags, E, alpha, control_dt,
                                   noise, row, L)
                if r == -1.0:
                    if bar is not None and k % 1000 == 999:
                        bar.update(1000)
                    continue
                if r < -1.0:
                    self.diverged(k, Wq.copy(), Wv.copy())
                pending = r
            for i in range(substeps):
                if i and not no_disturbance:
                    np.subtract(Wtau, D[drow + i] if vectorised else disturb(t + i * h), out=Wnet)
                # segments between the zero crossings inside the step (Plant._tustin_step)
                remaining = h
                for event in range(budget + 1):
                    mode = 0
                    if pending > 0.0:  # the whole first segment is done: on to its trials
                        s, a1, phase, pending = pending, Wa1, 2, 0.0
                    else:
                        if begin_step(W, P, flags):  # a joint is stuck: solve the holding forces
                            mode = resolve_sticking(W, P, mass(model, data, Wq), nle(model, data, Wq, Wv), inverse)
                            if mode < 0:
                                self.not_positive_definite(k, Wq)
                        if i == 0 and event == 0:
                            log_friction[k] = Wf
                        if mode == 1:  # every joint held: nothing moves
                            break
                        phase = 0 if event < budget else 1
                        # the whole segment, then trials from its start (stage 1 reused from row A1)
                        s, a1 = remaining, (aba(model, data, Wq, Wv, Wacc) if mode == 0 else Wa)
                    while True:
                        if euler:
                            t_next = euler_end(a1, s, W, flags, E, phase)
                        elif mode == 0:  # every joint slides
                            rk4_stage(1, a1, s, W, P, flags)
                            rk4_stage(2, aba(model, data, Wqs, Wv2, Wacc), s, W, P, flags)
                            rk4_stage(3, aba(model, data, Wqs, Wv3, Wacc), s, W, P, flags)
                            t_next = rk4_end(aba(model, data, Wqs, Wv4, Wacc), s, W, flags, E, phase)
                        else:  # some joints held: q̈_S = 0, the rest from M_FF⁻¹ (row A)
                            rk4_stage(1, a1, s, W, P, flags)
                            for stage in (2, 3):
                                if not constrained_stage(W, mass(model, data, Wqs), nle(model, data, Wqs, Wvs),
                                                         inverse):
                                    self.not_positive_definite(k, Wqs)
                                rk4_stage(stage, Wa, s, W, P, flags)
                            if not constrained_stage(W, mass(model, data, Wqs), nle(model, data, Wqs, Wvs),
                                                     inverse):
                                self.not_positive_definite(k, Wqs)
                            t_next = rk4_end(Wa, s, W, flags, E, phase)
                        if t_next <= 0.0:
                            break
                        s, a1, phase = t_next, Wa1, 2
                    if t_next < 0.0:  # committed with the step-end rule
                        break
                    s = s + E[K.E_DELTA]  # the accepted crossing's correction (0 after an iterated search)
                    remaining = remaining - s  # a crossing at s: the next segment starts there
            if end_step(k, N, W, P, flags, alpha, control_dt, noise, row, L) >= 0:
                self.diverged(k, Wq.copy(), Wv.copy())
            if bar is not None and k % 1000 == 999:
                bar.update(1000)


#: Control steps of F_d evaluated at once (:func:`_disturbance_block`).
_DISTURBANCE_BLOCK = 2048


def _vectorised_disturbance(disturb) -> bool:
    """Whether ``disturb`` is a plain :class:`Disturbance` (no user ``function``) that evaluates on an
    array of times (every component broadcasts): then both loops take F_d from
    :func:`_disturbance_block`, a block of steps at a time, rather than one call per step."""
    return type(disturb) is Disturbance and disturb.function is None


def _disturbance_block(disturb, k0: int, steps: int, substeps: int, control_dt: float, h: float) -> np.ndarray:
    """F_d at t = k T + i h for the steps k0 ≤ k < k0 + steps and substeps i, row (k − k0)·substeps + i,
    shape (steps·substeps, n): the same expressions as ``disturb(t)`` (times as the loops form them)."""
    k = np.arange(k0, k0 + steps) * control_dt
    t = k[:, None] + np.arange(substeps) * h if substeps > 1 else k[:, None]
    return np.ascontiguousarray(disturb(t.reshape(-1, 1)), dtype=float)

def _velocity_filter_gain(sensor, control_dt: float) -> float:
    """α of the differenced-velocity low-pass v_f ← v_f + α (raw − v_f) (:meth:`Sensor.filter_gain`)."""
    return sensor.filter_gain(control_dt)
