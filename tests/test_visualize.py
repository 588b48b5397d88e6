"""The HTML replay holds the robot's geometry, the reference ghost, the animation and the plots."""
import base64
import json
import re

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from adaptive_rb import _meshcat_scene, visualize
from adaptive_rb.experiments import prepare, run_controller
from adaptive_rb.model import load_robot

BLUE, ORANGE = 0x3366CC, 0xF28C26  # the URDF materials (0.2, 0.4, 0.8) and (0.95, 0.55, 0.15), as meshcat ints


@pytest.fixture(scope="module")
def xy_run():
    preset = prepare("xy_table", ["simulation.transient=0.25"], duration=1.0)  # the preset's 2 s would outlast it
    outcome = run_controller(preset, "robust_adaptive")
    return preset.build_robot(), outcome.result


@pytest.fixture(scope="module")
def xy_html(xy_run, tmp_path_factory):
    robot, res = xy_run
    path = tmp_path_factory.mktemp("html") / "xy.html"
    visualize.export_html(res, robot, path, fps=30)
    return path.read_text()


def block(text: str, name: str) -> str:
    m = re.search(rf'<script type="application/[a-z-]+" id="{name}"[^>]*>(.*?)</script>', text, re.S)
    assert m, f"no {name} block"
    return m.group(1)


def scene_commands(text: str) -> list[dict]:
    """The scene's meshcat commands, then the animation's (the page replays them in that order)."""
    return [umsgpack.unpackb(c) for name in ("meshcat-commands", "meshcat-animation")
            for c in visualize.unpack_commands(block(text, name))]


def shared_ghost(text: str) -> dict:
    return json.loads(block(text, "meshcat-shared").replace("<\\/", "</"))


def replay_data(text: str) -> dict:
    return json.loads(block(text, "replay-data").replace("<\\/", "</"))


def f32(b64: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype=np.float32)


def test_html_is_self_contained(xy_html):
    assert "MeshCat.Viewer" in xy_html and "handle_command_bytearray" in xy_html  # the viewer is inlined
    assert not re.search(r"<script[^>]+src=", xy_html)
    assert not re.search(r"<link[^>]+href=", xy_html)
    assert not re.search(r"https?://[^\s\"']*\.(js|css)", block(xy_html, "replay-data"))
    assert "DecompressionStream" in xy_html and "animator.time" in xy_html  # the page's own plot script


