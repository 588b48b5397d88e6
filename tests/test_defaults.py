"""adaptive_rb.defaults: a preset for any robot, and its TOML.

Each robot's preset is built back through ``presets._validated`` (the robot is loaded again
from the preset's own robot.source / lock_joints / armature), and the checks run on that
robot: what a user's ``adaptive-rb run`` would simulate.
"""
import functools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb.defaults import DEFAULT_CONTROLLERS, default_preset, derive_defaults, preset_toml
from adaptive_rb.model import chain_urdf, data_dir
from adaptive_rb.presets import _validated

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROBOTS = ["ur5", "ur10", "z1", "panda", "kinova", "xarm7", "double_pendulum", "chain10"]
#: the default tier derives these (an example-robot-data arm, a 2-link, a synthetic 10-link chain); every
#: robot's derivation (tens of seconds each, loading and sampling its model) is in the slow tier
FAST_ROBOTS = ("double_pendulum", "chain10")  # ur5 (3.3 CPU-s to load and validate) in the slow tier
ROBOT_PARAMS = [pytest.param(r, marks=() if r in FAST_ROBOTS else pytest.mark.slow) for r in ROBOTS]
T = np.linspace(0.0, 10.0, 2001)  # the preset's 10 s at 5 ms


@functools.lru_cache(maxsize=None)
def _chain_path() -> str:
    import tempfile

    path = Path(tempfile.mkdtemp(prefix="adaptive_rb_defaults_")) / "chain10.urdf"
    path.write_text(chain_urdf(10))
    return str(path)


@functools.lru_cache(maxsize=None)
def derived(robot: str):
    """(Defaults, Preset built back from its data)."""
    d = derive_defaults(_chain_path() if robot == "chain10" else robot)
    return d, _validated(d.data["name"], Path("/nonexistent/preset.toml"), d.data)


def reference(preset, t=T):
    ref = preset.build_reference()
    return ref.sample(t)


def _urdf(*joints: str, name: str = "test") -> str:
    """A serial chain; each joint string is the inside of its <joint>, each child link 1 kg at 0.25 m along x."""
    parts = [f'<robot name="{name}"><link name="l0"/>']
    for i, body in enumerate(joints, 1):
        jname = body.split('"')[1]
        jtype = body.split('"')[3]
        parts.append(f'<joint name="{jname}" type="{jtype}"><parent link="l{i - 1}"/><child link="l{i}"/>'
                     f'<origin xyz="{0.5 if i > 1 else 0.0} 0 0"/>{body.split(">", 1)[1]}</joint>')
        parts.append(f'<link name="l{i}"><inertial><origin xyz="0.25 0 0"/><mass value="1.0"/>'
                     f'<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-2" iyz="0" izz="1e-2"/></inertial></link>')
    parts.append("</robot>")
    return "".join(parts)


def _write(tmp_path, text, name="robot.urdf") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# --------------------------------------------------------------------- shipped robots
@pytest.mark.parametrize("robot", ROBOT_PARAMS)
def test_preset_validates_builds_and_has_no_gains(robot):
    d, preset = derived(robot)
    assert preset.n_joints == len(np.atleast_1d(d.data["reference"]["offset"]))
    assert d.data["controllers"] == {c: {} for c in DEFAULT_CONTROLLERS}
    plant = preset.build_plant()
    assert plant.robot.nv == preset.n_joints
    src = d.data["robot"]["source"]
    assert src == robot or (robot == "chain10" and Path(src).is_absolute() and Path(src).is_file())


@pytest.mark.parametrize("robot", ROBOT_PARAMS)
def test_gravity_along_the_reference_stays_within_half_the_effort(robot):
    d, preset = derived(robot)
    r = preset.build_robot()
    q = reference(preset).q
    g = np.array([np.abs(r.gravity(qi)) for qi in q])
    # against the URDF limit where there is one, else the effort scale the preset derived
    effort = np.where(np.isfinite(r.limits.effort), r.limits.effort, d.effort_scale)
    assert np.max(g / effort) <= 0.5 + 1e-9, (robot, d.posture, np.max(g / effort, axis=0))
    limit = np.broadcast_to(preset.section("plant", "saturation").get("limit", np.inf), (r.nv,))
    assert np.all(g <= 0.5 * limit + 1e-9)


@pytest.mark.parametrize("robot", ROBOT_PARAMS)
def test_reference_stays_inside_joint_and_velocity_limits(robot):
    d, preset = derived(robot)
    r = preset.build_robot()
    ref = reference(preset)
    lo, hi = r.limits.lower, r.limits.upper
    bounded = lo < hi  # lower >= upper (double_pendulum's 0, 0) is read as unbounded
    assert np.all(ref.q[:, bounded] >= lo[bounded]) and np.all(ref.q[:, bounded] <= hi[bounded])
    assert np.all(np.abs(ref.v) <= 0.5 * r.limits.velocity + 1e-12)
    amp = np.asarray(d.data["reference"]["amplitude"])
    assert np.all(amp > 0) and np.all(amp <= 0.3)
    assert np.all(amp[~np.isfinite(hi - lo) | ~bounded] == 0.3)  # unbounded joints: the cap
    # the whole torque the reference needs stays below the effort limits (saturation is not the plan)
    assert d.torque_ratio < 1.0


