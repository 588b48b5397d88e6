"""Fault injection on the files adaptive_rb writes: kill -9, a full disk, Ctrl-C, two writers on one path.

The promise under test: a reader of the target path finds either the previous
complete file or the new complete file, never a partial one; a failed write leaves
no temporary file behind (only ``kill -9``, which no code can catch, leaves a hidden
``.NAME.*.tmp`` beside the target, and never touches the target itself).
"""
import csv
import errno
import io
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.log import _ARRAYS, SimResult
from adaptive_rb.plant import Plant
from adaptive_rb.reference import Hold
from fake_logs import big_result


#: ``python -c`` body of a child that builds big_result(N, SEED, WRITER) and saves it to PATH in a loop.
_SAVER = textwrap.dedent("""
    import os, sys, time
    sys.path.insert(0, {tests!r})
    from fake_logs import big_result
    path, n_steps, seed, writer, repeats, go = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], \\
        int(sys.argv[5]), sys.argv[6]
    res = big_result(n_steps, seed, writer)
    print("ready", flush=True)
    while go != "-" and not os.path.exists(go):
        time.sleep(0.001)
    for _ in range(repeats):
        res.save(path)
""").format(tests=os.path.dirname(__file__))


def spawn_saver(path, n_steps, seed, writer, repeats=10_000, go="-"):
    proc = subprocess.Popen([sys.executable, "-c", _SAVER, str(path), str(n_steps), str(seed), writer,
                             str(repeats), str(go)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def same_log(a: SimResult, b: SimResult) -> bool:
    return a.meta == b.meta and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in _ARRAYS) and \
        np.array_equal(a.diagnostics["s"], b.diagnostics["s"])


def leftovers(directory, target) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name != target.name)


# ----------------------------------------------------------------- kill -9
@pytest.mark.parametrize("delay", [0.05, 0.5])
def test_kill_9_in_the_middle_of_save_leaves_the_previous_file_or_a_complete_new_one(tmp_path, delay):
    target = tmp_path / "run.npz"
    previous = big_result(100, seed=0, writer="previous")
    previous.save(target)
    before = target.stat()
    child_steps = 150_000
    proc = spawn_saver(target, child_steps, seed=1, writer="child")
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:  # until the child has begun writing, whichever way it writes
            now = target.stat() if target.exists() else None
            if leftovers(tmp_path, target) or now is None or (now.st_ino, now.st_size, now.st_mtime_ns) != \
                    (before.st_ino, before.st_size, before.st_mtime_ns):
                break
            time.sleep(0.002)
        else:
            pytest.fail("the child never started writing")
        time.sleep(delay)
        assert proc.poll() is None, "the child finished before it was killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    back = SimResult.load(target)  # complete: a partial file fails here
    expected = previous if back.meta["writer"] == "previous" else big_result(child_steps, seed=1, writer="child")
    assert same_log(back, expected)
    # what kill -9 leaves: at most the hidden temporary file, never another name
    assert all(name.startswith(".run.npz.") and name.endswith(".tmp") for name in leftovers(tmp_path, target))


