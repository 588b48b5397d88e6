"""The robot model layer: loading, errors, M/C/G against closed forms, Property 3."""
import math
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import adaptive_rb as ar
from adaptive_rb.checks import DEFAULT_TOLERANCE, check_dynamics, skew_residual
from adaptive_rb.model import data_dir
from conftest import cached_robot

# Fixed-base example-robot-data arms made of 1-dof joints (continuous joints are
# loaded as unbounded revolute ones), with the joints to lock (grippers, floating bases).
FIXED_BASE = {
    "ur3": (), "ur5": (), "ur10": (), "panda": ("panda_finger_joint1", "panda_finger_joint2"),
    "talos_arm": (), "kinova": (), "xarm7": (), "z1": (), "double_pendulum": (),
    "double_pendulum_simple": (), "asr_twodof": (), "finger_edu": (), "bravo7_no_ee": (),
    "double_pendulum_continuous": (), "tiago_no_hand": (),
}
# Floating-base robots: checked with the base locked (a fixed-base model at the reference posture).
FLOATING = {"solo12": ("root_joint",), "anymal": ("root_joint",), "go1": ("root_joint",),
}  # so100 is left out: Pinocchio cannot reduce it (two frames named "gripper")
ALL = {**{k: v for k, v in FIXED_BASE.items()}, **FLOATING}
#: the robots of the default test tier (the paper's two, an arm of example-robot-data, one floating base
#: locked); loading and checking every other example robot (Panda included) is in the slow tier
FAST_MODELS = ("xy_table", "two_link_arm", "ur5", "solo12")
MODEL_PARAMS = [pytest.param(r, marks=() if r in FAST_MODELS else pytest.mark.slow)
                for r in ("xy_table", "two_link_arm", *ALL)]


def robot_of(name):
    if name in ("xy_table", "two_link_arm"):
        return cached_robot(name)
    return cached_robot(name, ALL[name])


def random_state(robot, seed):
    return robot.random_state(np.random.default_rng(seed))


# --------------------------------------------------------------- Property 3
@pytest.mark.parametrize("name", MODEL_PARAMS)
@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_mdot_minus_2c_is_skew(name, seed):
    robot = robot_of(name)
    q, v = random_state(robot, seed)
    m_dot = robot.mass_matrix_derivative(q, v)  # from RNEA derivatives, never from C
    c = robot.coriolis_matrix(q, v)
    skew, power = skew_residual(m_dot, c, v)
    # Both sides exact up to round-off (~n·1e-16 relative to max|Ṁ|, max|C|, ‖q̇‖²);
    # see DEFAULT_TOLERANCE for the margin.
    assert skew <= DEFAULT_TOLERANCE, f"{name}: max|N + Nᵀ| relative {skew:.2e}"
    assert power <= DEFAULT_TOLERANCE, f"{name}: |q̇ᵀNq̇| relative {power:.2e}"


@pytest.mark.parametrize("name", MODEL_PARAMS)
def test_coriolis_and_gravity_match_rnea(name):
    """C q̇ + G = rnea(q, q̇, 0): skew-symmetry alone would also pass Cᵀ."""
    robot = robot_of(name)
    for seed in range(5):
        q, v = random_state(robot, seed)
        lhs = robot.coriolis_matrix(q, v) @ v + robot.gravity(q)
        rhs = robot.inverse_dynamics(q, v, np.zeros(robot.nv))
        np.testing.assert_allclose(lhs, rhs, atol=1e-9 * (1 + np.abs(rhs).max()))
        np.testing.assert_allclose(robot.nonlinear_effects(q, v), rhs, atol=1e-9 * (1 + np.abs(rhs).max()))


def test_mass_matrix_derivative_matches_finite_difference(two_link_arm):
    """Ṁ from RNEA derivatives equals a central difference of M along q̇ (O(h²) ≈ 1e-10)."""
    q, v = np.array([0.3, -0.7]), np.array([0.9, -1.4])
    h = 1e-5
    fd = (two_link_arm.mass_matrix(q + h * v) - two_link_arm.mass_matrix(q - h * v)) / (2 * h)
    np.testing.assert_allclose(two_link_arm.mass_matrix_derivative(q, v), fd, atol=1e-8)