def test_replay_plot_data_is_the_log(xy_html, xy_run):
    """Each plotted point is the min and max of its slice of the log; the cursor values are the frames' samples."""
    _, res = xy_run
    data = replay_data(xy_html)
    t = f32(data["t"])
    assert len(t) == min(visualize.PLOT_BUCKETS, res.n_steps) and np.all(np.diff(t) > 0)
    frames = visualize._frames(res, 30)
    assert data["nframes"] == len(frames) and data["fps"] == 30
    for j, joint in enumerate(data["joints"]):
        axes = {a["signal"]: a for a in joint["axes"]}
        assert set(axes) == {"e", "s", "u"}
        e = axes["e"]["series"][0]
        lo, hi = f32(e["lo"]), f32(e["hi"])
        # xy_table is prismatic: e in mm; the envelope bounds every sample and reaches its extremes
        np.testing.assert_allclose(hi.max(), 1e3 * res.error[:, j].max(), rtol=1e-6)
        np.testing.assert_allclose(lo.min(), 1e3 * res.error[:, j].min(), rtol=1e-6)
        assert np.all(lo <= hi)
        np.testing.assert_allclose(f32(axes["e"]["frame"]), 1e3 * res.error[frames, j], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(f32(axes["u"]["frame"]), res.u[frames, j], rtol=1e-6, atol=1e-6)
        assert "[mm]" in axes["e"]["label"] and "[N]" in axes["u"]["label"] and "[m/s]" in axes["s"]["label"]
        assert axes["s"]["log"] and [s["name"] for s in axes["s"]["series"]] == ["|s|", "F(t)"]


def test_html_holds_the_robot_geometry_and_the_ghost(xy_html, xy_run):
    robot, _ = xy_run
    objects = {c["path"]: c["object"] for c in scene_commands(xy_html) if c["type"] == "set_object"}
    names = [g.name for g in robot.visual_model.geometryObjects]
    for name in names:
        obj = objects[f"/meshcat/robot/visuals/{name}"]
        assert obj["geometries"][0]["type"] == "BoxGeometry"
    base = objects[f"/meshcat/robot/visuals/{names[0]}"]["geometries"][0]
    # urdf/xy_table.urdf: base plate <box size="0.40 0.40 0.02"/>
    assert (base["width"], base["height"], base["depth"]) == pytest.approx((0.40, 0.40, 0.02))
    colours = {o["materials"][0]["color"] for p, o in objects.items() if p.startswith("/meshcat/robot/")}
    assert BLUE in colours and ORANGE in colours
    # the ghost shares the robot's geometry: no second copy is sent, the page pairs the nodes
    assert not [p for p in objects if p.startswith("/meshcat/reference/")]
    shared = shared_ghost(xy_html)
    moving = [g for g in robot.visual_model.geometryObjects if g.parentJoint != 0]
    assert sorted(shared["pairs"]) == sorted([f"/meshcat/reference/visuals/{g.name}", f"/meshcat/robot/visuals/{g.name}"]
                                             for g in moving)
    assert len(moving) >= 2 and shared["color"][3] == pytest.approx(visualize.GHOST_COLOR[3])
    ghost_moves = {c["path"] for c in scene_commands(xy_html) if c["type"] == "set_transform"}
    assert all(g in ghost_moves for g, _ in shared["pairs"])  # and its own pose


def test_animation_follows_q_and_the_ghost_follows_q_d(xy_html, xy_run):
    robot, res = xy_run
    cmds = scene_commands(xy_html)
    assert cmds[-1]["type"] == "set_animation"  # replayed after the objects it moves
    clips = {a["path"]: a["clip"] for a in cmds[-1]["animations"]}
    geoms = robot.visual_model.geometryObjects
    carriage = geoms[len(geoms) - 1]  # the Y carriage: moves with both axes
    frames = visualize._frames(res, 30)
    assert len(frames) == 30  # 1 s at 30 fps, decimated from 1000 steps
    data, gdata = robot.model.createData(), robot.visual_model.createData()
    gid = len(geoms) - 1
    for node, series in (("robot", res.q), ("reference", res.q_d)):
        clip = clips[f"/meshcat/{node}/visuals/{carriage.name}"]
        assert clip["fps"] == 30
        track = next(t for t in clip["tracks"] if t["name"] == ".position")
        assert [k["time"] for k in track["keys"]] == list(range(len(frames)))
        for key, k in zip(track["keys"][::7], frames[::7]):
            pin.forwardKinematics(robot.model, data, series[k])
            pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
            np.testing.assert_allclose(key["value"], gdata.oMg[gid].translation, atol=1e-12)
    # the robot lags its reference: their carriage tracks differ by the tracking error
    pos = lambda node: np.array([k["value"] for k in next(  # noqa: E731
        t for t in clips[f"/meshcat/{node}/visuals/{carriage.name}"]["tracks"] if t["name"] == ".position")["keys"]])
    np.testing.assert_allclose((pos("robot") - pos("reference"))[:, :2], res.error[frames], atol=1e-12)


def test_robot_without_visuals_gets_joint_markers_and_link_capsules(tmp_path):
    urdf = """<robot name="bare">
      <link name="base"/><link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
        ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3" effort="10" velocity="5"/></joint></robot>"""
    robot = load_robot(urdf)
    rec = visualize.SceneRecorder()
    import meshcat

    visualize.build_scene(meshcat.Visualizer(window=rec), robot)
    objects = [umsgpack.unpackb(c) for c in rec.commands()]
    kinds = [c["object"]["geometries"][0]["type"] for c in objects if c["type"] == "set_object"
             and c["object"]["geometries"]]
    assert kinds.count("SphereGeometry") == 2  # the robot's marker and the ghost's
    # a leaf link's capsule runs to twice its centre of mass; l1's is at the origin: no capsule
    assert kinds.count("BufferGeometry") == 0


def test_recorder_delete_drops_a_subtree():
    import meshcat
    import meshcat.geometry as g

    rec = visualize.SceneRecorder()
    vis = meshcat.Visualizer(window=rec)
    vis["a/b"].set_object(g.Box([1, 1, 1]))
    vis["a/c"].set_object(g.Sphere(1.0))
    vis["a/b"].delete()
    paths = [umsgpack.unpackb(c)["path"] for c in rec.commands()]
    assert paths == ["/meshcat/a/c"]


def test_export_rejects_a_run_of_another_robot(xy_run, tmp_path):
    _, res = xy_run
    one_joint = res.truncated(res.n_steps)
    for name in ("q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance"):
        setattr(one_joint, name, getattr(res, name)[:, :1])
    arm = prepare("two_link_arm").build_robot()
    with pytest.raises(ValueError, match="the run has 1 joints, robot 'two_link_arm' has 2"):
        visualize.export_html(one_joint, arm, tmp_path / "x.html")


# ------------------------------------------------------------------ figures
def test_plots_return_a_figure_and_write_only_when_given_a_path(tmp_path):
    from matplotlib.figure import Figure

    from adaptive_rb.plots import plot_comparison, plot_run
    from fake_logs import big_result

    res = big_result(400, seed=0, writer="x")
    res.diagnostics["funnel_boundary"] = np.full((400, 2), 0.5)
    fig = plot_run(res)
    assert isinstance(fig, Figure) and len(fig.axes) >= 3 * res.n_joints
    assert list(tmp_path.iterdir()) == []
    png, svg = tmp_path / "run.png", tmp_path / "cmp.svg"
    assert isinstance(plot_run(res, png), Figure)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert isinstance(plot_comparison({"pd": res}, svg, transient=0.1), Figure)
    assert b"<svg" in svg.read_bytes()[:400]  # the suffix picks the format
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp.svg", "run.png"]


def test_a_bad_figure_path_fails_before_drawing(tmp_path, monkeypatch):
    from adaptive_rb import plots
    from fake_logs import big_result

    res = big_result(50, seed=0, writer="x")
    monkeypatch.setattr(plots, "_run_figure", lambda *a, **k: pytest.fail("drew before checking the path"))
    with pytest.raises(ValueError, match=r"plot_run.path must end in '.png', '.pdf'.*got '.*run.txt'"):
        plots.plot_run(res, tmp_path / "run.txt")
    with pytest.raises(ValueError, match=r"plot_run.path must be a file, not a directory"):
        (tmp_path / "d.png").mkdir()
        plots.plot_run(res, tmp_path / "d.png")
    with pytest.raises(ValueError, match=r"plot_comparison.path: the directory '.*missing' .* does not exist"):
        plots.plot_comparison({"pd": res}, tmp_path / "missing" / "c.png")


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_plotting_leaves_matplotlib_backend_and_pyplot_alone(tmp_path):
    """The figures need no display and switch no backend: a program using another backend keeps it."""
    import subprocess
    import sys

    code = (
        "import sys; sys.path.insert(0, %r)\n"
        "import matplotlib; matplotlib.use('svg')\n"
        "import matplotlib.pyplot as plt\n"
        "from adaptive_rb.plots import plot_run\n"
        "from fake_logs import big_result\n"
        "fig = plot_run(big_result(100, 0, 'x'), %r)\n"
        "print(matplotlib.get_backend(), plt.get_fignums())\n"
    ) % (str(__import__("pathlib").Path(__file__).parent), str(tmp_path / "r.png"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["svg", "[]"]
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------------- html: RMS window, file
def page_rms(text: str) -> list[float]:
    """The RMS column of the side panel, in mm (xy_table's joints are prismatic)."""
    return [float(x) for x in re.findall(r"<tr><td>[^<]*</td><td>([-0-9.e+]+) mm</td>", text)]


def test_html_rms_is_summarize_after_the_transient_and_says_the_window(xy_run, tmp_path):
    from adaptive_rb.metrics import summarize

    robot, res = xy_run
    page = visualize.export_html(res, robot, tmp_path / "t.html", transient=0.5).read_text()
    after = 1e3 * np.array(summarize(res, 0.5)["rms_error"])
    whole = 1e3 * np.array(summarize(res, 0.0)["rms_error"])
    assert not np.allclose(after, whole, rtol=0.05)  # the transient matters on this run
    np.testing.assert_allclose(page_rms(page), after, rtol=5e-4)  # printed to 4 significant digits
    assert "over t &ge; 0.5 s (the first 0.5 s, the transient, excluded)" in page
    # a run that ends inside the transient is summarised whole, as the terminal's table does, and says it
    page = visualize.export_html(res, robot, tmp_path / "long.html", transient=2.0).read_text()
    np.testing.assert_allclose(page_rms(page), whole, rtol=5e-4)
    assert "over the whole run: it ended at t = 0.999 s, inside the transient of 2 s" in page


def test_html_transient_defaults_to_the_logged_one(xy_run, tmp_path, monkeypatch):
    robot, res = xy_run
    logged = res.truncated(res.n_steps)
    logged.meta["transient"] = 0.25
    page = visualize.export_html(logged, robot, tmp_path / "m.html").read_text()
    assert "over t &ge; 0.25 s" in page
    page = visualize.export_html(res, robot, tmp_path / "z.html").read_text()
    assert "over t &ge; 0 s (the whole run, no transient excluded)" in page


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), "2s"])
def test_html_refuses_a_bad_transient(xy_run, tmp_path, bad):
    robot, res = xy_run
    with pytest.raises(ValueError, match=r"export_html.transient must be a finite number of seconds >= 0; got"):
        visualize.export_html(res, robot, tmp_path / "x.html", transient=bad)
    assert list(tmp_path.iterdir()) == []


