"""Meshcat replay of a run: the robot, a ghost of the reference q_d, and the controller's signals.

- :func:`export_html` writes one self-contained HTML file (no server, no network):
  the 3-D scene with a meshcat animation of the run (decimated to ~30 fps) beside
  an inline PNG of e(t), |s| against the funnel F(t), and u, plus the RMS figures.
- :func:`live` starts meshcat's own server (zmq + websocket), prints nothing on
  stdout, and returns a :class:`LiveReplay` whose :meth:`~LiveReplay.play` streams
  the run to every connected browser in real time.

The robot is drawn with Pinocchio's ``MeshcatVisualizer`` from ``robot.model`` and
``robot.visual_model`` (boxes, cylinders and meshes); the reference is a second,
translucent green copy driven by q_d. A robot without visual geometry gets a
sphere at every joint.
"""
from __future__ import annotations

import base64
import contextlib
import html
import json
import signal
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from ._atomic import check_output_path, write_text
from .log import SimResult
from .model import Robot

__all__ = ["SceneRecorder", "build_scene", "make_animation", "export_html", "live", "LiveReplay",
           "GHOST_COLOR", "DEFAULT_FPS"]

#: RGBA of the reference ghost.
GHOST_COLOR = (0.15, 0.85, 0.35, 0.35)
DEFAULT_FPS = 30
_ROBOT_NODE, _GHOST_NODE = "robot", "reference"


class SceneRecorder:
    """A stand-in for meshcat's ``ViewerWindow`` that keeps the scene instead of sending it.

    It mirrors what meshcat's server stores (per path: object, properties,
    transform; deletes drop a subtree) so that :meth:`commands` replays the final
    scene; the animation is kept apart and replayed last, after the objects it moves.
    """

    def __init__(self):
        self.nodes: dict[str, dict] = {}
        self.animation: bytes | None = None
        self.web_url = ""

    def send(self, command) -> None:
        import umsgpack

        data = command.lower()
        kind, path = data["type"], "/" + "/".join(p for p in data["path"].split("/") if p)
        packed = umsgpack.packb(data)
        if kind == "set_animation":
            self.animation = packed
            return
        if kind == "delete":
            for key in [k for k in self.nodes if k == path or k.startswith(path.rstrip("/") + "/")]:
                del self.nodes[key]
            return
        node = self.nodes.setdefault(path, {"object": None, "properties": [], "transform": None})
        if kind == "set_object":
            node["object"], node["properties"] = packed, []
        elif kind == "set_transform":
            node["transform"] = packed
        elif kind == "set_property":
            node["properties"].append(packed)
        else:  # pragma: no cover - meshcat has no other scene command
            raise ValueError(f"SceneRecorder cannot record meshcat command {kind!r}")

    def commands(self) -> list[bytes]:
        """msgpack blobs in replay order: every node's object, properties, transform; then the animation."""
        out = []
        for node in self.nodes.values():
            if node["object"] is not None:
                out.append(node["object"])
            out.extend(node["properties"])
            if node["transform"] is not None:
                out.append(node["transform"])
        if self.animation is not None:
            out.append(self.animation)
        return out


def _joint_markers(robot: Robot) -> pin.GeometryModel:
    """A sphere at every joint, for a robot without visual geometry."""
    import coal

    geom = pin.GeometryModel()
    for i in range(1, robot.model.njoints):
        obj = pin.GeometryObject(f"joint_marker_{i}", i, pin.SE3.Identity(), coal.Sphere(0.03))
        obj.meshColor = np.array([0.2, 0.4, 0.8, 1.0])
        geom.addGeometryObject(obj)
    return geom


def _visual_model(robot: Robot) -> pin.GeometryModel:
    """``robot.visual_model``; else example-robot-data's meshes rebuilt on ``robot.model``; else joint spheres."""
    if robot.visual_model is not None and robot.visual_model.ngeoms:
        return robot.visual_model
    try:
        import example_robot_data as erd
        from example_robot_data import robots_loader

        if robot.source in erd.ROBOTS:
            loader = robots_loader.ROBOTS[robot.source]()
            share = Path(loader.model_path).parent.parent  # package://example-robot-data/... resolves here
            geom = pin.buildGeomFromUrdf(robot.model, loader.df_path, pin.GeometryType.VISUAL,
                                         package_dirs=[str(share), loader.model_path])
            if geom.ngeoms:
                return geom
    except Exception:  # meshes are optional: fall back to markers
        pass
    return _joint_markers(robot)