def test_check_catches_a_wrong_coriolis_matrix(two_link_arm):
    q, v = np.array([0.4, 1.1]), np.array([1.5, -0.8])
    m_dot = two_link_arm.mass_matrix_derivative(q, v)
    c = two_link_arm.coriolis_matrix(q, v)
    assert skew_residual(m_dot, c, v)[0] < 1e-12
    assert skew_residual(m_dot, 0.5 * c, v)[0] > 1e-3      # a scaled C fails skew-symmetry
    # Cᵀ passes skew-symmetry too (Ṁ = C + Cᵀ): only the RNEA identity exposes it
    assert skew_residual(m_dot, c.T, v)[0] < 1e-12
    tau0 = two_link_arm.inverse_dynamics(q, v, np.zeros(2)) - two_link_arm.gravity(q)
    assert np.max(np.abs(c.T @ v - tau0)) > 1e-3
    np.testing.assert_allclose(c @ v, tau0, atol=1e-12)
    c_bad = c.copy()
    c_bad[0, 1] += 0.01                                     # one perturbed entry
    assert skew_residual(m_dot, c_bad, v)[0] > 1e-3


def test_check_dynamics_reports_small_residuals():
    res = check_dynamics(robot_of("ur5"), samples=10)
    assert res.ok and res.worst < 1e-12


# ------------------------------------------------------------ closed forms
def test_xy_table_closed_form(xy_table):
    """M = diag(m_x + m_y, m_y) + armature, C = 0, G = 0 (horizontal prismatic axes)."""
    root = ET.parse(data_dir("urdf") / "xy_table.urdf").getroot()
    mass = {l.get("name"): float(l.find("inertial/mass").get("value")) for l in root.findall("link")
            if l.find("inertial") is not None}
    mx, my = mass["x_carriage"], mass["y_carriage"]
    robot = ar.load_robot("xy_table")  # the preset: armature applied
    arm = robot.armature
    assert np.all(arm > 0)
    for seed in range(5):
        q, v = random_state(robot, seed)
        np.testing.assert_allclose(robot.mass_matrix(q), np.diag([mx + my, my]) + np.diag(arm), atol=1e-12)
        np.testing.assert_allclose(robot.coriolis_matrix(q, v), 0.0, atol=1e-12)
        np.testing.assert_allclose(robot.gravity(q), 0.0, atol=1e-12)
    np.testing.assert_allclose(xy_table.mass_matrix([0, 0]), np.diag([mx + my, my]), atol=1e-12)


def _arm_parameters():
    root = ET.parse(data_dir("urdf") / "two_link_arm.urdf").getroot()
    links = {l.get("name"): l for l in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}

    def inertial(name):
        el = links[name].find("inertial")
        return (float(el.find("mass").get("value")), float(el.find("origin").get("xyz").split()[0]),
                float(el.find("inertia").get("iyy")))

    m1, c1, i1 = inertial("link1")
    m2, c2, i2 = inertial("link2")
    l1 = float(joints["elbow"].find("origin").get("xyz").split()[0])
    return m1, c1, i1, m2, c2, i2, l1


def test_two_link_arm_closed_form(two_link_arm):
    """M, C, G of a planar 2R arm in a vertical plane, from the URDF's own numbers."""
    m1, c1, i1, m2, c2, i2, l1 = _arm_parameters()
    g = 9.81
    for seed in range(10):
        q, v = random_state(two_link_arm, seed)
        c_2, s_2 = math.cos(q[1]), math.sin(q[1])
        m11 = i1 + m1 * c1**2 + i2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * c_2)
        m12 = i2 + m2 * (c2**2 + l1 * c2 * c_2)
        m22 = i2 + m2 * c2**2
        M = np.array([[m11, m12], [m12, m22]])
        hh = m2 * l1 * c2 * s_2
        C = np.array([[-hh * v[1], -hh * (v[0] + v[1])], [hh * v[0], 0.0]])
        G = np.array([(m1 * c1 + m2 * l1) * g * math.cos(q[0]) + m2 * c2 * g * math.cos(q[0] + q[1]),
                      m2 * c2 * g * math.cos(q[0] + q[1])])
        np.testing.assert_allclose(two_link_arm.mass_matrix(q), M, atol=1e-12)
        np.testing.assert_allclose(two_link_arm.coriolis_matrix(q, v), C, atol=1e-12)
        np.testing.assert_allclose(two_link_arm.gravity(q), G, atol=1e-12)


def test_armature_adds_to_the_diagonal(two_link_arm):
    arm = ar.load_robot(str(data_dir("urdf") / "two_link_arm.urdf"), armature=[0.1, 0.2])
    q = np.array([0.2, 0.5])
    np.testing.assert_allclose(arm.mass_matrix(q) - two_link_arm.mass_matrix(q), np.diag([0.1, 0.2]), atol=1e-14)