@pytest.mark.parametrize("robot", ROBOT_PARAMS)
def test_toml_round_trips_to_the_same_dict(robot):
    d, _ = derived(robot)
    assert tomllib.loads(d.toml()) == d.data
    assert tomllib.loads(preset_toml(d.data)) == d.data


@pytest.mark.slow  # derives the Panda and Z1 presets (test_gripper_lock_can_be_overridden_... stays fast)
def test_fingers_are_locked_by_default():
    d, preset = derived("panda")
    assert d.data["robot"]["lock_joints"] == ["panda_finger_joint1", "panda_finger_joint2"]
    assert preset.n_joints == 7
    d, _ = derived("z1")
    assert d.data["robot"]["lock_joints"] == ["jointGripper"]


def test_double_pendulum_without_limits_takes_an_effort_scale_from_gravity():
    d, preset = derived("double_pendulum")
    r = preset.build_robot()
    assert not np.any(np.isfinite(r.limits.effort))
    assert "saturation" not in d.data["plant"]
    # 2 max|G| + 10 s^-2 max M_ii: link 1 carries both links' gravity
    assert d.effort_scale[0] > d.effort_scale[1] > 0
    np.testing.assert_allclose(d.data["plant"]["friction"]["coulomb"], 0.01 * d.effort_scale, rtol=1e-3)
    np.testing.assert_allclose(d.data["plant"]["friction"]["viscous"], r.model.damping)  # URDF damping 0.05


# -------------------------------------------------------------------- small URDFs
def test_urdf_dynamics_values_are_used_where_present(tmp_path):
    path = _write(tmp_path, _urdf(
        '<joint name="a" type="revolute"><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="20" velocity="3"/>'
        '<dynamics damping="0.7" friction="0.4"/>',
        '<joint name="b" type="revolute"><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="20" velocity="3"/>'))
    f = default_preset(path)["plant"]["friction"]
    assert f["coulomb"] == [0.4, 0.2]      # URDF friction; else 1 % of 20 N·m
    assert f["static"] == [0.6, 0.3]       # 1.5 × Coulomb
    assert f["viscous"] == [0.7, 0.1]      # URDF damping; else 0.5 % of 20 N·m per rad/s


def test_mid_range_over_the_gravity_budget_moves_the_posture(tmp_path):
    # one link, 1 kg at 0.25 m, horizontal at mid-range: |G| = 2.45 N·m = 61 % of the 4 N·m limit
    path = _write(tmp_path, _urdf('<joint name="a" type="revolute"><axis xyz="0 1 0"/>'
                                  '<limit lower="-1.5" upper="1.5" effort="4" velocity="3"/>'))
    d = derive_defaults(path)
    assert d.posture not in ("mid-range", "neutral")
    _, preset = d, _validated("p", Path(path), d.data)
    r = preset.build_robot()
    assert abs(r.gravity([0.0])[0]) / 4.0 > 0.5           # the mid-range would have failed
    g = np.array([abs(r.gravity(q)[0]) for q in reference(preset).q])
    assert g.max() / 4.0 <= 0.5 and math.isclose(g.max() / 4.0, d.gravity_ratio, rel_tol=0.02)


def test_a_robot_too_weak_to_hold_itself_is_refused(tmp_path):
    path = _write(tmp_path, _urdf('<joint name="a" type="revolute"><axis xyz="0 1 0"/>'
                                  '<limit lower="-0.5" upper="0.5" effort="1" velocity="3"/>'))
    with pytest.raises(ValueError, match=r"gravity exceeds the effort limits .*max \|G\|/effort = \d"):
        default_preset(path)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_gripper_lock_can_be_overridden_and_prismatic_units(tmp_path):
    path = _write(tmp_path, _urdf(
        '<joint name="lift" type="prismatic"><axis xyz="0 0 1"/>'
        '<limit lower="0" upper="0.2" effort="100" velocity="1"/>',
        '<joint name="gripper_slide" type="prismatic"><axis xyz="1 0 0"/>'
        '<limit lower="0" upper="0.04" effort="10" velocity="0.1"/>'))
    data = default_preset(path)
    assert data["robot"]["lock_joints"] == ["gripper_slide"]
    assert data["plant"]["sensor"]["resolution"] == 1e-6          # 1 µm, not 2π/2^18
    assert data["plant"]["friction"]["stribeck_velocity"] == 2e-3
    assert data["reference"]["amplitude"] == [0.02]                # 10 % of 0.2 m (≤ the 0.05 m cap)
    both = default_preset(path, lock_joints=[])
    assert both["robot"]["lock_joints"] == [] and len(both["reference"]["offset"]) == 2


