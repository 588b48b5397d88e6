"""MuJoCo as a peer: a preset's robot imported into MuJoCo, checked to be the same system, and its Python loop timed.

    python benchmarks/mujoco_peer.py [PRESET ...]    # the M(q)/bias check and Euler steps/s per preset

The preset's URDF (its file, or example-robot-data's) is handed to ``mujoco.MjModel.from_xml_string``
with every ``<visual>``/``<collision>`` removed (no meshes to find, no contacts), the preset's locked
joints made ``fixed`` at the posture adaptive_rb locks them at, and a ``<mujoco><compiler>`` block
(``discardvisual``, ``fusestatic="false"``, ``balanceinertia="false"``, ``inertiafromgeom="false"``: the
URDF's ``<inertial>`` is used as written). The model then gets Pinocchio's armature (``dof_armature``),
its gravity, no joint damping, friction loss or stiffness, constraints disabled (the URDF's joint
limits would otherwise push back; the Pinocchio loop has none), the chosen integrator and ``dt``.

:func:`check_same_system` compares MuJoCo's M(q) (``mj_fullM``) and bias forces (``qfrc_bias``) with
Pinocchio's ``crba`` and ``nonLinearEffects`` at seeded random states; :func:`build_peer` refuses a
model whose largest relative difference exceeds ``SAME_SYSTEM_TOL``, so a timed column is always the
same robot. ``mujoco`` is a benchmark-only dependency (``pip install adaptive_rb[bench]``);
:data:`MISSING` is the note printed when it is absent.
"""
from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

#: Largest relative difference in M(q) or the bias forces accepted as "the same system". Both engines
#: are exact recursive algorithms in double precision; the measured differences are ~1e-15..1e-12, and the
#: URDF's inertias pass through MuJoCo's principal-axis decomposition (eigen-solve round-off).
SAME_SYSTEM_TOL = 1e-6

MISSING = ("MuJoCo column skipped: the 'mujoco' package is not installed "
           "(pip install 'adaptive_rb[bench]' or pip install mujoco)")


