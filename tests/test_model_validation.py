"""load_robot refuses physically invalid URDFs, naming the link or joint, the rule and the value."""
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import adaptive_rb as ar
from adaptive_rb import _robot as robot_module
from adaptive_rb.checks import check_physical
from adaptive_rb.cli import main
from adaptive_rb.model import ModelError, ModelWarning, chain_urdf, data_bytes, data_dir

INERTIA = dict(ixx="0.01", iyy="0.01", izz="0.01", ixy="0", ixz="0", iyz="0")
LIMIT = dict(lower="-1", upper="1", effort="10", velocity="3")


def _attrs(d):
    return " ".join(f'{k}="{v}"' for k, v in d.items())


def link(name, mass="1", inertia=None, com="0.1 0 0"):
    if mass is None:
        return f'<link name="{name}"/>'
    return (f'<link name="{name}"><inertial><origin xyz="{com}" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia {_attrs({**INERTIA, **(inertia or {})})}/></inertial></link>')


def joint(name, parent, child, axis="0 0 1", xyz="0 0 0", jtype="revolute", limit=None, extra=""):
    lim = f"<limit {_attrs({**LIMIT, **(limit or {})})}/>" if jtype != "fixed" else ""
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>{lim}{extra}</joint>')


def one_link(**kw):
    """base --j1 (about z)--> l1; keyword args go to the link (mass, inertia) or the joint."""
    lk = {k: kw.pop(k) for k in ("mass", "inertia") if k in kw}
    return f'<robot name="r">{link("base", None)}{joint("j1", "base", "l1", **kw)}{link("l1", **lk)}</robot>'


def load_quietly(source, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelWarning)
        return ar.load_robot(source, **kw)


def test_valid_one_link_loads():
    """The template itself is valid: every refusal below is caused by the one value changed."""
    r = load_quietly(one_link())
    # rotation about z of 1 kg at 0.1 m, izz = 0.01: M = 0.01 + 1 * 0.1² = 0.02
    np.testing.assert_allclose(r.mass_matrix([0.3]), [[0.02]], atol=1e-15)


# ------------------------------------------------------------- inertials (item 6)
@pytest.mark.parametrize("kw, message", [
    (dict(mass="-4.1e60"), r"link 'l1' <inertial> <mass> value= must be >= 0 kg; got '-4.1e60'"),
    (dict(mass="nan"), r"link 'l1' <inertial> <mass> value= must be a finite number; got 'nan'"),
    (dict(inertia={"iyy": "inf"}), r"link 'l1' <inertial> <inertia> iyy= must be a finite number; got 'inf'"),
    (dict(inertia={"ixx": "-0.01"}),
     r"link 'l1' moved by joint 'j1': the inertia about the centre of mass must be positive semidefinite; "
     r"its principal moments are \[-0.01, 0.01, 0.01\]"),
    # every diagonal entry positive, but ixy > sqrt(ixx iyy): eigenvalues -0.01, 0.01, 0.03
    (dict(inertia={"ixy": "0.02"}), r"link 'l1' .*positive semidefinite.*\[-0.01, 0.01, 0.03\]"),
    (dict(axis="0 0 0"), r"joint 'j1' <axis> xyz= must be a nonzero vector; got '0 0 0'"),
])
def test_invalid_inertial_or_axis_is_refused(kw, message):
    with pytest.raises(ModelError, match=message):
        ar.load_robot(one_link(**kw))


def test_triangle_inequality_violation_warns_naming_the_link():
    """izz = 0.05 > ixx + iyy = 0.02: no rigid body has these moments (datasheet URDFs do, so a warning)."""
    with pytest.warns(ModelWarning, match=r"link 'l1' moved by joint 'j1': the principal moments of inertia "
                                          r"\[0.01, 0.01, 0.05\] kg·m² violate the triangle inequality .* by 0.03"):
        ar.load_robot(one_link(inertia={"izz": "0.05"}))


def two_link(m2="1", axis2="0 0 1", m1=None, xyz2="0.3 0 0"):
    return (f'<robot name="r2">{link("base", None)}{joint("j1", "base", "l1")}'
            f'{link("l1", m1) if m1 else link("l1", None)}'
            f'{joint("j2", "l1", "l2", axis=axis2, xyz=xyz2)}{link("l2", m2) if m2 else link("l2", None)}</robot>')


def test_massless_leaf_link_makes_m_singular_and_names_the_joint():
    """j2 moves only the massless l2: M[1, 1] = 0 (a run used to diverge at t = 1 ms with no cause named)."""
    with pytest.raises(ModelError, match=r"M\(q\) is singular at q = .*joint\(s\) 'j2' \(M\[1,1\] = 0\) "
                                         r"moves no mass or inertia"):
        ar.load_robot(two_link(m1="1", m2=None))


