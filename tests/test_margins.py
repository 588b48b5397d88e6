"""The margins study: the lockstep search, the absolute criterion and its window."""
import math

import numpy as np
import pytest

from adaptive_rb import margins as M
from adaptive_rb.presets import load_preset


def _cfg(**kw):
    return {"probes": 4, "rounds": 3, "max_delay_periods": 20.0, "control_dt": 1e-3, "min_resonance": 2.0,
            "max_resonance": 1000.0, "rms_factor": 2.0, "saturation_fraction": 0.01, "damping_ratio": 0.05,
            "encoder": "motor", **kw}


def _row(value, rms=(1.0, 1.0), funnel=(0, 0), saturated=(0.0, 0.0), diverged=False):
    return {"value": value, "diverged": diverged, "message": "", "rms_error": list(rms),
            "funnel_violations": list(funnel), "saturated": list(saturated), "substeps": 1}


def _fake_batches(delay_limit, resonance_limit, calls):
    """_run_tasks stand-in: a run passes below ``delay_limit`` s of delay and above ``resonance_limit`` Hz."""
    def run(tasks, pool):
        out = []
        for t in tasks:
            calls.append((t["kind"], {c: list(v) for c, v in t["rows"].items()}))
            res = {}
            for c, values in t["rows"].items():
                res[c] = []
                for v in values:
                    if v is None:
                        res[c].append(_row(None))
                    elif t["kind"] == "delay":
                        res[c].append(_row(v, rms=(1.0, 1.5 if v <= delay_limit[c] else 9.0)))
                    else:
                        res[c].append(_row(v, funnel=(0, 0 if v >= resonance_limit[c] else 3)))
            out.append(res)
        return out
    return run


def test_the_lockstep_search_brackets_each_controllers_threshold(monkeypatch):
    cfg = _cfg()
    limits_d = {"a": 3.3e-3, "b": 11.7e-3}
    limits_f = {"a": 47.0, "b": 310.0}
    calls = []
    monkeypatch.setattr(M, "_run_tasks", _fake_batches(limits_d, limits_f, calls))
    out = M._search({}, ["a", "b"], cfg, np.zeros(2), 1, None)
    P, R = cfg["probes"], cfg["rounds"]
    assert len(calls) == 2 * R  # one delay batch and one resonance batch a round, every controller in each
    assert all(set(rows) == {"a", "b"} for _, rows in calls)
    for c in ("a", "b"):
        d, f = out[c]["delay"], out[c]["resonance"]
        assert d["bound"] == f["bound"] == "bracketed"
        assert d["margin_s"] <= limits_d[c] < d["first_failing_s"]
        # round 1 spaces the range by 1/P, each later round the bracket by 1/(P + 1)
        width = 20e-3 / P / (P + 1) ** (R - 1)
        assert d["first_failing_s"] - d["margin_s"] == pytest.approx(width, rel=1e-9)
        assert f["last_failing_hz"] < limits_f[c] <= f["margin_hz"]
        ratio = (1000.0 / 2.0) ** (1 / (P - 1) / (P + 1) ** (R - 1))
        assert f["margin_hz"] / f["last_failing_hz"] == pytest.approx(ratio, rel=1e-9)
        assert len(d["tried"]) == len(f["tried"]) == P * R
        assert d["margin_periods"] == pytest.approx(d["margin_s"] / 1e-3)


def test_ends_of_the_range_and_a_failing_nominal_end_the_search(monkeypatch):
    calls = []
    monkeypatch.setattr(M, "_run_tasks", _fake_batches({"a": 1.0}, {"a": 1e4}, calls))
    out = M._search({}, ["a"], _cfg(), np.zeros(2), 1, None)
    assert out["a"]["delay"]["bound"] == "at_least" and out["a"]["delay"]["margin_s"] == pytest.approx(20e-3)
    assert out["a"]["resonance"]["bound"] == "above_range"
    assert len(calls) == 2  # both decided in round 1: no more batches
    calls.clear()
    monkeypatch.setattr(M, "_run_tasks", _fake_batches({"a": 1.0}, {"a": 0.1}, calls))
    assert M._search({}, ["a"], _cfg(), np.zeros(2), 1, None)["a"]["resonance"]["bound"] == "at_most"

    def diverging(tasks, pool):
        return [{"a": [_row(v, diverged=True) for v in t["rows"]["a"]]} for t in tasks]
    monkeypatch.setattr(M, "_run_tasks", diverging)
    out = M._search({}, ["a"], _cfg(), np.zeros(2), 1, None)
    assert out["a"]["delay"]["bound"] == out["a"]["resonance"]["bound"] == "fails_nominal"
    assert out["a"]["nominal"]["why"] == "diverged"