def test_html_path_is_checked_before_any_work(xy_run, tmp_path, monkeypatch):
    robot, res = xy_run
    monkeypatch.setattr(visualize, "build_scene", lambda *a, **k: pytest.fail("built the scene first"))
    with pytest.raises(ValueError, match=r"export_html.path must end in '.html', '.htm'.*got '.*replay.png'"):
        visualize.export_html(res, robot, tmp_path / "replay.png")
    with pytest.raises(ValueError, match=r"export_html.path: the directory '.*gone' .* does not exist"):
        visualize.export_html(res, robot, tmp_path / "gone" / "replay.html")


def test_a_failed_html_write_keeps_the_old_page(xy_run, tmp_path):
    """A write that fails half-way (here: a title the UTF-8 codec refuses) leaves the previous page whole."""
    robot, res = xy_run
    path = visualize.export_html(res, robot, tmp_path / "r.html")
    old = path.read_bytes()
    with pytest.raises(UnicodeEncodeError):
        visualize.export_html(res, robot, path, title="run \ud800")
    assert path.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]


MESHY = """<robot name="meshy">
  <link name="base"><visual><geometry><mesh filename="meshes/base.stl"/></geometry></visual></link>
  <link name="l1"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="meshes/l1.dae"/></geometry></visual></link>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://nowhere/l2.stl"/></geometry></visual></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
</robot>"""