def test_massless_leaf_is_fine_with_armature():
    r = load_quietly(two_link(m1="1", m2=None), armature=[0.0, 0.01])
    assert np.linalg.eigvalsh(r.mass_matrix([0.1, 0.2]))[0] > 0


def test_massless_intermediate_link_is_legitimate():
    """l1 has no inertial, but j2 (about x) and j1 (about z) both move l2: M(q) is positive definite."""
    r = load_quietly(two_link(m2="1", axis2="1 0 0"))
    assert r.nv == 2
    assert np.linalg.eigvalsh(r.mass_matrix([0.4, -0.3]))[0] > 1e-4


def test_coaxial_joints_around_a_massless_link_make_m_singular():
    """j1 and j2 both about z through the same point, l1 massless: M = a [[1, 1], [1, 1]], diagonal nonzero."""
    with pytest.raises(ModelError, match=r"smallest eigenvalue of D\^-1/2 M D\^-1/2 .* along joints "
                                         r"'j[12]' \([+-]0.71\), 'j[12]' \([+-]0.71\)"):
        ar.load_robot(two_link(m2="1", xyz2="0 0 0"))


# ------------------------------------------------------------------ limits (item 7)
@pytest.mark.parametrize("limit, message", [
    (dict(lower="1", upper="-1"), r"joint 'j1' <limit> lower= must be <= upper=; got lower = '1', upper = '-1'"),
    (dict(effort="-10"), r"joint 'j1' <limit> effort= must be >= 0 .*got '-10'"),
    (dict(velocity="-3"), r"joint 'j1' <limit> velocity= must be >= 0 .*got '-3'"),
    (dict(lower="nan"), r"joint 'j1' <limit> lower= must be a finite number; got 'nan'"),
])
def test_invalid_limits_are_refused_naming_the_joint(limit, message):
    with pytest.raises(ModelError, match=message):
        ar.load_robot(one_link(limit=limit))


def test_negative_damping_is_refused():
    with pytest.raises(ModelError, match=r"joint 'j1' <dynamics> damping= must be >= 0; got '-0.5'"):
        ar.load_robot(one_link(extra='<dynamics damping="-0.5" friction="0"/>'))


# ------------------------------------------------------------------ energy (item 11)
def test_energy_includes_the_armature_on_negative_axes():
    """The arm's axes are 0 -1 0: Pinocchio's kinetic energy dropped ½ I_a q̇² there (0.01875 J at q̇ = 1)."""
    arm = ar.load_robot("two_link_arm")  # the preset: armature applied
    assert np.all(arm.armature > 0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, v = arm.random_state(rng)
        kinetic = arm.energy(q, v) - arm.energy(q, np.zeros(2))
        # both sides ~1 J, from the same crba M: round-off only
        np.testing.assert_allclose(kinetic, 0.5 * v @ arm.mass_matrix(q) @ v, rtol=1e-12)
        np.testing.assert_allclose(arm.energy(q, np.zeros(2)),
                                   pin.computePotentialEnergy(arm.model, arm.model.createData(), q), rtol=1e-12)


# -------------------------------------------------------------- messages (item 13)
@pytest.mark.parametrize("kw, error, message", [
    (dict(jtype="spherical"), ValueError, r"joint 'j1' has type 'spherical'; URDF joint types are revolute"),
    (dict(axis="nan 0 1"), ModelError, r"joint 'j1' <axis> xyz= must be 3 finite numbers; got 'nan 0 1'"),
    (dict(xyz="inf 0 0"), ModelError, r"joint 'j1' <origin> xyz= must be 3 finite numbers; got 'inf 0 0'"),
    (dict(jtype="planar"), ValueError, r"joint 'j1' of 'r' is a planar joint \(JointModelPlanar"),
])
def test_unsupported_or_non_finite_joint_is_named(kw, error, message):
    with pytest.raises(error, match=message):
        ar.load_robot(one_link(**kw))


def test_missing_xml_path_is_file_not_found(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"URDF file 'robot.xml' does not exist"):
        ar.load_robot("robot.xml")


def test_path_containing_robot_tag_is_a_path(tmp_path):
    weird = tmp_path / "<robot>.urdf"
    with pytest.raises(FileNotFoundError, match=r"URDF file '.*<robot>.urdf' does not exist"):
        ar.load_robot(str(weird))
    with pytest.raises(FileNotFoundError, match=r"<robot name='r'/>"):
        ar.load_robot(Path("<robot name='r'/>"))  # a Path object is always a path
    weird.write_text(one_link())
    assert ar.load_robot(weird).nv == 1


def test_text_bytes_and_prolog():
    text = one_link()
    ref = ar.load_robot(text).mass_matrix([0.2])
    prolog = f'<?xml version="1.0" encoding="utf-8"?>\n<!-- a comment -->\n  {text}'
    np.testing.assert_array_equal(ar.load_robot(prolog).mass_matrix([0.2]), ref)
    np.testing.assert_array_equal(ar.load_robot(text.encode()).mass_matrix([0.2]), ref)
    with pytest.raises(TypeError, match=r"load_robot.source must be a str .* bytes .* os.PathLike .*; got int 5"):
        ar.load_robot(5)


# ------------------------------------------------------------------ memory (item 10)
RSS_PROBE = """
import os, sys
import pinocchio as pin
import adaptive_rb as ar
from adaptive_rb.model import chain_urdf
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
urdf = chain_urdf(120)
ar.load_robot(chain_urdf(2))                      # imports (yourdfpy, ...) before measuring
r0 = rss(); data = pin.buildModelFromXML(urdf).createData(); one = rss() - r0
r0 = rss(); robot = ar.load_robot(urdf); loaded = rss() - r0
print(one, loaded)
"""


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc")
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_one_data_per_robot_until_mass_matrix_derivative():
    """A Data is 32 nv³ bytes (60 MB at nv = 120); the zero-gravity pair used by Ṁ waits for its first call.

    Measured by RSS in a child whose malloc maps every block over 64 kB afresh (so freed
    memory is not reused and RSS counts exactly what was allocated).
    """
    env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "65536"}
    out = subprocess.run([sys.executable, "-c", RSS_PROBE], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-500:]
    one, loaded = (int(x) for x in out.stdout.split())
    assert 0.8 * data_bytes(120) < one < 1.25 * data_bytes(120)   # the estimate of the refusal message
    assert loaded < 1.5 * one, f"load_robot took {loaded / 1e6:.0f} MB, one Data is {one / 1e6:.0f} MB"


