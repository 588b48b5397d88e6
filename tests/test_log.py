"""SimResult on disk: the path is used as given, bad paths fail before any work, a bad file is refused by name."""
import json
import os
import zipfile

import numpy as np
import pytest

from adaptive_rb._atomic import check_output_path, write_json
from adaptive_rb.log import _ARRAYS, SimResult


def make_result(n_steps=50, n=2, seed=0, diag=True) -> SimResult:
    """A synthetic log (no simulation): random arrays, a (N, n) and a (N, n, 3) diagnostic."""
    rng = np.random.default_rng(seed)
    arrays = {name: rng.standard_normal((n_steps, n)) for name in _ARRAYS[1:]}
    diags = {"s": rng.standard_normal((n_steps, n)), "friction_estimate": rng.standard_normal((n_steps, n, 3))} \
        if diag else {}
    return SimResult(t=np.arange(n_steps) * 1e-3, **arrays, diagnostics=diags,
                     meta={"robot": "xy_table", "controller": "pd", "joint_names": ["x", "y"][:n], "seed": seed})


def assert_same(a: SimResult, b: SimResult) -> None:
    for name in _ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for key in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[key], b.diagnostics[key], err_msg=key)
    assert a.meta == b.meta


def hidden_leftovers(directory) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


# ------------------------------------------------------------------ save
def test_save_round_trips_exactly_and_returns_the_path_given(tmp_path):
    res = make_result()
    path = tmp_path / "run.npz"
    assert res.save(path) == path
    assert_same(SimResult.load(path), res)
    assert hidden_leftovers(tmp_path) == []  # the temporary file was renamed, not left beside


@pytest.mark.parametrize("name", ["run", "run.dat", "run.npz.bak"])
def test_save_refuses_another_suffix_instead_of_appending_npz(tmp_path, name):
    """np.savez_compressed appends .npz to any other name: the file written was not the one asked for."""
    with pytest.raises(ValueError, match=r"SimResult.save path must end in '.npz'.*" + name.replace(".", r"\.")):
        make_result().save(tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_save_to_a_directory_is_refused_not_written_beside_it(tmp_path):
    target = tmp_path / "out.npz"
    target.mkdir()
    with pytest.raises(ValueError, match="must be a file, not a directory.*out.npz"):
        make_result().save(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"] and not any(target.iterdir())


def test_save_into_a_missing_directory_says_which(tmp_path):
    with pytest.raises(ValueError, match=r"the directory '.*nope' of '.*run.npz' does not exist"):
        make_result().save(tmp_path / "nope" / "run.npz")


def test_save_refuses_an_inconsistent_log(tmp_path):
    res = make_result(n_steps=20)
    res.u = res.u[:-1]
    with pytest.raises(ValueError, match=r"SimResult.save: array 'u' has 19 rows but t has 20"):
        res.save(tmp_path / "bad.npz")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------ check_output_path
def test_check_output_path_writes_nothing_and_names_the_owner(tmp_path):
    good = tmp_path / "a.npz"
    assert check_output_path(good, (".npz",), what="--save") == good
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match=r"--save must end in '.npz'"):
        check_output_path(tmp_path / "a.csv", (".npz",), what="--save")
    with pytest.raises(ValueError, match=r"--save must end in '.png', '.svg'"):
        check_output_path(tmp_path / "a", (".png", ".svg"), what="--save")
    with pytest.raises(ValueError, match="--save must be a file, not a directory"):
        check_output_path(tmp_path, what="--save")
    with pytest.raises(ValueError, match="--save: the directory .* does not exist"):
        check_output_path(tmp_path / "x" / "a.npz", what="--save")
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="--save: .*file' .* is not a directory"):
        check_output_path(tmp_path / "file" / "a.npz", what="--save")
    with pytest.raises(ValueError, match="--save must be a file path; got ''"):
        check_output_path("", what="--save")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into any directory")