def test_forward_and_inverse_dynamics_agree(two_link_arm, rng):
    q, v = random_state(two_link_arm, 3)
    tau = rng.normal(size=2)
    a = two_link_arm.forward_dynamics(q, v, tau)
    np.testing.assert_allclose(two_link_arm.inverse_dynamics(q, v, a), tau, atol=1e-10)


def test_methods_return_fresh_arrays(two_link_arm):
    q = np.array([0.1, 0.2])
    M1 = two_link_arm.mass_matrix(q)
    M1[:] = 0
    assert np.all(np.diag(two_link_arm.mass_matrix(q)) > 0)


# --------------------------------------------------------------- loading
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_sources_urdf_string_path_preset_and_example_robot_data():
    path = data_dir("urdf") / "two_link_arm.urdf"
    from_path = ar.load_robot(str(path))
    from_string = ar.load_robot(path.read_text())
    from_preset = ar.load_robot("two_link_arm")
    q = np.array([0.3, 0.4])
    np.testing.assert_allclose(from_path.mass_matrix(q), from_string.mass_matrix(q))
    assert np.all(from_preset.armature > 0)
    assert from_path.joint_names == ["shoulder", "elbow"]
    panda = ar.load_robot("panda")  # the preset: fingers locked
    assert panda.nv == 7
    assert ar.load_robot("ur5").nv == 6
    assert from_path.limits.effort.tolist() == [10.0, 5.0]
    assert from_path.limits.upper[1] == 2.5


def test_continuous_joints_load_as_unbounded_revolute():
    r = cached_robot("double_pendulum_continuous")
    assert r.nq == r.nv == 2
    assert np.all(np.isinf(r.limits.lower))


@pytest.mark.parametrize("source, message", [
    ("xy_tabel", r"unknown robot 'xy_tabel'; did you mean 'xy_table'\?"),
    ("missing/robot.urdf", r"URDF file 'missing/robot.urdf' does not exist"),
    ("<robot name='r'><link name='a'>", r"XML error at line 1"),
    ("<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='b'/><limit effort='1' velocity='1'/></joint></robot>", r"joint 'j' names child link 'b'"),
    pytest.param("anymal", r"joint 'root_joint' of 'anymal' is a floating base .*lock_joints=\['root_joint'\]",
                 marks=pytest.mark.slow),  # loads ANYmal; a floating joint of a small URDF: test_multi_dof_joint_is_rejected
])
def test_bad_sources_name_the_problem(source, message):
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        ar.load_robot(source)


def test_malformed_file_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='r'>\n  <link name='a'>\n</robot>\n")
    with pytest.raises(ValueError, match=r"bad.urdf.*line 3"):
        ar.load_robot(str(bad))


def test_multi_dof_joint_is_rejected():
    urdf = ("<robot name='r'><link name='a'/><link name='b'><inertial><mass value='1'/>"
            "<inertia ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial></link>"
            "<joint name='ball' type='floating'><parent link='a'/><child link='b'/></joint></robot>")
    with pytest.raises(ValueError, match=r"joint 'ball'.*lock_joints"):
        ar.load_robot(urdf)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_unknown_lock_joint():
    with pytest.raises(ValueError, match=r"unknown joint in lock_joints of 'panda': 'panda_finger'; did you mean"):
        ar.load_robot("panda", lock_joints=["panda_finger"])


@pytest.mark.parametrize("q, message", [
    ([0.0, 0.0, 0.0], r"q must have shape \(2,\) for 'two_link_arm'; got \(3,\)"),
    ([0.0, np.nan], r"q contains NaN at joint 1"),
    ([np.inf, 0.0], r"q contains inf at joint 0"),
])
def test_bad_states(two_link_arm, q, message):
    with pytest.raises(ValueError, match=message):
        two_link_arm.mass_matrix(q)


@pytest.mark.slow  # builds a wheel in an isolated environment
def test_data_files_ship_in_the_wheel(tmp_path):
    """urdf/ and robots/ go inside the built wheel, so a regular install finds them."""
    import zipfile
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                          "-w", str(tmp_path), str(repo)], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {out.stderr[-300:]}")
    wheel = next(tmp_path.glob("adaptive_rb-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for urdf in (repo / "urdf").glob("*.urdf"):
        assert f"adaptive_rb/urdf/{urdf.name}" in names
    for toml in (repo / "robots").glob("*.toml"):
        assert f"adaptive_rb/robots/{toml.name}" in names
    assert "adaptive_rb/py.typed" in names