def test_missing_meshes_warn_by_name_and_the_links_become_capsules(tmp_path):
    import coal
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.box((0.2, 0.2, 0.05)).export(tmp_path / "meshes" / "base.stl")  # this one exists
    (tmp_path / "meshy.urdf").write_text(MESHY)
    robot = load_robot(str(tmp_path / "meshy.urdf"))
    with pytest.warns(UserWarning, match=r"2 mesh file\(s\) not found.*meshes/l1.dae, package://nowhere/l2.stl"):
        geom = _meshcat_scene._visual_model(robot)
    names = [g.name for g in geom.geometryObjects]
    assert any(g.meshPath.endswith("base.stl") for g in geom.geometryObjects)  # the mesh that exists is kept
    capsules = {g.name: g for g in geom.geometryObjects if isinstance(g.geometry, coal.Capsule)}
    assert sorted(capsules) == ["link_capsule_1_0", "link_capsule_2_0"], names
    # each capsule spans its link: l1 from j1 to j2 (0.3 m up), the leaf l2 to twice its centre of mass
    q = np.array([0.4, -0.7])
    data, gdata = robot.model.createData(), geom.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, geom, gdata)
    for name, start, end in (("link_capsule_1_0", data.oMi[1].translation, data.oMi[2].translation),
                             ("link_capsule_2_0", data.oMi[2].translation, data.oMi[2].act(np.array([0.2, 0, 0])))):
        g = capsules[name]
        placement = gdata.oMg[geom.getGeometryId(name)]
        axis = placement.rotation[:, 2]
        half = g.geometry.halfLength
        np.testing.assert_allclose(placement.translation - half * axis, start, atol=1e-12)
        np.testing.assert_allclose(placement.translation + half * axis, end, atol=1e-12)
    # the replay warns too, and its scene holds the existing mesh and the capsules, drawn
    from fake_logs import big_result

    with pytest.warns(UserWarning, match=r"mesh file\(s\) not found"):
        page = visualize.export_html(big_result(200, 0, "x"), robot, tmp_path / "m.html").read_text()
    paths = {c["path"] for c in scene_commands(page) if c["type"] == "set_object"}
    assert {"/meshcat/robot/visuals/link_capsule_1_0", "/meshcat/robot/visuals/link_capsule_2_0",
            "/meshcat/robot/visuals/base_0"} <= paths