def test_lazy_mass_matrix_derivative_is_exact():
    robot = ar.load_robot(chain_urdf(6))
    q, v = np.linspace(-1, 1, 6), np.linspace(0.5, -0.7, 6)
    h = 1e-6
    fd = (robot.mass_matrix(q + h * v) - robot.mass_matrix(q - h * v)) / (2 * h)
    # central difference: O(h²) + round-off/h ≈ 1e-10 on entries of ~0.1 kg·m²
    np.testing.assert_allclose(robot.mass_matrix_derivative(q, v), fd, atol=1e-8)
    np.testing.assert_allclose(robot.mass_matrix_derivative(q, v), fd, atol=1e-8)   # second call, same Data


def test_model_too_large_for_memory_is_refused(monkeypatch):
    monkeypatch.setattr(robot_module, "_memory_bytes", lambda: 50_000_000)   # what Robot reads
    with pytest.raises(ValueError, match=r"nv = 100 joints: one pinocchio.Data takes about 0.0348 GB .* more "
                                         r"than the 0.05 GB of memory here; at most nv ≈ 8\d fits"):
        ar.load_robot(chain_urdf(100))
    assert ar.load_robot(chain_urdf(80)).nv == 80   # 2 x 18 MB fits in 50 MB


# ------------------------------------------------------------ adaptive-rb check
def test_check_physical_on_a_valid_robot():
    r = ar.load_robot(str(data_dir("urdf") / "two_link_arm.urdf"))
    res = check_physical(r, samples=10)
    assert res.ok and res.bodies == 2 and res.min_mass == pytest.approx(0.8) and res.massless == ()
    assert 0.0 < res.mass_matrix_eig < 1.0


@pytest.mark.parametrize("kw, expected", [
    (dict(inertia={"izz": "0.05"}), "violate the triangle inequality"),        # loads with a warning
    (dict(mass="-4.1e60"), "physical consistency FAILED at load: URDF"),       # refused at load
    (dict(limit=dict(lower="1", upper="-1")), "lower= must be <= upper="),   # was a numpy traceback
])
def test_check_command_fails_on_physically_invalid_urdf(tmp_path, capsys, kw, expected):
    path = tmp_path / "bad.urdf"
    path.write_text(one_link(**kw))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        rc = main(["check", str(path), "--samples", "3"])
    out = capsys.readouterr().out
    assert rc == 1
    assert expected in out
    assert "FAILED" in out