def test_the_criterion_fails_on_divergence_funnel_saturation_and_rms_with_a_floor():
    cfg = _cfg()
    nominal = _row(None, rms=(1e-6, 1e-9))
    floor = np.array([0.0, 1e-7 / math.sqrt(12)])
    assert M._verdict(_row(1, rms=(2e-6, 5e-8)), nominal, floor, cfg) == (True, "")  # y within 2x the floor
    assert M._verdict(_row(1, rms=(2.01e-6, 5e-8)), nominal, floor, cfg) == (False, "RMS above the bound")
    assert M._verdict(_row(1, rms=(1e-6, 6e-8)), nominal, floor, cfg) == (False, "RMS above the bound")
    assert M._verdict(_row(1, funnel=(0, 1)), None, floor, cfg) == (False, "left its funnel")
    assert M._verdict(_row(1, saturated=(0.0, 0.011)), None, floor, cfg) == (False, "saturated")
    assert M._verdict(_row(1, saturated=(0.01, 0.0)), None, floor, cfg) == (True, "")
    assert M._verdict(_row(1, diverged=True), None, floor, cfg) == (False, "diverged")
    assert M._verdict(_row(1, rms=(np.nan, 1.0)), None, floor, cfg) == (False, "no finite RMS")


def test_the_window_holds_three_reversals_of_every_joint():
    # XY: q_d = 2 sin(0.2 t), 2 sin(0.25 t) mm; reversals at (2k + 1) π / (2 ω); transient 2 s
    third_x = 5 * math.pi / (2 * 0.2)   # 39.27 s (its first, π/0.4 = 7.85 s, is after the transient)
    third_y = 5 * math.pi / (2 * 0.25)  # 31.42 s
    assert M.window(load_preset("xy_table")) == math.ceil(max(third_x, third_y))
    assert M.window(load_preset("two_link_arm")) == math.ceil(5 * math.pi / (2 * 0.4))  # 19.63 s
    assert M.window(load_preset("xy_table"), reversals=1) == math.ceil(math.pi / (2 * 0.2))
    with pytest.raises(ValueError, match=r"joint 0 .* reverses 2 times in 30 s .* fewer than reversals = 3"):
        M.window(load_preset("xy_table"), limit=30.0)


def test_a_probe_batch_row_is_the_single_run_of_its_plant():
    """The batch's figures of a delay and a resonance candidate are those of the single run (1e-9 relative:
    the RMS of runs that agree to 1e-12, tests/test_batch_drive.py)."""
    from adaptive_rb.metrics import rms_error
    from adaptive_rb.simulate import simulate

    preset = load_preset("two_link_arm")
    cfg = {**_cfg(), "duration": 0.4, "transient": 0.1}
    base = {"preset": "two_link_arm", "overrides": [], "allow_import": []}
    sim = preset.simulation
    for kind, value in (("delay", 1.6e-3), ("resonance", 40.0)):
        got = M._probe_batch({**base, "kind": kind, "rows": {"pd": [value]}, "settings": cfg})["pd"][0]
        plants, substeps = M._plants_of(preset, kind, [value], cfg)
        res = simulate(plants[0], preset.build_controller("pd"), preset.build_reference(), cfg["duration"],
                       control_dt=sim["control_dt"], substeps=substeps, progress=False, compiled=False)
        np.testing.assert_allclose(got["rms_error"], rms_error(res, cfg["transient"]), rtol=1e-9)
        assert got["substeps"] == substeps == 1  # 20 f_r h = 0.8 at 40 Hz: no finer step needed


@pytest.mark.slow
def test_the_command_runs_the_lockstep_study_end_to_end(capsys):
    import json

    from adaptive_rb.cli import main

    rc = main(["margins", "two_link_arm", "--controllers", "pd", "--duration", "2.5", "--rounds", "2", "--probes",
               "2", "--workers", "1", "--json"])
    assert rc == 0
    study = json.loads(capsys.readouterr().out)
    s, pd = study["settings"], study["controllers"]["pd"]
    assert s["duration"] == 2.5 and s["rounds"] == 2 and "leaves its funnel" in s["criterion"]
    assert pd["nominal"]["passes"], pd["nominal"]
    d = pd["delay"]
    assert len(d["tried"]) == 4 and d["bound"] in ("bracketed", "at_least")
    if d["bound"] == "bracketed":  # the margin passed and the first failing candidate failed
        tried = {v: ok for v, ok, _ in d["tried"]}
        assert d["margin_s"] == 0.0 or tried[d["margin_s"]]
        assert not tried[d["first_failing_s"]]