def test_slow_joints_get_a_smaller_amplitude(tmp_path):
    path = _write(tmp_path, _urdf('<joint name="a" type="revolute"><axis xyz="0 0 1"/>'
                                  '<limit lower="-3" upper="3" effort="10" velocity="0.05"/>'))
    ref = default_preset(path)["reference"]
    assert ref["amplitude"][0] * ref["frequency"][0] <= 0.5 * 0.05 < 0.3 * ref["frequency"][0]


def test_a_shipped_preset_name_gives_its_urdf_not_its_values():
    data = default_preset("two_link_arm")
    assert data["robot"]["source"] == str((data_dir("urdf") / "two_link_arm.urdf").resolve())
    assert data["robot"]["armature"] == [0.01, 0.005]   # 1e-3 s² × the 10 and 5 N·m limits, not the preset's


def test_bad_sources_are_refused(tmp_path):
    with pytest.raises(ValueError, match="not URDF text|got URDF text"):
        default_preset(chain_urdf(2))
    with pytest.raises(ValueError, match="ur55.*did you mean"):
        default_preset("ur55")
    with pytest.raises(FileNotFoundError, match="missing.urdf"):
        default_preset(str(tmp_path / "missing.urdf"))
    other = tmp_path / "robot.xml"
    other.write_text(chain_urdf(2))
    assert default_preset(str(other))["robot"]["source"] == str(other.resolve())
    other.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'></robot>")
    with pytest.raises(ValueError, match=r"malformed URDF .*robot\.xml"):
        default_preset(str(other))


# ------------------------------------------------------------------------ TOML writer
def test_toml_writer_round_trips_awkward_values():
    data = {"name": 'a "q" \\ \n\t é 🙂 \x7f \x01', "top": 3,
            "t": {"x y": 1, "empty": {}, "f": [1e-300, -0.0, float("inf"), 5e20, 0.1 + 0.2], "b": True,
                  "m": [[1.0, 2.0], [3.0, 4.0]], "s": ["a", "b"], "deep": {"er": {"est": 1.5}}}}
    text = preset_toml(data, header="two\nlines", comments={"t.f": "floats", "t": "a table"})
    assert text.startswith("# two\n# lines\n")
    back = tomllib.loads(text)
    assert back == data
    assert repr(back["t"]["f"][4]) == repr(0.1 + 0.2)   # shortest round-trip repr, no digits lost


def test_toml_writer_refuses_nan_and_unknown_types():
    with pytest.raises(ValueError, match=r"plant\.x\[1\] is NaN"):
        preset_toml({"plant": {"x": [1.0, float("nan")]}})
    with pytest.raises(TypeError, match="a.b has unsupported type"):
        preset_toml({"a": {"b": object()}})


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_a_long_coupled_chain_gets_a_reference_within_the_torque_budget_and_the_slowest_mode(tmp_path):
    # chain_urdf(30): the rule's ω_k = 0.5..2.4 rad/s needs 3.4x the effort at joint 1 and its slowest mode
    # (μ = 3e-4, r = 0.09/s) would lag 5.7 % of the amplitude; both rules lower the frequencies
    from adaptive_rb.scaling import model_scale, slowest_mode_lag

    d = derive_defaults(_write(tmp_path, chain_urdf(30), "chain30.urdf"))
    assert d.frequency_scale < 0.2 and d.amplitude_scale == 1.0
    assert d.torque_ratio <= 0.8
    preset = _validated(d.data["name"], Path("/nonexistent/preset.toml"), d.data)
    ref, robot = preset.build_reference(), preset.build_plant().robot
    r = reference(preset)
    need = max(np.max(np.abs(robot.inverse_dynamics(q, v, a)) / robot.limits.effort) for q, v, a in zip(r.q, r.v, r.a))
    assert need <= 0.8  # RNEA alone along the written reference, with the preset's own armature
    scale = model_scale(robot, 1e-3, reference=ref)
    lag, rate = slowest_mode_lag(scale, max(d.data["reference"]["frequency"]))
    assert lag <= 0.02 + 1e-6 and rate < 0.2
    assert any("slowest mode" in note and "lag" in note for note in d.notes)
    assert any("needs 3.4" in note for note in d.notes)
    np.testing.assert_allclose(d.data["simulation"]["v0"], ref(0.0).v, rtol=1e-5)  # the run starts on the reference


@pytest.mark.parametrize("robot", [pytest.param("panda", marks=pytest.mark.slow), "chain10"])
def test_robots_within_both_budgets_keep_the_rule_frequencies(robot):
    d, _ = derived(robot)
    assert d.frequency_scale == 1.0 and d.amplitude_scale == 1.0
    assert d.data["reference"]["frequency"] == _sig_list(0.5 * (1 + 0.13 * np.arange(len(d.data["reference"]["frequency"]))))


def _sig_list(x):
    return [float(f"{v:.4g}") for v in x]