def available() -> bool:
    """Whether ``import mujoco`` works."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class Peer:
    """A preset's robot in MuJoCo, with the joint map to Pinocchio.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    qpos_index, dof_index : ndarray of int, shape (n,)
        MuJoCo's qpos / dof address of Pinocchio's joint i (``mj[qpos_index] = pin``).
    mass_matrix_rel, bias_rel : float
        Largest relative difference to Pinocchio found by :func:`check_same_system`.
    """
    model: object
    data: object
    qpos_index: np.ndarray
    dof_index: np.ndarray
    mass_matrix_rel: float = float("nan")
    bias_rel: float = float("nan")


def urdf_source(preset) -> tuple[str, str, dict[str, float]]:
    """The preset's URDF text, where it came from, and ``{locked joint: value}`` (rad or m).

    Locked joints take the value adaptive_rb locks them at (:func:`adaptive_rb.model.load_example_robot`:
    example-robot-data's reference posture, else 0); the same-system check catches any disagreement.
    """
    from pathlib import Path

    import pinocchio as pin

    source = preset.robot_source()
    lock = list(preset.section("robot").get("lock_joints") or [])
    if source.endswith((".urdf", ".xml")) or "/" in source:
        path = Path(source)
        q_ref = None
    else:
        from example_robot_data import robots_loader

        loader = robots_loader.ROBOTS[source]()  # builds the robot: its q0 is erd.load(source).q0
        path = Path(loader.df_path)
        q_ref = np.array(loader.robot.q0) if lock else None
    text = path.read_text()
    locked = {}
    if lock:
        full = pin.buildModelFromXML(text)
        if q_ref is None or q_ref.shape != (full.nq,):
            q_ref = pin.neutral(full)
        for name in lock:
            j = full.getJointId(name)
            if j >= full.njoints:
                raise ValueError(f"preset {preset.name!r}: robot.lock_joints names {name!r}, which is not a joint "
                                 f"of {str(path)!r}")
            locked[name] = float(q_ref[full.joints[j].idx_q])
    return text, str(path), locked


def _fix_joint(joint: ET.Element, value: float, origin: str) -> None:
    """Turn a revolute/prismatic ``joint`` into a fixed one at ``value`` (origin ∘ joint motion)."""
    import pinocchio as pin

    jtype, name = joint.get("type"), joint.get("name")
    o = joint.find("origin")
    xyz = np.array([float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
    rpy = np.array([float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()])
    ax = joint.find("axis")
    axis = np.array([float(x) for x in (ax.get("xyz", "1 0 0") if ax is not None else "1 0 0").split()])
    axis = axis / np.linalg.norm(axis)
    if jtype == "prismatic":
        motion = pin.SE3(np.eye(3), axis * value)
    elif jtype in ("revolute", "continuous"):
        motion = pin.SE3(pin.exp3(axis * value), np.zeros(3))
    else:
        raise ValueError(f"URDF {origin}: locked joint {name!r} is of type {jtype!r}; only revolute, continuous "
                         f"and prismatic joints can be locked for the MuJoCo peer")
    placed = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz) * motion
    if o is None:
        o = ET.SubElement(joint, "origin")
    o.set("xyz", " ".join(repr(float(x)) for x in placed.translation))
    o.set("rpy", " ".join(repr(float(x)) for x in pin.rpy.matrixToRpy(placed.rotation)))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "dynamics", "mimic", "calibration", "safety_controller"):
        for el in joint.findall(tag):
            joint.remove(el)


def mujoco_urdf(text: str, locked: dict[str, float], origin: str = "<string>") -> str:
    """URDF text for MuJoCo: geometry stripped, ``locked`` joints fixed, a ``<mujoco><compiler>`` block."""
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    for el in root.findall("mujoco"):
        root.remove(el)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name, value in locked.items():
        if name not in joints:
            raise ValueError(f"URDF {origin}: locked joint {name!r} is not a <joint> of the file")
        _fix_joint(joints[name], value, origin)
    for j in root.findall("joint"):  # mimic couplings become equality constraints in MuJoCo; Pinocchio's are locked
        for el in j.findall("mimic"):
            j.remove(el)
    mj = ET.Element("mujoco")
    ET.SubElement(mj, "compiler", discardvisual="true", fusestatic="false", balanceinertia="false",
                  inertiafromgeom="false", angle="radian", autolimits="true")
    root.insert(0, mj)
    return ET.tostring(root, encoding="unicode")


def build_peer(preset, robot, dt: float, integrator: str = "euler", check: bool = True) -> Peer:
    """The preset's robot in MuJoCo with ``robot``'s armature and gravity, no damping, friction or limits.

    Parameters
    ----------
    preset : adaptive_rb.presets.Preset
    robot : adaptive_rb.model.Robot
        The Pinocchio model it must equal (``preset.build_robot()``).
    dt : float
        Time step, s.
    integrator : {"euler", "rk4"}
        MuJoCo's semi-implicit Euler (``mjINT_EULER``; with no damping, v⁺ = v + h a, q⁺ = q + h v⁺) or RK4.
    check : bool
        Run :func:`check_same_system` and refuse a model that differs by more than ``SAME_SYSTEM_TOL``.

    Raises
    ------
    ValueError
        Joints that do not match Pinocchio's by name and type, or M(q)/bias differences above the tolerance.
    """
    import mujoco

    text, origin, locked = urdf_source(preset)
    model = mujoco.MjModel.from_xml_string(mujoco_urdf(text, locked, origin))
    pm = robot.model
    names = [pm.names[i] for i in range(1, pm.njoints)]
    mj_names = [model.joint(i).name for i in range(model.njnt)]
    if sorted(mj_names) != sorted(names):
        raise ValueError(f"MuJoCo peer of {preset.name!r}: MuJoCo's joints {mj_names} are not Pinocchio's {names}")
    qpos_index = np.array([model.jnt_qposadr[model.joint(nm).id] for nm in names])
    dof_index = np.array([model.jnt_dofadr[model.joint(nm).id] for nm in names])
    if model.nq != len(names) or model.nv != len(names):
        raise ValueError(f"MuJoCo peer of {preset.name!r}: nq = {model.nq}, nv = {model.nv}; expected "
                         f"{len(names)} one-dof joints")
    model.dof_armature[dof_index] = np.asarray(pm.armature, dtype=float)
    model.dof_damping[:] = 0.0
    model.dof_frictionloss[:] = 0.0
    model.jnt_stiffness[:] = 0.0
    model.opt.gravity[:] = pm.gravity.linear
    model.opt.timestep = dt
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if integrator == "euler":
        model.opt.integrator = int(mujoco.mjtIntegrator.mjINT_EULER)
    elif integrator == "rk4":
        model.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
    else:
        raise ValueError(f"build_peer.integrator must be 'euler' or 'rk4'; got {integrator!r}")
    peer = Peer(model, mujoco.MjData(model), qpos_index, dof_index)
    if check:
        peer.mass_matrix_rel, peer.bias_rel = check_same_system(peer, robot)
        worst = max(peer.mass_matrix_rel, peer.bias_rel)
        if not worst <= SAME_SYSTEM_TOL:
            raise ValueError(f"MuJoCo peer of {preset.name!r} is not the same system as Pinocchio's: max relative "
                             f"difference in M(q) {peer.mass_matrix_rel:.3g}, in the bias forces {peer.bias_rel:.3g} "
                             f"(must be <= {SAME_SYSTEM_TOL:g})")
    return peer


def _full_mass_matrix(m, d, out: np.ndarray) -> None:
    """Dense M(q) into ``out`` (MuJoCo >= 3.3 takes ``(m, d, dst)``, older releases ``(m, dst, d.qM)``)."""
    import mujoco

    try:
        mujoco.mj_fullM(m, d, out)
    except TypeError:
        mujoco.mj_fullM(m, out, d.qM)


def check_same_system(peer: Peer, robot, samples: int = 5, seed: int = 0) -> tuple[float, float]:
    """Largest relative difference of MuJoCo's M(q) and bias forces to Pinocchio's at seeded random states.

    Returns ``(max_k ‖M_mj − M_pin‖_max / ‖M_pin‖_max, max_k ‖b_mj − b_pin‖_∞ / ‖b_pin‖_∞)`` over ``samples``
    states from ``robot.random_state`` (inside the joint limits, |v| ≤ 2), where b = C(q, v) v + g(q)
    (``qfrc_bias`` vs ``nonLinearEffects``) and M includes the armature on both sides.
    """
    import mujoco
    import pinocchio as pin

    m, d = peer.model, peer.data
    pm, pd = robot.model, robot.model.createData()
    rng = np.random.default_rng(seed)
    rel_m = rel_b = 0.0
    full = np.zeros((m.nv, m.nv))
    for _ in range(samples):
        q, v = robot.random_state(rng)
        d.qpos[peer.qpos_index] = q
        d.qvel[peer.dof_index] = v
        mujoco.mj_forward(m, d)
        _full_mass_matrix(m, d, full)
        M_mj = full[np.ix_(peer.dof_index, peer.dof_index)]
        b_mj = d.qfrc_bias[peer.dof_index]
        M = pin.crba(pm, pd, q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.nonLinearEffects(pm, pd, q, v)
        rel_m = max(rel_m, float(np.abs(M_mj - M).max() / np.abs(M).max()))
        rel_b = max(rel_b, float(np.abs(b_mj - b).max() / max(np.abs(b).max(), 1e-300)))
    mujoco.mj_resetData(m, d)
    return rel_m, rel_b


def mujoco_loop(peer: Peer, q_ref: np.ndarray, v_ref: np.ndarray, kp, kd) -> float:
    """Seconds for ``len(q_ref)`` steps of ``mj_step`` with an inline PD law on a precomputed reference.

    Parameters
    ----------
    q_ref, v_ref : ndarray, shape (steps, n)
        Reference position (rad or m) and velocity at t = k dt, in Pinocchio's joint order.
    kp, kd : float or ndarray, shape (n,)
        PD gains, N·m/rad and N·m·s/rad (N/m, N·s/m for prismatic joints).
    """
    import mujoco

    m, d = peer.model, peer.data
    mujoco.mj_resetData(m, d)
    qr = np.zeros_like(q_ref)
    vr = np.zeros_like(v_ref)
    qr[:, peer.qpos_index] = q_ref
    vr[:, peer.dof_index] = v_ref
    kp_mj = np.zeros(m.nv)
    kd_mj = np.zeros(m.nv)
    kp_mj[peer.dof_index] = kp
    kd_mj[peer.dof_index] = kd
    d.qpos[:] = qr[0]
    qpos, qvel, qfrc = d.qpos, d.qvel, d.qfrc_applied  # views into MjData: mj_step updates them in place
    step = mujoco.mj_step
    rows = list(zip(qr, vr))
    t0 = time.perf_counter()
    for qk, vk in rows:
        qfrc[:] = kp_mj * (qk - qpos) + kd_mj * (vk - qvel)
        step(m, d)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(d.qpos)):
        raise RuntimeError("MuJoCo loop diverged; its cost per step is not a figure")
    return elapsed


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from adaptive_rb.presets import load_preset

    if not available():
        print(MISSING)
        raise SystemExit(0)
    for name in sys.argv[1:] or ["xy_table", "two_link_arm", "ur5", "panda"]:
        preset = load_preset(name)
        robot = preset.build_robot()
        dt = float(preset.simulation["control_dt"])
        peer = build_peer(preset, robot, dt)
        ref = preset.build_reference()
        steps = 2000
        rs = [ref(k * dt) for k in range(steps)]
        q_ref, v_ref = np.array([r.q for r in rs]), np.array([r.v for r in rs])
        gains = preset.gains("pd")
        kp = np.asarray(gains.get("kp", 100.0), dtype=float) * np.ones(robot.nv)
        kd = np.asarray(gains.get("kd", 20.0), dtype=float) * np.ones(robot.nv)
        wall = mujoco_loop(peer, q_ref, v_ref, kp, kd)
        print(f"{name}: max rel. diff M(q) {peer.mass_matrix_rel:.2e}, bias {peer.bias_rel:.2e}; "
              f"mj_step + PD (Euler) {steps / wall:,.0f} steps/s")