# ------------------------------------------------------- full disk, Ctrl-C
def _half_then(exc, real):
    """A writer that puts half of the real output into its file, then fails like a full disk or Ctrl-C."""
    def fake(file, *args, **kwargs):
        buf = io.BytesIO()
        real(buf, *args, **kwargs)
        data = buf.getvalue()
        fh = open(file, "wb") if isinstance(file, (str, os.PathLike)) else file
        fh.write(data[: len(data) // 2])
        fh.flush()
        raise exc
    return fake


FAILURES = [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()]


@pytest.mark.parametrize("exc", FAILURES, ids=["ENOSPC", "Ctrl-C"])
def test_a_failed_save_keeps_the_old_file_and_leaves_no_temporary_file(tmp_path, monkeypatch, exc):
    target = tmp_path / "run.npz"
    previous = big_result(200, seed=0, writer="previous")
    previous.save(target)
    monkeypatch.setattr(np, "savez_compressed", _half_then(exc, np.savez_compressed))
    with pytest.raises(type(exc)):
        big_result(200, seed=1, writer="new").save(target)
    monkeypatch.undo()
    assert same_log(SimResult.load(target), previous)
    assert leftovers(tmp_path, target) == []
    # a first save that fails leaves nothing at all
    monkeypatch.setattr(np, "savez_compressed", _half_then(exc, np.savez_compressed))
    with pytest.raises(type(exc)):
        previous.save(tmp_path / "first.npz")
    assert leftovers(tmp_path, target) == []


@pytest.mark.parametrize("exc", FAILURES, ids=["ENOSPC", "Ctrl-C"])
def test_a_failed_csv_export_keeps_the_old_file(tmp_path, monkeypatch, exc):
    target = tmp_path / "run.csv"
    big_result(20, seed=0, writer="previous").to_csv(target)
    old = target.read_bytes()
    real = csv.writer

    class Failing:
        def __init__(self, fh):
            self.w = real(fh)

        def writerow(self, row):
            self.w.writerow(row)

        def writerows(self, rows):
            self.w.writerows(rows[: len(rows) // 2])
            raise exc

    monkeypatch.setattr(csv, "writer", Failing)
    with pytest.raises(type(exc)):
        big_result(20, seed=1, writer="new").to_csv(target)
    assert target.read_bytes() == old
    assert leftovers(tmp_path, target) == []


@pytest.mark.parametrize("exc", [FAILURES[0], pytest.param(FAILURES[1], marks=pytest.mark.slow)], ids=["ENOSPC", "Ctrl-C"])
def test_a_failed_png_keeps_the_old_file(tmp_path, monkeypatch, exc):
    import matplotlib.figure

    from adaptive_rb.plots import plot_run

    target = tmp_path / "run.png"
    res = big_result(300, seed=0, writer="previous")
    plot_run(res, target, dpi=40)
    old = target.read_bytes()
    assert old[:8] == b"\x89PNG\r\n\x1a\n"
    real = matplotlib.figure.Figure.savefig

    def fake(self, fname, **kwargs):
        buf = io.BytesIO()
        real(self, buf, **{**kwargs, "format": kwargs.get("format") or "png"})
        fh = open(fname, "wb") if isinstance(fname, (str, os.PathLike)) else fname
        fh.write(buf.getvalue()[:100])
        fh.flush()
        raise exc

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", fake)
    with pytest.raises(type(exc)):
        plot_run(big_result(300, seed=1, writer="new"), target, dpi=40)
    assert target.read_bytes() == old
    assert leftovers(tmp_path, target) == []


# --------------------------------------------------- two writers, one path
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_two_processes_saving_to_one_path_leave_one_complete_log(tmp_path):
    target = tmp_path / "run.npz"
    go = tmp_path / "go"
    n_steps, repeats = 2_000, 6
    procs = [spawn_saver(target, n_steps, seed, writer, repeats, go) for seed, writer in ((1, "a"), (2, "b"))]
    logs = {w: big_result(n_steps, seed, w) for seed, w in ((1, "a"), (2, "b"))}
    go.write_text("")
    reads = 0
    try:
        while any(p.poll() is None for p in procs):  # a reader during the race never sees a partial file
            if target.exists():
                back = SimResult.load(target)
                assert same_log(back, logs[back.meta["writer"]])
                reads += 1
            time.sleep(0.005)  # leave the two cores to the writers
    finally:
        for p in procs:
            p.kill() if p.poll() is None else None
            p.wait()
    assert [p.returncode for p in procs] == [0, 0]
    back = SimResult.load(target)
    assert same_log(back, logs[back.meta["writer"]])
    assert leftovers(tmp_path, target) == ["go"]
    assert reads > 0


# ------------------------------------------------------- Python 3.10 notes
class NoteLessError(RuntimeError):
    """An exception as on Python 3.10, where BaseException has no add_note."""

    @property
    def add_note(self):
        raise AttributeError("'NoteLessError' object has no attribute 'add_note'")


class Failing:
    n_joints, dt, diagnostics = 2, 1e-3, {}

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        if t >= 0.005:
            raise NoteLessError("sensor bus timeout")
        return np.zeros(2)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_log_note_is_attached_without_add_note(xy_table, compiled):
    """simulate's note on an error from user code is set as __notes__ where add_note is missing (3.10)."""
    with pytest.raises(NoteLessError, match="sensor bus timeout") as info:
        ar.simulate(Plant(xy_table), Failing(), Hold([0.0, 0.0]), 0.02, compiled=compiled)
    assert info.value.result.n_steps == 5
    assert info.value.__notes__ == ["simulate: stopped at t = 0.005 s; the log of the 5 steps before is on this "
                                    "exception's .result"]