# ----------------------------------------------- figures: scales, units, labels
def fake_run(n: int, steps: int = 600, seed: int = 0, u_scale: float = 1.0):
    from adaptive_rb.log import _ARRAYS, SimResult

    rng = np.random.default_rng(seed)
    arrays = {name: 1e-3 * rng.standard_normal((steps, n)) for name in _ARRAYS[1:]}
    t = np.arange(steps) * 1e-3
    arrays["u"] = np.sin(2 * np.pi * t)[:, None] * np.ones(n) + 0.01 * rng.standard_normal((steps, n))
    arrays["u"] *= u_scale
    d = {"s": 1e-2 * rng.standard_normal((steps, n)), "funnel_boundary": np.full((steps, n), 0.05),
         "bound_estimate": np.abs(rng.standard_normal((steps, n, 4))),
         "funnel_gain": np.abs(rng.standard_normal((steps, n)))}
    return SimResult(t=t, **arrays, diagnostics=d, meta={"joint_names": [f"chain_joint_{i + 1}" for i in range(n)],
                                                         "units": ["rad"] * n, "control_dt": 1e-3})


def joint_label_overlaps(fig, marker="chain_joint") -> list[tuple[str, str]]:
    """Pairs of drawn texts (ticks, axis labels, titles, in-axes texts) that overlap, one of them naming a joint."""
    import itertools

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    texts = []
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        for kind, group in (("x", ax.get_xticklabels()), ("y", ax.get_yticklabels()),
                            ("label", [ax.xaxis.label, ax.yaxis.label, ax.title, *ax.texts])):
            texts += [(t.get_text(), t.get_window_extent(renderer), k, kind) for t in group
                      if t.get_visible() and t.get_text().strip()]
    bad = []
    for (a, ba, ka, ta), (b, bb, kb, tb) in itertools.combinations(texts, 2):
        w, h = min(ba.x1, bb.x1) - max(ba.x0, bb.x0), min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
        if w > 1 and h > 1 and (marker in a or marker in b):  # more than a pixel each way
            bad.append((a, b))
    return bad