def _ghost_model(visual: pin.GeometryModel) -> pin.GeometryModel:
    """The moving bodies of ``visual`` in the ghost colour (the fixed base is drawn once, by the robot)."""
    ghost = pin.GeometryModel()
    for obj in visual.geometryObjects:
        if obj.parentJoint == 0:
            continue
        obj = obj.copy()
        obj.meshColor = np.array(GHOST_COLOR)
        obj.overrideMaterial = True
        ghost.addGeometryObject(obj)
    return ghost


def build_scene(viewer, robot: Robot, ghost: bool = True):
    """Load the robot (and its reference ghost) into a ``meshcat.Visualizer``.

    Returns
    -------
    (MeshcatVisualizer, MeshcatVisualizer or None)
        Pinocchio visualizers of the robot (node ``robot``) and of the ghost (node ``reference``).
    """
    import warnings

    from pinocchio.visualize import MeshcatVisualizer

    visual = _visual_model(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "no get_image" and unsupported-geometry notes
        viz = MeshcatVisualizer(robot.model, None, visual)
        viz.initViewer(viewer=viewer)
        viz.loadViewerModel(rootNodeName=_ROBOT_NODE)
        ghost_viz = None
        if ghost:
            ghost_viz = MeshcatVisualizer(robot.model, None, _ghost_model(visual))
            ghost_viz.initViewer(viewer=viewer)
            ghost_viz.loadViewerModel(rootNodeName=_GHOST_NODE, visual_color=list(GHOST_COLOR))
    _aim_camera(viewer, viz, robot)
    return viz, ghost_viz


def _aim_camera(viewer, viz, robot: Robot) -> None:
    """Point meshcat's default camera at the robot, at a distance fitting its size."""
    import meshcat.transformations as tf

    q = robot.neutral()
    pin.forwardKinematics(viz.model, viz.data, q)
    pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
    pts = np.array([viz.visual_data.oMg[i].translation for i in range(viz.visual_model.ngeoms)] +
                   [viz.data.oMi[i].translation for i in range(robot.model.njoints)])
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    size = max(float(np.max(pts.max(axis=0) - pts.min(axis=0))), 0.3)
    viewer["/Cameras/default"].set_transform(tf.translation_matrix(center))
    # the camera's own frame is three.js's y-up: [x, up, −y]
    d = 1.6 * size
    viewer["/Cameras/default/rotated/<object>"].set_property("position", [0.9 * d, 0.7 * d, 0.9 * d])


def _frames(res: SimResult, fps: float) -> np.ndarray:
    """Indices of the samples shown at ``fps`` frames per second of simulated time."""
    if res.n_steps == 0:
        raise ValueError("cannot replay a run with no logged step")
    if not fps > 0:
        raise ValueError(f"fps must be > 0; got {fps!r}")
    times = np.arange(0.0, res.t[-1] + 1e-12, 1.0 / fps)
    return np.minimum(np.searchsorted(res.t, times), res.n_steps - 1)


def make_animation(viewer, res: SimResult, viz, ghost_viz=None, fps: float = DEFAULT_FPS):
    """A ``meshcat.animation.Animation`` of q (robot) and q_d (ghost), one frame per 1/fps s."""
    from meshcat.animation import Animation

    anim = Animation(default_framerate=int(round(fps)))
    saved = viz.viewer, (ghost_viz.viewer if ghost_viz is not None else None)
    try:
        for f, k in enumerate(_frames(res, fps)):
            frame = anim.at_frame(viewer, f)
            viz.viewer = frame
            viz.display(res.q[k])
            if ghost_viz is not None:
                ghost_viz.viewer = frame
                ghost_viz.display(res.q_d[k])
    finally:
        viz.viewer = saved[0]
        if ghost_viz is not None:
            ghost_viz.viewer = saved[1]
    return anim


def _metrics_rows(res: SimResult, transient: float, units: Sequence[str]) -> str:
    """The side panel's table: :func:`adaptive_rb.metrics.summarize` after ``transient``, and the window it used.

    A run that ended inside the transient (diverged or stopped) is summarised over all its
    steps, as the terminal's table does, and the page says so.
    """
    from .metrics import summarize

    if res.n_steps == 0:
        return ""
    t0 = transient if res.t[-1] >= transient else 0.0
    m = summarize(res, t0)
    names = res.meta.get("joint_names") or [str(j) for j in range(res.n_joints)]
    rows = ["<tr><th>joint</th><th>RMS e</th><th>max |e|</th><th>steps outside F</th></tr>"]
    for j, name in enumerate(names):
        u = {"m": "mm", "rad": "mrad"}[units[j]]
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{1e3 * m['rms_error'][j]:.4g} {u}</td>"
                    f"<td>{1e3 * m['max_error'][j]:.4g} {u}</td><td>{m['funnel_violations'][j]}</td></tr>")
    if t0 == transient:
        window = f"over t &ge; {t0:g} s" + (f" (the first {transient:g} s, the transient, excluded)" if t0 > 0
                                               else " (the whole run, no transient excluded)")
    else:
        window = (f"over the whole run: it ended at t = {res.t[-1]:g} s, inside the transient of {transient:g} s")
    return f'<p id="metrics-window">RMS and max |e| {window}</p><table>{"".join(rows)}</table>'



