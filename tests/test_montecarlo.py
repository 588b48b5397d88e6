"""Monte-Carlo studies, gain sweeps, the Dask split and the CLI."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb.montecarlo import draw_plants, gain_sets, run_study, sweep
from adaptive_rb.presets import load_preset

GAINS = {"adaptive": {"feedback_gain": [3000.0, 1500.0], "slope": 50.0},
         "robust_adaptive": {"feedback_gain": [3000.0, 1500.0], "slope": 50.0}}


@pytest.fixture(scope="module")
def xy():
    return load_preset("xy_table")


def test_draws_follow_the_documented_distributions(xy):
    p = 0.3
    d = draw_plants(xy, 400, p, seed=5)
    f = xy.build_plant().friction
    dz = xy.build_plant().deadzone
    assert np.all((d.inertia_scale >= 1 - p) & (d.inertia_scale <= 1 + p))
    assert np.all((d.coulomb >= (1 - p) * f.coulomb) & (d.coulomb <= (1 + p) * f.coulomb))
    assert np.all(d.static >= d.coulomb)
    assert np.all(d.deadzone_right >= 0) and np.all(d.deadzone_left <= 0)
    assert np.all((d.deadzone_left >= (1 + p) * dz.left) & (d.deadzone_left <= (1 - p) * dz.left))
    assert np.all((d.disturbance >= 0) & (d.disturbance <= 1 + p))
    assert len(set(d.sensor_seed.tolist())) == 400
    again = draw_plants(xy, 400, p, seed=5)
    np.testing.assert_array_equal(d.static, again.static)
    nominal = draw_plants(xy, 3, 0.0, seed=5)
    np.testing.assert_array_equal(nominal.coulomb, np.broadcast_to(f.coulomb, (3, 2)))
    np.testing.assert_array_equal(nominal.disturbance, 1.0)
    with pytest.raises(ValueError, match="perturb must be in"):
        draw_plants(xy, 3, 1.2)


@pytest.mark.slow  # the same study in several splits
def test_study_is_independent_of_the_split(xy):
    kw = dict(runs=5, perturb=0.3, seed=2, duration=0.4, transient=0.1, gains=GAINS)
    one = run_study(xy, ["adaptive", "robust_adaptive"], chunks=1, **kw)
    three = run_study(xy, ["adaptive", "robust_adaptive"], chunks=3, **kw)
    for name in one.per_run:
        np.testing.assert_array_equal(one.per_run[name]["rms_error"], three.per_run[name]["rms_error"])
        np.testing.assert_array_equal(one.per_run[name]["funnel_violations"],
                                      three.per_run[name]["funnel_violations"])
    st = one.stats["robust_adaptive"]
    assert len(st["rms_median"]) == 2 and st["failures"]["diverged"] == 0
    summary = json.loads(json.dumps(one.summary()))
    assert summary["perturbation"]["perturb"] == 0.3


@pytest.mark.slow  # a local Dask cluster
def test_dask_local_cluster_gives_the_local_numbers(xy):
    pytest.importorskip("dask.distributed")
    kw = dict(runs=6, perturb=0.3, seed=11, duration=0.3, transient=0.1, gains=GAINS)
    local = run_study(xy, ["robust_adaptive"], chunks=1, **kw)
    dask = run_study(xy, ["robust_adaptive"], workers=2, chunks=4, **kw)
    np.testing.assert_array_equal(local.per_run["robust_adaptive"]["rms_error"],
                                  dask.per_run["robust_adaptive"]["rms_error"])
    assert local.stats == dask.stats


@pytest.mark.slow  # two spawned worker processes (about 2 CPU-s each to start)
def test_local_worker_processes_give_the_in_process_numbers(xy):
    kw = dict(runs=6, perturb=0.3, seed=11, duration=0.3, transient=0.1, gains=GAINS)
    here = run_study(xy, ["adaptive", "robust_adaptive"], chunks=3, processes=1, **kw)
    pool = run_study(xy, ["adaptive", "robust_adaptive"], chunks=3, processes=2, **kw)
    for name in here.per_run:
        for key in ("rms_error", "max_error", "control_effort", "funnel_violations", "diverged"):
            np.testing.assert_array_equal(pool.per_run[name][key], here.per_run[name][key], err_msg=key)
    assert pool.stats == here.stats and pool.settings == here.settings


def test_local_processes_follow_the_idle_cores_and_the_work(xy, monkeypatch):
    import os

    from adaptive_rb import _limits
    from adaptive_rb.montecarlo import execution

    idle = execution._idle_cores(0.05)  # the machine's, now
    assert idle is None or 0.0 <= idle <= (os.cpu_count() or 1) + 1e-9
    monkeypatch.setattr(_limits, "cores", lambda: 2)
    monkeypatch.setattr(execution, "_idle_cores", lambda: 1.8)
    per = execution.PROCESS_MIN_RUN_STEPS
    assert execution.local_processes(1000, 20_000) == 2  # the 1000-run x 20 s study: both cores
    assert execution.local_processes(1, per - 1) == 1  # less than one process's worth: in this process
    assert execution.local_processes(3, per) == 2
    monkeypatch.setattr(execution, "_idle_cores", lambda: 1.3)
    assert execution.local_processes(1000, 20_000) == 1  # most of a core busy elsewhere
    monkeypatch.setattr(execution, "_idle_cores", lambda: 0.1)
    assert execution.local_processes(1000, 20_000) == 1
    monkeypatch.setattr(execution, "_idle_cores", lambda: 1.8)
    monkeypatch.setattr(_limits, "cores", lambda: 1)
    assert execution.local_processes(1000, 20_000) == 1
    with pytest.raises(ValueError, match=r"run_study\.processes \(--processes\) must be an integer in \[1, 1\]"):
        run_study(xy, ["robust_adaptive"], runs=2, duration=0.1, transient=0.0, processes=2)
    with pytest.raises(ValueError, match=r"run_study\.processes \(--processes\) is for an in-process study; .* got 2"):
        monkeypatch.setattr(_limits, "cores", lambda: 2)
        run_study(xy, ["robust_adaptive"], runs=2, duration=0.1, transient=0.0, workers=2, processes=2)


def test_sweep_ranks_gain_sets(xy):
    res = sweep(xy, "adaptive", grid={"feedback_gain": [[300.0, 150.0], [3000.0, 1500.0]], "slope": [50.0]},
                duration=0.5, transient=0.1)
    assert len(res.ranked) == 2
    scores = [r["score"] for r in res.ranked]
    assert scores == sorted(scores)
    assert res.best["gains"]["feedback_gain"] == [3000.0, 1500.0]
    assert len(gain_sets(ranges={"slope": (1.0, 100.0)}, samples=4, seed=0)) == 4
    assert set(res.summary()["best"][0]) == {"gains", "score", "diverged", "left_funnel"}


def test_study_statistics_count_plants_and_the_per_run_figures_count_steps():
    from adaptive_rb.montecarlo.study import failures, statistics

    per_run = {"rms_error": np.full((3, 2), 1e-3), "diverged": np.array([False, False, True]),
               "funnel_violations": np.array([[0, 5], [0, 0], [3, 0]]), "failure_time": np.array([np.nan, np.nan, 0.2]),
               "messages": ["", "", "diverged"], "plant": np.array([4, 5, 6])}
    st = statistics(per_run)
    # plant 4 left the funnel (on 5 steps); plant 6 diverged, which is counted once, as a divergence
    assert st["failures"] == {"diverged": 1, "left_funnel": 1, "total": 2}
    failed = failures(per_run, ["x", "y"])
    assert [(f["plant"], f["kind"]) for f in failed] == [(4, "funnel"), (6, "diverged")]
    assert "joint 'y' on 5 steps" in failed[0]["message"]


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_cli_montecarlo_json():
    exe = Path(sys.executable).with_name("adaptive-rb")
    out = subprocess.run([str(exe), "montecarlo", "xy_table", "--runs", "8", "--duration", "1", "--transient", "0.5", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data["controllers"]) == {"adaptive", "robust_adaptive"}
    for st in data["controllers"].values():
        assert len(st["rms_median"]) == 2 and len(st["rms_p95"]) == 2 and len(st["rms_worst"]) == 2
        assert set(st["failures"]) == {"diverged", "left_funnel", "total"}
    assert data["runs"] == 8 and "inertia_scale" in data["perturbation"]


def test_payload_uses_per_run_models_and_matches_simulate():
    import warnings

    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.simulate import simulate

    p = load_preset("two_link_arm")
    draws = draw_plants(p, 2, 0.2, seed=1, payload=0.5)
    assert np.all((draws.payload >= 0) & (draws.payload <= 0.5))
    np.testing.assert_array_equal(draws.static, draw_plants(p, 2, 0.2, seed=1).static)  # payload drawn last
    bp = draws.batch_plant(p)
    assert bp.models is not None
    ctrl = lambda: p.build_controller("adaptive")  # noqa: E731
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(bp, ctrl(), p.build_reference(), 0.3, integrator="rk4", record=True)
        single = simulate(bp.plant(1), ctrl(), p.build_reference(), 0.3, integrator="rk4")
    # per-run models use Plant's own calls; α only rescales τ and the holding forces
    np.testing.assert_allclose(res.trace["q"][:, 1], single.q, rtol=0, atol=1e-9 * np.abs(single.q).max())


def test_a_study_runs_a_presets_hard_stops_on_every_plant(tmp_path):
    from adaptive_rb.model import data_dir

    urdf = data_dir("urdf") / "two_link_arm.urdf"
    preset = tmp_path / "stops.toml"
    preset.write_text(f'name = "stops"\n[robot]\nsource = "{urdf}"\n[plant.friction]\nmodel = "none"\n'
                      '[plant.stops]\nrestitution = 0.5\n[reference]\nkind = "hold"\ngoal = [0.0, 0.0]\n'
                      '[simulation]\nduration = 0.2\ntransient = 0.1\n[controllers.pd]\n')
    study = run_study(preset, ["pd"], runs=2)  # the rows match their own plants' single runs: test_montecarlo_drive
    assert study.stats["pd"]["failures"]["total"] == 0
    assert np.all(np.isfinite(study.stats["pd"]["rms_worst"]))


# Plants of draw_plants("xy_table", 200, 0.3, seed=0) (low inertia, F_s/F_c on Y of 1.5–2.3) on which
# robust adaptive left the Y funnel once stick–slip reversals were located inside the step: with the
# deadzone widths bounded by leakage alone, d̂_r − d̂_l on Y crept to ~23 N (true 5 N) and s first
# left the funnel at 10.9 s (plants 3, 11), 12.4 s (13) and 12.6 s (1), then a relay took d̂ to kN.
XY_RELAY_PLANTS = [1, 3, 11, 13]


def _xy_relay_runs(xy, duration=20.0, **gains):
    import warnings

    from adaptive_rb.simulate import simulate

    draws = draw_plants(xy, 200, 0.3, seed=0).take(XY_RELAY_PLANTS)
    bp, nominal = draws.batch_plant(xy), xy.build_plant()
    out = []
    for k in range(len(XY_RELAY_PLANTS)):
        ctrl = xy.build_controller("robust_adaptive", plant=nominal, **gains)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out.append(simulate(bp.plant(k), ctrl, xy.build_reference(), duration, progress=False))
    return out


def test_xy_deadzone_box_holds_every_drawn_deadzone(xy):
    """The preset's d̄ (1 % of the peak thrust) must contain every true width the ±30 % study draws,
    or the projection would exclude the truth the adaptation is meant to reach."""
    limit = np.asarray(xy.gains("adaptive")["deadzone_limit"], dtype=float)
    one_percent = np.repeat(xy.build_plant().saturation.limit[:, None] / 100, 2, axis=1)  # 12, 5.97 N
    np.testing.assert_allclose(limit, one_percent, rtol=0.01)
    d = draw_plants(xy, 200, 0.3, seed=0)
    assert np.all(d.deadzone_right <= limit[:, 0]) and np.all(-d.deadzone_left <= limit[:, 1])


@pytest.mark.slow  # long runs of the study's failed plants
def test_xy_deadzone_relay_stays_bounded_on_the_studys_failed_plants(xy):
    """20 s on four plants that left the Y funnel with leakage alone (each from ~11–13 s on, 7 200–9 000 steps
    by 20 s, d̂ in the kN): with the preset's box no step is outside the funnel after the transient,
    the widths stay within d̄, and Y tracks as on the nominal table (measured ≤ 4.3 µm RMS at 60 s)."""
    from adaptive_rb.metrics import funnel_violations, rms_error

    limit = np.asarray(xy.gains("adaptive")["deadzone_limit"], dtype=float)
    for k, res in zip(XY_RELAY_PLANTS, _xy_relay_runs(xy)):
        assert res.status == "ok", (k, res.status)
        assert funnel_violations(res, 2.0).tolist() == [0, 0], k
        d = res.diagnostics
        assert np.all(d["deadzone_right"] <= limit[:, 0] + 1e-9) and np.all(-d["deadzone_left"] <= limit[:, 1] + 1e-9), k
        assert np.all(rms_error(res, 2.0) < 7.5e-6), (k, rms_error(res, 2.0))