@pytest.mark.parametrize("n", [pytest.param(7, marks=pytest.mark.slow), pytest.param(12, marks=pytest.mark.slow)])  # three full figures each
def test_joint_labels_do_not_overlap_up_to_12_joints(n):
    from adaptive_rb import plots

    results = {c: fake_run(n, seed=i) for i, c in enumerate(["pd", "adaptive", "robust_adaptive", "sliding_mode"])}
    for name, fig in (("plot_comparison", plots.plot_comparison(results, transient=0.1)),
                      ("plot_run", plots.plot_run(results["robust_adaptive"])),
                      ("plot_tradeoff", plots.plot_tradeoff(results))):
        assert joint_label_overlaps(fig) == [], name


def test_a_chattering_controller_neither_sets_the_command_scale_nor_flattens_the_error():
    from adaptive_rb import plots

    smooth = fake_run(1, steps=2000, seed=0)                 # |u| ≤ 1.05
    chatter = fake_run(1, steps=2000, seed=1)
    chatter.u[:, 0] = 100.0 * np.where(np.arange(2000) % 2, 1.0, -1.0)  # sign switching at ±100
    chatter.q[:, 0] = chatter.q_d[:, 0] + 0.5                # and a poor, large error
    fig = plots.plot_comparison({"adaptive": smooth, "sliding_mode": chatter}, transient=0.1)
    ax_e, ax_u = fig.axes[1], fig.axes[2]
    lo, hi = ax_u.get_ylim()
    assert hi - lo < 3.0, (lo, hi)                            # the smooth command's scale, not ±100
    labels = [t.get_text() for t in ax_u.get_legend().get_texts()]
    assert any(t.startswith("sliding_mode (clipped: -100 … 100 N·m)") for t in labels), labels
    assert "adaptive" in labels
    assert ax_e.get_yscale() == "log"                         # |e| of 0.5 rad and of 1 mrad both readable
    assert "[mrad]" in ax_e.get_ylabel()


def test_estimate_panels_have_units():
    from adaptive_rb import plots

    fig = plots.plot_run(fake_run(1))
    labels = [ax.get_ylabel() for ax in fig.axes]
    legends = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert "ρ̂ [N·m]" in labels and "K̂ (K̂·φ in N·m)" in labels
    assert {"K̂0 [N·m·s²/rad]", "K̂1 [N·m·s/rad]", "K̂2 [N·m]", "K̂3 [N·m]"} <= set(legends)


def test_tradeoff_places_each_controller_at_its_metrics(tmp_path):
    from adaptive_rb import plots
    from adaptive_rb.metrics import chattering, rms_error

    results = {"adaptive": fake_run(2, seed=0), "sliding_mode": fake_run(2, seed=1, u_scale=30.0)}
    fig = plots.plot_tradeoff(results, tmp_path / "t.png", transient=0.2)
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    for j, ax in enumerate(fig.axes[:2]):
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        assert ax.get_xlabel() == "chattering: total variation of u [N·m/s]"
        assert ax.get_ylabel() == "RMS error, t ≥ 0.2 s [mrad]"
        for line in ax.get_lines():
            res = results[line.get_label()]
            np.testing.assert_allclose(line.get_xdata()[0], chattering(res, 0.2)[j], rtol=1e-12)
            np.testing.assert_allclose(line.get_ydata()[0], 1e3 * rms_error(res, 0.2)[j], rtol=1e-12)
    with pytest.raises(TypeError, match="plot_tradeoff.comparison_or_results must be"):
        plots.plot_tradeoff([1, 2])
