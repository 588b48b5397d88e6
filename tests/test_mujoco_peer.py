"""The benchmark's MuJoCo peer is the same system as the preset's Pinocchio model (benchmarks/mujoco_peer.py).

MuJoCo is a benchmark-only dependency (the ``bench`` extra): skipped without it.
"""
import copy
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import mujoco_peer  # noqa: E402

from adaptive_rb.presets import load_preset  # noqa: E402


@pytest.fixture(scope="module")
def panda():
    preset = load_preset("panda")
    robot = preset.build_robot()
    return preset, robot, mujoco_peer.urdf_source(preset)


def check_trajectory(peer, robot, ref):
    """200 steps of mj_step under a PD law land where the same semi-implicit Euler on pin.aba lands."""
    rs = [ref(k * 1e-3) for k in range(200)]
    q_ref, v_ref = np.array([r.q for r in rs]), np.array([r.v for r in rs])
    kp, kd = 50.0 * np.ones(robot.nv), 5.0 * np.ones(robot.nv)
    mujoco_peer.mujoco_loop(peer, q_ref, v_ref, kp, kd)
    q, v = q_ref[0].copy(), np.zeros(robot.nv)
    for qr, vr in zip(q_ref, v_ref):
        v = v + 1e-3 * pin.aba(robot.model, robot.data, q, v, kp * (qr - q) + kd * (vr - v))
        q = q + 1e-3 * v
    # round-off only (measured ≤ 3e-17 after 1000 steps); the arm moved, so this compares motion
    np.testing.assert_allclose(peer.data.qpos[peer.qpos_index], q, rtol=0, atol=1e-12)
    assert np.abs(q - q_ref[0]).max() > 1e-3


def test_panda_peer_is_the_same_system(panda, monkeypatch):
    # Both are exact recursive algorithms in double precision: the measured differences are ~1e-15.
    preset, robot, source = panda
    monkeypatch.setattr(mujoco_peer, "urdf_source", lambda p: source)
    peer = mujoco_peer.build_peer(preset, robot, 1e-3)
    assert peer.mass_matrix_rel < 1e-12 and peer.bias_rel < 1e-12
    check_trajectory(peer, robot, preset.build_reference())


def test_two_link_arm_peer_is_the_same_system():
    preset = load_preset("two_link_arm")
    robot = preset.build_robot()
    peer = mujoco_peer.build_peer(preset, robot, 1e-3)
    assert peer.mass_matrix_rel < 1e-12 and peer.bias_rel < 1e-12
    check_trajectory(peer, robot, preset.build_reference())


def test_peer_without_armature_differs(panda, monkeypatch):
    preset, robot, source = panda
    monkeypatch.setattr(mujoco_peer, "urdf_source", lambda p: source)
    peer = mujoco_peer.build_peer(preset, robot, 1e-3)
    bare = copy.copy(robot)  # Pinocchio without the rotors; MuJoCo keeps them
    bare.model = robot.model.copy()
    bare.model.armature = np.zeros(7)
    rel_m, rel_b = mujoco_peer.check_same_system(peer, bare)
    assert rel_m > 0.05 and rel_b < 1e-12  # 0.2 kg·m² of armature against M_ii of about 0.3–1 kg·m²


def test_peer_with_fingers_locked_elsewhere_is_refused(panda, monkeypatch):
    preset, robot, (text, origin, locked) = panda
    moved = {k: v + 0.3 for k, v in locked.items()}  # fingers 0.3 m out: the hand's inertia changes
    monkeypatch.setattr(mujoco_peer, "urdf_source", lambda p: (text, origin, moved))
    with pytest.raises(ValueError, match="panda.*not the same system"):
        mujoco_peer.build_peer(preset, robot, 1e-3)
