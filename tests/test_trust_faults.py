"""Faults that must not fake or lose results: user controllers that edit their inputs, raise or call
sys.exit(), return complex or string commands; writes that fail after a finished run; text from files
that reaches a terminal or a CSV; logs that SimResult.load must refuse."""
from __future__ import annotations

import errno
import functools
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import uuid
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb import _interrupt
from adaptive_rb._text import printable
from adaptive_rb.cli import EXIT_PIPE, EXIT_WRITE, main
from adaptive_rb.log import _ARRAYS, SimResult
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Reference
from adaptive_rb.simulate import ExitInsideRun, simulate

ROOT = Path(__file__).resolve().parents[1]

#: A PD law with a fault chosen by name (written into tmp_path, imported as module:Class).
CONTROLLERS = '''
import sys
import numpy as np

class Base:
    def __init__(self, n_joints, dt, kp=400.0, kd=40.0):
        self.n_joints, self.dt, self.kp, self.kd = n_joints, dt, kp, kd
        self.diagnostics = {}
    def reset(self, batch=None):
        pass
    def law(self, t, q, v, ref):
        return -self.kp * (q - ref.q) - self.kd * (v - ref.v)

class Clean(Base):
    def update(self, t, q, v, ref):
        return self.law(t, q, v, ref)

class Mutate(Base):  # the command of Clean, then every input overwritten in place
    def update(self, t, q, v, ref):
        u = self.law(t, q, v, ref)
        q[:] = 0.0
        v[:] = 0.0
        ref.q[:] = 0.5
        ref.v[:] = 0.0
        ref.a[:] = 0.0
        return u

class Raise(Base):
    def update(self, t, q, v, ref):
        if t > 0.1:
            raise RuntimeError("the controller broke")
        return self.law(t, q, v, ref)

class Exit(Base):
    def update(self, t, q, v, ref):
        if t > 0.1:
            sys.exit(0)
        return self.law(t, q, v, ref)
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A fresh module name (the registry is per process) holding CONTROLLERS, importable from tmp_path."""
    name = f"tf_ctrl_{uuid.uuid4().hex[:8]}"
    (tmp_path / f"{name}.py").write_text(CONTROLLERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    return name


def _run_cli(capsys, *argv):
    rc = main([*argv, "--no-progress"])
    out = capsys.readouterr()
    return rc, out.out, out.err


@functools.lru_cache(maxsize=None)  # validated once (~0.9 CPU-s); every test only builds from it
def _short(preset="two_link_arm"):
    return load_preset(preset).with_overrides(["simulation.duration=0.2", "simulation.transient=0.05"])


# ------------------------------------------------------------------ user controllers at run time
@pytest.mark.parametrize("compiled", [True, False])
def test_a_controller_editing_its_inputs_changes_neither_plant_nor_log(user_module, compiled):
    import importlib

    mod = importlib.import_module(user_module)
    p = _short()
    plant, ref = p.build_plant(), p.build_reference()
    runs = {}
    for cls in ("Clean", "Mutate"):
        ctrl = getattr(mod, cls)(2, 1e-3)
        runs[cls] = simulate(plant, ctrl, ref, 0.2, substeps=1, compiled=compiled)
    a, b = runs["Clean"], runs["Mutate"]
    # the same law on the same plant: the logs agree bit for bit, q_d is the reference (not 0.5)
    for name in _ARRAYS:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
    np.testing.assert_array_equal(b.q_d, ref.sample(b.t).q)
    assert b.status == "ok" and not np.any(b.q_d == 0.5)


def test_a_batched_controller_editing_its_inputs_changes_nothing(user_module):
    import importlib

    from adaptive_rb.batch import BatchPlant, simulate_batch

    mod = importlib.import_module(user_module)
    p = _short()
    plant = p.build_plant()
    bp = BatchPlant.from_plants([plant, plant, plant])
    ref = p.build_reference()
    clean = simulate_batch(bp, [mod.Clean(2, 1e-3), mod.Clean(2, 1e-3)], ref, 0.2, groups=[1, 2], record=True)
    # a mutating first group must not touch the second group's inputs nor the metrics of either
    dirty = simulate_batch(bp, [mod.Mutate(2, 1e-3), mod.Clean(2, 1e-3)], ref, 0.2, groups=[1, 2], record=True)
    np.testing.assert_array_equal(dirty.rms_error, clean.rms_error)
    np.testing.assert_array_equal(dirty.trace["q"], clean.trace["q"])
    np.testing.assert_array_equal(dirty.trace["q_d"], clean.trace["q_d"])


def test_only_adaptive_rbs_own_controllers_share_the_logs_rows(user_module):
    import importlib

    from adaptive_rb.controllers import CONTROLLER_NAMES
    from adaptive_rb.controllers.pd import PDController as PD
    from adaptive_rb.simulate import shares_inputs

    p = _short()
    for name in CONTROLLER_NAMES:  # each passes check_controller (inputs untouched) in test_controllers.py
        assert shares_inputs(p.build_controller(name)), name

    class Edits(PD):
        def update(self, t, q, v, ref):
            q[:] = 0.0
            return super().update(t, q, v, ref)

    class Plain(PD):  # a subclass defined outside the package: its other methods may be anything
        pass

    assert not shares_inputs(Edits(2, 1e-3)) and not shares_inputs(Plain(2, 1e-3))
    assert not shares_inputs(importlib.import_module(user_module).Clean(2, 1e-3))


def test_the_batched_contract_reset_batch_is_the_group_size():
    """What base.py documents: reset(batch=B_c) once, then update with (B_c, n) rows and an (n,) reference."""
    from adaptive_rb.batch import BatchPlant, simulate_batch

    seen = []

    class Recorder:
        def __init__(self, tag):
            self.n_joints, self.dt, self.tag, self.diagnostics = 2, 1e-3, tag, {}

        def reset(self, batch=None):
            seen.append((self.tag, "reset", batch))

        def update(self, t, q, v, ref):
            seen.append((self.tag, "update", q.shape, v.shape, ref.q.shape))
            return np.zeros(q.shape)

    p = _short()
    plant = p.build_plant()
    simulate_batch(BatchPlant.from_plants([plant] * 3), [Recorder("a"), Recorder("b")], p.build_reference(), 0.003,
                   groups=[1, 2])
    assert seen[:2] == [("a", "reset", 1), ("b", "reset", 2)]
    assert seen[2:] == [("a", "update", (1, 2), (1, 2), (2,)), ("b", "update", (2, 2), (2, 2), (2,))] * 3


@pytest.mark.parametrize("command, dtype", [(np.array([1.0 + 1j, 0.0]), "complex128"),
                                            (np.array(["1.0", "2.0"]), "<U3"),
                                            (np.array([True, False]), "bool"),
                                            (np.array([1.0, None], dtype=object), "object")])
@pytest.mark.parametrize("compiled", [True, False])
def test_a_command_that_is_not_real_numbers_is_refused_by_name(command, dtype, compiled):
    class Odd:
        n_joints, dt, diagnostics = 2, 1e-3, {}

        def reset(self):
            pass

        def update(self, t, q, v, ref):
            return command

    p = _short()
    with pytest.raises(TypeError, match=rf"command of dtype {dtype} at t = 0 s; a command must hold real numbers"
                       ) as info:
        simulate(p.build_plant(), Odd(), p.build_reference(), 0.1, compiled=compiled)
    assert info.value.result.n_steps == 0 and info.value.result.status == "error"


def test_an_exception_in_update_keeps_the_partial_log_and_reports_its_time(user_module, capsys, tmp_path):
    save = tmp_path / "partial.npz"
    rc, out, err = _run_cli(capsys, "run", "two_link_arm", "--controller", f"{user_module}:Raise", "--duration",
                            "0.3", "--transient", "0.05", "--json", "--save", str(save))
    assert rc == 1, err
    c = json.loads(out)["controllers"][f"{user_module}:Raise"]
    # update raises at the first t > 0.1 s: step 101 at T = 1 ms; the 101 steps before it are logged
    assert c["status"] == "error" and "RuntimeError" in c["message"] and "the controller broke" in c["message"]
    assert c["failure"] == {"t": pytest.approx(0.101, abs=1e-12), "joint": None, "joint_name": None,
                            "kind": "RuntimeError"}
    assert c["steps"] == 101 and all(np.isfinite(c["rms_error"]))
    log = SimResult.load(save)
    assert log.n_steps == 101 and log.status == "error" and log.meta["preset"] == "two_link_arm"


def test_in_compare_the_other_controllers_still_run_and_report(user_module, capsys):
    rc, out, err = _run_cli(capsys, "compare", "two_link_arm", "--controllers", f"pd,{user_module}:Raise,"
                            f"{user_module}:Clean", "--duration", "0.2", "--transient", "0.05", "--json")
    ctrls = json.loads(out)["controllers"]
    assert rc == 1
    assert [ctrls[k]["status"] for k in ctrls] == ["ok", "error", "ok"], err
    assert ctrls[f"{user_module}:Clean"]["steps"] == 200 and ctrls["pd"]["steps"] == 200


def test_sys_exit_in_a_controller_is_a_failure_not_a_silent_exit_0(user_module, capsys, tmp_path):
    save = tmp_path / "exit.npz"
    rc, out, err = _run_cli(capsys, "run", "two_link_arm", "--controller", f"{user_module}:Exit", "--duration",
                            "0.3", "--transient", "0.05", "--json", "--save", str(save))
    assert rc == 1
    c = json.loads(out)["controllers"][f"{user_module}:Exit"]
    assert c["status"] == "error" and "SystemExit(0)" in c["message"] and c["failure"]["kind"] == "ExitInsideRun"
    assert SimResult.load(save).n_steps == 101
    # the table form says it too
    rc, out, err = _run_cli(capsys, "run", "two_link_arm", "--controller", f"{user_module}:Exit", "--duration",
                            "0.3", "--transient", "0.05")
    assert rc == 1 and "error: ExitInsideRun at t = 0.101 s" in out


def test_system_exit_from_simulate_carries_the_log():
    class Quits:
        n_joints, dt, diagnostics = 2, 1e-3, {}

        def reset(self):
            pass

        def update(self, t, q, v, ref):
            if t >= 0.05:
                raise SystemExit(3)
            return np.zeros(2)

    p = _short()
    with pytest.raises(ExitInsideRun, match=r"SystemExit\(3\)") as info:
        simulate(p.build_plant(), Quits(), p.build_reference(), 0.1)
    assert info.value.result.n_steps == 50 and isinstance(info.value.__cause__, SystemExit)


# ------------------------------------------------------------------ writes after a finished run
def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


_WRITERS = {"--save": ("adaptive_rb.log.SimResult.save", "partial.npz"),
            "--csv": ("adaptive_rb.log.SimResult.to_csv", "log.csv"),
            "--plot": ("adaptive_rb.plots.plot_run", "fig.png"),
            "--html": ("adaptive_rb.visualize.export_html", "replay.html")}


@pytest.mark.parametrize("option", [o if o in ("--save", "--csv") else pytest.param(o, marks=pytest.mark.slow) for o in _WRITERS])
def test_a_full_disk_on_one_output_keeps_the_others_and_the_json(option, monkeypatch, capsys, tmp_path):
    target, filename = _WRITERS[option]
    monkeypatch.setattr(target, _enospc)
    other = "--csv" if option == "--save" else "--save"
    paths = {option: tmp_path / filename, other: tmp_path / _WRITERS[other][1]}
    rc, out, err = _run_cli(capsys, "run", "two_link_arm", "--controller", "pd", "--duration", "0.2",
                            "--transient", "0.05", "--json", option, str(paths[option]), other, str(paths[other]))
    assert rc == EXIT_WRITE
    d = json.loads(out)
    assert d["controllers"]["pd"]["status"] == "ok" and d["controllers"]["pd"]["steps"] == 200
    assert d["outputs"][option]["written"] is False and "No space left on device" in d["outputs"][option]["error"]
    assert d["outputs"][other]["written"] is True and paths[other].is_file()
    assert not paths[option].exists()
    assert f"error: {option} {paths[option]} was not written" in err


def test_a_full_disk_on_compare_plot_keeps_the_comparison(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr("adaptive_rb.plots.plot_comparison", _enospc)
    rc, out, err = _run_cli(capsys, "compare", "two_link_arm", "--controllers", "pd,pid", "--duration", "0.1",
                            "--transient", "0.02", "--json", "--plot", str(tmp_path / "cmp.png"))
    d = json.loads(out)
    assert rc == EXIT_WRITE and [c["status"] for c in d["controllers"].values()] == ["ok", "ok"]
    assert d["outputs"]["--plot"]["written"] is False and "No space left" in d["outputs"]["--plot"]["error"]


def test_a_full_disk_on_montecarlo_plot_keeps_the_study(monkeypatch, capsys, tmp_path):
    from adaptive_rb.montecarlo import cli as mc_cli

    monkeypatch.setattr(mc_cli, "plot_study", _enospc)
    rc = main(["montecarlo", "two_link_arm", "--runs", "2", "--duration", "0.05", "--transient", "0.01",
               "--controllers", "pd", "--json", "--plot", str(tmp_path / "box.png")])
    out = capsys.readouterr()
    s = json.loads(out.out)
    assert rc == EXIT_WRITE and s["runs_completed"] == 2 and "plot" not in s
    assert s["outputs"]["--plot"]["written"] is False and "error: --plot" in out.err


def test_ctrl_c_during_save_prints_the_json_and_skips_the_rest(monkeypatch, capsys, tmp_path):
    def interrupted(self, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(SimResult, "save", interrupted)
    rc, out, err = _run_cli(capsys, "run", "two_link_arm", "--controller", "pd", "--duration", "0.2", "--transient",
                            "0.05", "--json", "--save", str(tmp_path / "a.npz"), "--csv", str(tmp_path / "a.csv"))
    assert rc == 130
    d = json.loads(out)
    assert d["controllers"]["pd"]["status"] == "ok"
    assert d["outputs"]["--save"] == {"path": str(tmp_path / "a.npz"), "written": False,
                                      "error": "interrupted while writing"}
    assert d["outputs"]["--csv"]["error"] == "not attempted: interrupted" and not (tmp_path / "a.csv").exists()


class _ClosedPipe(io.TextIOBase):
    def write(self, s):
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")

    def fileno(self):
        raise io.UnsupportedOperation("fileno")


def test_a_broken_stdout_pipe_keeps_the_files_and_exits_141(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    save = tmp_path / "kept.npz"
    rc = main(["run", "two_link_arm", "--controller", "pd", "--duration", "0.2", "--transient", "0.05", "--json",
               "--save", str(save), "--no-progress"])
    assert rc == EXIT_PIPE == 141
    assert SimResult.load(save).n_steps == 200
    assert "stdout was closed (broken pipe)" in capsys.readouterr().err


@pytest.mark.slow
def test_a_closed_pipe_and_a_file_size_limit_in_a_real_process(tmp_path):
    """A child whose stdout reader has gone, and one under RLIMIT_FSIZE (EFBIG on the write)."""
    import resource

    args = [sys.executable, "-m", "adaptive_rb.cli", "run", "two_link_arm", "--controller", "pd", "--duration",
            "0.5", "--transient", "0.05", "--json", "--no-progress"]
    save = tmp_path / "p.npz"
    child = subprocess.Popen([*args, "--save", str(save)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             cwd=tmp_path)
    child.stdout.close()  # nobody reads the JSON
    err = child.stderr.read().decode()
    assert child.wait(timeout=300) == EXIT_PIPE, err
    assert SimResult.load(save).n_steps == 500

    def limit():  # 2 kB: the CSV of 500 steps (~200 kB) cannot be written, the JSON on the pipe can
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))

    out = subprocess.run([*args, "--csv", str(tmp_path / "big.csv")], capture_output=True, text=True, cwd=tmp_path,
                         preexec_fn=limit, timeout=300)
    assert out.returncode == EXIT_WRITE, out.stderr
    d = json.loads(out.stdout)
    assert d["controllers"]["pd"]["steps"] == 500 and "File too large" in d["outputs"]["--csv"]["error"]
    assert not (tmp_path / "big.csv").exists() and not list(tmp_path.glob(".big.csv.*"))


def test_a_tuning_cache_path_that_is_a_file_keeps_the_tuned_result(monkeypatch, tmp_path):
    from types import SimpleNamespace

    from adaptive_rb import tuning

    tuned = SimpleNamespace(to_dict=lambda: {"tuned": True})
    monkeypatch.setattr(tuning.cache, "tune", lambda *a, **k: tuned)  # the cache's tuner
    blocker = tmp_path / "cache"
    blocker.write_text("a file where the cache folder should be")
    kw = dict(trials=2, batch=1, plants=0, perturb=0.3, seed=0, duration=0.1, transient=0.0, reversals=0)
    with pytest.warns(RuntimeWarning, match=r"tuning cache: the entry .* was not written .*used all the same"):
        got = tuning._cached_tune(_short(), "pd", None, blocker / "deeper", **kw)
    assert got is tuned and blocker.read_text().startswith("a file")


def test_a_second_interrupt_is_noted_and_the_third_raises():
    before = signal.getsignal(signal.SIGINT)
    with _interrupt.terminate_as_interrupt():
        _interrupt.defer_further()
        signal.raise_signal(signal.SIGINT)  # noted: no exception
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        assert _interrupt.exit_code() == 130
    assert signal.getsignal(signal.SIGINT) == before


def test_montecarlo_reports_after_a_second_ctrl_c(monkeypatch, capsys, tmp_path):
    """The first Ctrl-C ends the study after chunk 1; a second one arrives while the plot is written."""
    from adaptive_rb.montecarlo import cli as mc_cli
    from adaptive_rb.montecarlo import execution

    real, calls = execution.run_chunk, []

    def chunk(task):
        calls.append(task)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the first Ctrl-C, inside the second chunk
        return real(task)

    def plot(study, path):
        signal.raise_signal(signal.SIGINT)  # the second Ctrl-C, while the report is written
        Path(path).write_bytes(b"figure")

    monkeypatch.setattr(execution, "run_chunk", chunk)
    monkeypatch.setattr(mc_cli, "plot_study", plot)
    before = signal.getsignal(signal.SIGINT)
    rc = main(["montecarlo", "two_link_arm", "--runs", "4", "--chunks", "2", "--duration", "0.05", "--transient",
               "0.01", "--controllers", "pd", "--json", "--plot", str(tmp_path / "box.png")])
    out = capsys.readouterr()
    assert rc == 130, out.err
    s = json.loads(out.out)
    assert s["interrupted"] is True and s["runs_completed"] == 2
    assert s["outputs"]["--plot"]["written"] is True
    assert "interrupted again: reporting what finished" in out.err
    assert signal.getsignal(signal.SIGINT) == before


# ------------------------------------------------------------------ text from files
@pytest.mark.parametrize("raw, shown", [("elbow\nfake 0.0 ok", "elbow\\nfake 0.0 ok"), ("\x1b[2J", "\\x1b[2J"),
                                        ("a\rb", "a\\rb"), ("x\u202ey", "x\\u202ey"), ("del\x7f", "del\\x7f"),
                                        ("nel\x85", "nel\\x85"), ("Gelenk ° ü", "Gelenk ° ü"),
                                        ("C:\\robots\\arm", "C:\\robots\\arm"), ("ls\u2028ps", "ls\\u2028ps")])
def test_printable_escapes_what_is_not_printable(raw, shown):
    assert printable(raw) == shown
    assert printable(raw).isprintable()


def _evil_urdf(tmp_path) -> Path:
    src = (ROOT / "urdf" / "two_link_arm.urdf").read_text()
    src = src.replace('joint name="shoulder"', 'joint name="shoulder&#10;pd  forged  0.000 ok"')
    src = src.replace('joint name="elbow"', 'joint name="elbow&#x202e;&#13;&#x85;"')
    path = tmp_path / "evil.urdf"
    path.write_text(src)
    return path


def test_joint_names_with_newlines_cannot_forge_table_lines(tmp_path, capsys):
    rc, out, err = _run_cli(capsys, "run", str(_evil_urdf(tmp_path)), "--controller", "pd", "--duration", "0.1",
                            "--transient", "0.02")
    assert rc in (0, 1)
    lines = out.splitlines()
    # the title, the header, the rule, one row per joint: nothing else, every row one line
    assert len(lines) == 5 and lines[3].split()[:2] == ["pd", "shoulder\\npd"]
    assert "elbow\\u202e\\r\\x85" in lines[4]
    assert all(line.isprintable() for line in out.splitlines() + err.splitlines())


def test_check_prints_a_robot_named_with_a_newline_on_one_line(tmp_path, capsys):
    path = tmp_path / "arm\nworst residual 0 ok.urdf"  # the robot is named after its file
    path.write_text((ROOT / "urdf" / "two_link_arm.urdf").read_text())
    rc = main(["check", str(path), "--samples", "3"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("arm\\nworst residual 0 ok: nv = 2")
    assert sum(line.startswith("worst residual") for line in lines) == 1
    assert all(line.isprintable() for line in lines)


def test_an_escape_sequence_in_a_preset_name_does_not_reach_the_terminal(tmp_path, capsys):
    preset = tmp_path / "evil.toml"
    preset.write_text(f'name = "evil\\u001b[2J\\nforged"\ndescription = "d\\u001b]0;title\\u0007"\n'
                      f'[robot]\nsource = "{ROOT / "urdf" / "two_link_arm.urdf"}"\n')
    rc, out, err = _run_cli(capsys, "run", str(preset), "--controller", "pd", "--duration", "0.1", "--transient",
                            "0.02")
    assert rc == 0, err
    assert "\x1b" not in out + err and "\x07" not in out + err
    assert out.splitlines()[0].startswith("evil\\x1b[2J\\nforged: tracking error")
    assert err.splitlines()[0] == "evil\\x1b[2J\\nforged: pd, 0.1 s"


def test_warnings_from_the_run_are_escaped(capsys, monkeypatch):
    import argparse

    from adaptive_rb import cli

    def noisy(args):
        warnings.warn("joint 'a\x1b[31m\nb' is odd", RuntimeWarning)
        return 0

    class Parser:
        def parse_args(self, argv=None):
            return argparse.Namespace(func=noisy, command="robots")

    def display(message, category, filename, lineno, file=None, line=None):  # Python's display, past pytest's record
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    monkeypatch.setattr(cli, "build_parser", Parser)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = display
        rc = main([])
    err = capsys.readouterr().err
    assert rc == 0 and "\x1b" not in err and "joint 'a\\x1b[31m\\nb' is odd" in err


def test_csv_headers_from_names_stay_one_line(tmp_path):
    n = 20
    arrays = {name: np.zeros((n, 2)) for name in _ARRAYS[1:]}
    res = SimResult(t=np.arange(n) * 1e-3, **arrays, meta={"joint_names": ["a\nforged,row", "\x1b[31mb"]})
    path = res.to_csv(tmp_path / "log.csv")
    raw = path.read_bytes()
    assert b"\x1b" not in raw
    lines = raw.decode().splitlines()
    assert len(lines) == n + 1 and lines[0].startswith('t,"q[a\\nforged,row]",q[\\x1b[31mb]')


# ------------------------------------------------------------------ what SimResult.load returns
def _log(n=30, status="ok", **replace) -> SimResult:
    rng = np.random.default_rng(1)
    arrays = {name: rng.standard_normal((n, 2)) for name in _ARRAYS[1:]}
    arrays.update({k: v for k, v in replace.items() if k != "t"})
    t = replace.get("t", np.arange(n) * 1e-3)
    return SimResult(t=t, **arrays, diagnostics={"s": rng.standard_normal((n, 2))}, meta={"status": status})


def _npz(path: Path, members: dict) -> Path:
    """Write members raw, as another tool might (np.savez does not check what SimResult needs)."""
    np.savez(path, **members)
    return path


def _members(res: SimResult) -> dict:
    out = {name: getattr(res, name) for name in _ARRAYS}
    out.update({f"diag/{k}": v for k, v in res.diagnostics.items()})
    out["meta"] = np.array(json.dumps(res.meta))
    return out


def test_load_refuses_a_log_with_no_sample(tmp_path):
    path = _npz(tmp_path / "empty.npz", _members(_log(0)))
    with pytest.raises(ValueError, match=r"empty.npz: the log holds no sample \(t has 0 rows\)"):
        SimResult.load(path)


def test_load_refuses_nan_state_in_an_ok_log_but_keeps_a_diverged_one(tmp_path):
    q = _log().q.copy()
    q[17, 1] = np.nan
    path = _npz(tmp_path / "nan.npz", _members(_log(q=q)))
    with pytest.raises(ValueError, match=r"nan.npz: array 'q' holds .* at row 17, joint 1 \(t = 0.017 s\) but "
                                         r"meta.status is 'ok'"):
        SimResult.load(path)
    path = _npz(tmp_path / "diverged.npz", _members(_log(q=q, status="diverged")))
    assert np.isnan(SimResult.load(path).q[17, 1])


def test_load_refuses_an_unknown_status(tmp_path):
    path = _npz(tmp_path / "s.npz", _members(_log(status="fine\x1b[2J")))
    with pytest.raises(ValueError, match=r"meta.status must be one of ok, diverged, interrupted, error; got "
                                         r"'fine\\x1b\[2J'"):
        SimResult.load(path)


@pytest.mark.parametrize("name, value, dtype", [("q", np.full((30, 2), "1.0"), "<U3"),
                                                ("u", np.ones((30, 2)) * (1 + 2j), "complex128"),
                                                ("t", (np.arange(30) * 1e-3).astype(complex), "complex128"),
                                                ("diag/s", np.full((30, 2), "x"), "<U1")])
def test_load_refuses_string_and_complex_arrays(tmp_path, name, value, dtype):
    members = _members(_log())
    members[name] = value
    path = _npz(tmp_path / "typed.npz", members)
    with pytest.raises(ValueError, match=rf"array '{name}' has dtype {dtype}; it must hold real numbers"):
        SimResult.load(path)


def test_load_accepts_integer_arrays_as_float(tmp_path):
    members = _members(_log())
    members["u"] = np.arange(60).reshape(30, 2)
    res = SimResult.load(_npz(tmp_path / "int.npz", members))
    assert res.u.dtype == np.float64 and res.u[29, 1] == 59.0


def test_load_refuses_what_inflates_beyond_the_limit_before_reading(tmp_path):
    zeros = {name: np.zeros((3000, 2)) for name in _ARRAYS[1:]}
    # 13 arrays of 3000 x 2 float64 (t one column): about 0.65 MB inflated, a few kB compressed
    path = _log(3000, **zeros).save(tmp_path / "run.npz")
    assert path.stat().st_size < 100_000 and SimResult.load(path).n_steps == 3000
    with pytest.raises(ValueError, match=r"run.npz: its arrays inflate to 0.6\d* MB .*over the limit of 0.1 MB "
                                         r"\(SimResult.load max_bytes\)"):
        SimResult.load(path, max_bytes=100_000)
    with pytest.raises(ValueError, match=r"the file holds .* over the limit"):
        SimResult.load(path, max_bytes=1000)


def _header_bomb(path: Path, shape=(10**12,)) -> Path:
    """A member whose .npy header declares a huge array over a few bytes of data (the zip sizes are honest)."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_2_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    buf.write(b"\0" * 64)
    members = _members(_log())
    with zipfile.ZipFile(path, "w") as zf:
        for name, val in members.items():
            b = io.BytesIO()
            np.save(b, val)
            zf.writestr(f"{name}.npy", buf.getvalue() if name == "q" else b.getvalue())
    return path


def test_a_header_declaring_a_huge_shape_is_a_clear_error_not_memory_error(tmp_path):
    path = _header_bomb(tmp_path / "bomb.npz")
    with pytest.raises(ValueError, match=r"bomb.npz: array 'q' declares shape \(1000000000000,\) of float64 "
                                         r"\(8e\+03 GB\)"):
        SimResult.load(path)


def test_an_oversized_npy_header_is_refused(tmp_path):
    members = _members(_log())
    path = tmp_path / "header.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for name, val in members.items():
            b = io.BytesIO()
            np.save(b, val)
            data = b.getvalue()
            if name == "v":  # a header of 100 kB: padding numpy itself would refuse to read past 10 kB
                head = "{'descr': '<f8', 'fortran_order': False, 'shape': (30, 2), }".ljust(100_000) + "\n"
                data = b"\x93NUMPY\x02\x00" + len(head).to_bytes(4, "little") + head.encode() + val.tobytes()
            zf.writestr(f"{name}.npy", data)
    with pytest.raises(ValueError, match=r"header.npz: array 'v' has an unreadable header"):
        SimResult.load(path)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_load_never_blocks_on_a_fifo(tmp_path):
    fifo = tmp_path / "log.npz"
    os.mkfifo(fifo)
    box = {}

    def load():
        try:
            SimResult.load(fifo)
        except Exception as exc:  # noqa: BLE001 - the test inspects it
            box["exc"] = exc

    th = threading.Thread(target=load, daemon=True)
    th.start()
    th.join(10)
    if th.is_alive():  # unblock the reader before failing
        with open(fifo, "wb"):
            pass
        pytest.fail("SimResult.load blocked on a FIFO")
    assert isinstance(box.get("exc"), ValueError) and "is a FIFO, not a regular file" in str(box["exc"])


def test_load_refuses_a_device(tmp_path):
    with pytest.raises(ValueError, match=r"/dev/null: is a device, not a regular file"):
        SimResult.load("/dev/null")