_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; display: flex; font-family: sans-serif; font-size: 13px; }}
  #meshcat-pane {{ width: 60vw; height: 100vh; overflow: hidden; position: relative; }}
  #side {{ width: 40vw; height: 100vh; overflow-y: auto; padding: 8px 12px; box-sizing: border-box; }}
  #side img {{ width: 100%; }}
  table {{ border-collapse: collapse; }} td, th {{ padding: 2px 8px; border-bottom: 1px solid #ddd; text-align: right; }}
  .dg.ac {{ right: 40vw !important; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="side">
<h3>{title}</h3>
<p>{caption}</p>
{metrics}
<img id="signals" alt="tracking error e(t), |s| against the funnel F(t), and the command u" src="data:image/png;base64,{png}">
</div>
<script>
{meshcat_js}
</script>
<script type="application/json" id="meshcat-commands">{commands}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = JSON.parse(document.getElementById("meshcat-commands").textContent);
for (var c = 0; c < commands.length; c++) {{
  var bin = atob(commands[c]);
  var bytes = new Uint8Array(bin.length);
  for (var i = 0; i < bin.length; i++) {{ bytes[i] = bin.charCodeAt(i); }}
  viewer.handle_command_bytearray(bytes);
}}
</script>
</body>
</html>
"""


def _meshcat_js() -> str:
    import meshcat

    return (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text()


def export_html(res: SimResult, robot: Robot, path: str | Path, *, plant=None, fps: float = DEFAULT_FPS,
                ghost: bool = True, transient: float | None = None, units: Sequence[str] | None = None,
                title: str | None = None, repetitions: int = 1) -> Path:
    """Write a self-contained HTML replay of ``res``: meshcat scene + animation + signal plots.

    Parameters
    ----------
    res : SimResult
    robot : Robot
        The robot that was simulated (its ``model`` must match ``res``).
    path : str or Path
        Ends in ``.html`` or ``.htm``; checked before any work, written atomically (a
        reader sees the old page or the new one, never a partial one).
    plant : Plant, optional
        Unused by the 3-D view; reserved for the true values in the plots.
    fps : float
        Animation frames per simulated second (the run is decimated to it).
    ghost : bool
        Draw the reference q_d as a translucent green robot.
    transient : float, optional
        s, ≥ 0; the RMS and max |e| in the side panel are
        :func:`adaptive_rb.metrics.summarize` over t ≥ transient (the terminal's figures), and
        the page states the window. Default: ``res.meta["transient"]`` if the log records one, else 0.
    units : sequence of {"m", "rad"}, optional
        Per joint (default: from the joint types).
    title : str, optional
    repetitions : int
        How many times the animation plays on load (meshcat's controls replay it).

    Returns
    -------
    Path
    """
    import meshcat

    from .experiments import joint_units
    from .plots import replay_png

    path = check_output_path(path, (".html", ".htm"), what="export_html.path")
    if res.n_joints != robot.nv:
        raise ValueError(f"export_html: the run has {res.n_joints} joints, robot {robot.name!r} has {robot.nv}")
    units = list(units) if units is not None else joint_units(robot)
    source = "export_html.transient" if transient is not None else "export_html: the log's meta['transient']"
    given = res.meta.get("transient", 0.0) if transient is None else transient
    try:
        transient = float(given)
    except (TypeError, ValueError):
        transient = float("nan")
    if not (np.isfinite(transient) and transient >= 0):
        raise ValueError(f"{source} must be a finite number of seconds >= 0; got {given!r}")
    rec = SceneRecorder()
    viewer = meshcat.Visualizer(window=rec)
    viz, ghost_viz = build_scene(viewer, robot, ghost=ghost)
    viz.display(res.q[0])
    if ghost_viz is not None:
        ghost_viz.display(res.q_d[0])
    viewer.set_animation(make_animation(viewer, res, viz, ghost_viz, fps), play=True, repetitions=int(repetitions))
    png = base64.b64encode(replay_png(res, transient=transient, units=units)).decode("ascii")
    title = title or f"{res.meta.get('robot', robot.name)}: {res.meta.get('controller', '')}"
    caption = (f"{res.t[-1] + res.meta.get('control_dt', 0.0):.3g} s simulated, status {html.escape(res.status)}. "
               f"Solid robot: q(t); translucent green: the reference q_d(t). "
               f"Animation at {fps:g} frames per simulated second (meshcat's Animations panel replays it).")
    commands = json.dumps([base64.b64encode(c).decode("ascii") for c in rec.commands()])
    page = _PAGE.format(title=html.escape(title), caption=caption, metrics=_metrics_rows(res, transient, units),
                        png=png, meshcat_js=_meshcat_js(), commands=commands.replace("</", "<\\/"))
    return write_text(path, page, what="export_html.path")


class LiveReplay:
    """A meshcat server showing the robot and its ghost; :meth:`play` streams the run.

    Attributes
    ----------
    url : str
        Open it in a browser.
    viewer : meshcat.Visualizer
    """

    def __init__(self, viewer, viz, ghost_viz, res: SimResult, fps: float):
        self.viewer, self.viz, self.ghost_viz, self.res, self.fps = viewer, viz, ghost_viz, res, fps
        self.url = viewer.url()

    def show(self, k: int) -> None:
        """Pose the robot at sample ``k`` of the run (and the ghost at q_d)."""
        self.viz.display(self.res.q[k])
        if self.ghost_viz is not None:
            self.ghost_viz.display(self.res.q_d[k])

    def play(self, speed: float = 1.0) -> None:
        """Stream the run once at ``speed`` × real time."""
        if not speed > 0:
            raise ValueError(f"LiveReplay.play speed must be > 0; got {speed!r}")
        start = time.perf_counter()
        for f, k in enumerate(_frames(self.res, self.fps)):
            self.show(k)
            delay = start + f / (self.fps * speed) - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    def serve_forever(self, speed: float = 1.0, pause: float = 1.0) -> None:
        """Replay the run in a loop until Ctrl-C or SIGTERM, then stop the server."""
        previous = signal.getsignal(signal.SIGTERM)

        def _stop(signum, frame):
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, _stop)
        try:
            while True:
                self.play(speed)
                time.sleep(pause)
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
            self.close()

    def close(self) -> None:
        """Stop meshcat's server process, if this replay started it."""
        proc = getattr(self.viewer.window, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except Exception:  # pragma: no cover - a server that ignores SIGTERM
                proc.kill()


def live(res: SimResult, robot: Robot, *, zmq_url: str | None = None, fps: float = DEFAULT_FPS,
         ghost: bool = True) -> LiveReplay:
    """Start (or connect to, with ``zmq_url``) a meshcat server and pose the robot at t = 0.

    meshcat prints its URL on stdout; it is redirected to stderr here so that a
    ``--json`` stdout stays clean. Read the URL from :attr:`LiveReplay.url`.
    """
    import meshcat

    with contextlib.redirect_stdout(sys.stderr):
        viewer = meshcat.Visualizer(zmq_url=zmq_url)
    viz, ghost_viz = build_scene(viewer, robot, ghost=ghost)
    replay = LiveReplay(viewer, viz, ghost_viz, res, fps)
    replay.show(0)
    return replay