def test_check_output_path_refuses_a_read_only_directory(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(ValueError, match="is not writable"):
            check_output_path(ro / "a.npz", what="--save")
    finally:
        ro.chmod(0o700)


def test_a_new_file_gets_the_usual_permissions_and_a_replaced_one_keeps_its_own(tmp_path):
    mask = os.umask(0o022)
    os.umask(mask)
    new = make_result().save(tmp_path / "new.npz")
    assert new.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0o600
    old = tmp_path / "old.npz"
    make_result().save(old)
    old.chmod(0o640)
    make_result(seed=1).save(old)
    assert old.stat().st_mode & 0o777 == 0o640


def test_write_json_is_complete_or_absent(tmp_path):
    path = write_json(tmp_path / "s.json", {"rms": [1e-6, 2.5e-6]}, indent=1)
    assert json.loads(path.read_text()) == {"rms": [1e-6, 2.5e-6]}
    with pytest.raises(ValueError, match="Out of range float"):
        write_json(path, {"rms": [float("nan")]}, allow_nan=False)
    assert json.loads(path.read_text()) == {"rms": [1e-6, 2.5e-6]}  # the old content survives
    assert hidden_leftovers(tmp_path) == []


def test_a_symlinked_target_is_followed_and_the_link_kept(tmp_path):
    real = tmp_path / "real.npz"
    link = tmp_path / "link.npz"
    make_result().save(real)
    link.symlink_to(real)
    make_result(seed=3).save(link)
    assert link.is_symlink()
    assert SimResult.load(real).meta["seed"] == 3


# ------------------------------------------------------------------ load
def test_load_refuses_a_file_that_is_not_an_npz(tmp_path):
    bad = tmp_path / "notes.npz"
    bad.write_text("hello, not a zip\n")
    with pytest.raises(ValueError, match=r"notes.npz: not a SimResult .npz file"):
        SimResult.load(bad)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty.npz: not a SimResult .npz file"):
        SimResult.load(empty)
    npy = tmp_path / "array.npz"
    with npy.open("wb") as fh:
        np.save(fh, np.zeros(3))  # a bare .npy array under an .npz name
    with pytest.raises(ValueError, match=r"array.npz: not a SimResult .npz file"):
        SimResult.load(npy)


def test_load_refuses_a_truncated_file(tmp_path):
    path = make_result(n_steps=2000).save(tmp_path / "run.npz")
    data = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"cut.npz: not a SimResult .npz file"):
        SimResult.load(cut)


def _rewrite(path, drop=(), replace=None):
    """Copy the .npz at ``path`` with members dropped or replaced (raw bytes, as another tool might write)."""
    replace = replace or {}
    out = path.with_name("edited.npz")
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            name = info.filename[:-4]
            if name in drop:
                continue
            if name in replace:
                import io

                buf = io.BytesIO()
                np.save(buf, replace[name])
                dst.writestr(info.filename, buf.getvalue())
            else:
                dst.writestr(info, src.read(info))
    return out


def test_load_names_a_missing_array(tmp_path):
    path = _rewrite(make_result().save(tmp_path / "run.npz"), drop=("tau",))
    with pytest.raises(ValueError, match=r"edited.npz: missing array 'tau'"):
        SimResult.load(path)


def test_load_names_a_missing_meta(tmp_path):
    path = _rewrite(make_result().save(tmp_path / "run.npz"), drop=("meta",))
    with pytest.raises(ValueError, match=r"edited.npz: missing array 'meta'"):
        SimResult.load(path)


@pytest.mark.parametrize("name, rows", [("u", 49), ("q_meas", 51), ("diag/s", 10)])
def test_load_refuses_arrays_of_inconsistent_length(tmp_path, name, rows):
    path = make_result(n_steps=50).save(tmp_path / "run.npz")
    path = _rewrite(path, replace={name: np.zeros((rows, 2))})
    with pytest.raises(ValueError, match=rf"edited.npz: array '{name}' has {rows} rows but t has 50"):
        SimResult.load(path)


def test_load_refuses_a_joint_count_that_differs_from_q(tmp_path):
    path = _rewrite(make_result(n_steps=50).save(tmp_path / "run.npz"), replace={"tau": np.zeros((50, 3))})
    with pytest.raises(ValueError, match=r"edited.npz: array 'tau' has shape \(50, 3\); expected \(50, 2\)"):
        SimResult.load(path)


def test_load_refuses_a_time_axis_that_does_not_increase(tmp_path):
    t = np.arange(50) * 1e-3
    t[10] = t[9]
    path = _rewrite(make_result(n_steps=50).save(tmp_path / "run.npz"), replace={"t": t})
    with pytest.raises(ValueError, match=r"edited.npz: t must be finite and strictly increasing; "
                                         r"t\[10\] = 0.009 after t\[9\] = 0.009"):
        SimResult.load(path)


def test_load_refuses_meta_that_is_not_json(tmp_path):
    path = _rewrite(make_result().save(tmp_path / "run.npz"), replace={"meta": np.array("{'robot': 'xy'")})
    with pytest.raises(ValueError, match=r"edited.npz: meta is not valid JSON"):
        SimResult.load(path)
    path = _rewrite(make_result().save(tmp_path / "run.npz"), replace={"meta": np.array("[1, 2]")})
    with pytest.raises(ValueError, match=r"edited.npz: meta must be a JSON object; got list"):
        SimResult.load(path)


# ------------------------------------------------------------------- csv
def test_to_csv_returns_the_path_and_leaves_no_temporary_file(tmp_path):
    res = make_result(n_steps=30)
    path = res.to_csv(tmp_path / "run.csv")
    assert path == tmp_path / "run.csv"
    lines = path.read_text().splitlines()
    assert lines[0].startswith("t,q[x],q[y]") and len(lines) == 31
    np.testing.assert_allclose(float(lines[5].split(",")[1]), res.q[4, 0], rtol=1e-15)
    assert hidden_leftovers(tmp_path) == []


def test_to_csv_to_a_directory_is_refused(tmp_path):
    with pytest.raises(ValueError, match="SimResult.to_csv path must be a file, not a directory"):
        make_result().to_csv(tmp_path)
