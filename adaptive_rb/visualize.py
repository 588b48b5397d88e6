"""Meshcat replay of a run: the robot, a ghost of the reference q_d, and the controller's signals.

- :func:`export_html` writes one self-contained HTML file (no server, no network):
  the 3-D scene with a meshcat animation of the run (decimated to ~30 fps) beside
  canvas plots of e(t), |s| against the funnel F(t), and u with a cursor at the
  animation's time, plus the RMS figures.
- :func:`live` starts meshcat's own server (zmq + websocket), prints nothing on
  stdout, and returns a :class:`LiveReplay` whose :meth:`~LiveReplay.play` streams
  the run to every connected browser in real time.

The robot is drawn with Pinocchio's ``MeshcatVisualizer`` from ``robot.model`` and
``robot.visual_model`` (boxes, cylinders and meshes); the reference is a second,
translucent green copy driven by q_d. A robot without visual geometry (or whose
URDF names mesh files that are missing: a warning names them) gets a sphere at every
joint and a capsule along every link.

The scene (geometry, ghost, camera, animation) is built in ``_meshcat_scene.py`` and the plotted
signals in ``_replay_data.py``; this module writes the page and serves the live replay, and re-exports
their public names.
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

from ._atomic import check_output_path, write_text
from ._meshcat_scene import (_GHOST_NODE, _ROBOT_NODE, DEFAULT_FPS, GHOST_COLOR, SceneRecorder, _frames,
                             build_scene, make_animation)
from ._replay_data import PLOT_BUCKETS, _metrics_rows, replay_data
from .log import SimResult
from .model import Robot

__all__ = ["SceneRecorder", "build_scene", "make_animation", "export_html", "replay_data", "unpack_commands",
           "live", "LiveReplay", "GHOST_COLOR", "DEFAULT_FPS", "PLOT_BUCKETS"]


_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; display: flex; font-family: sans-serif; font-size: 13px; }}
  #meshcat-pane {{ width: 60vw; height: 100vh; overflow: hidden; position: relative; }}
  #side {{ width: 40vw; height: 100vh; overflow-y: auto; padding: 8px 12px; box-sizing: border-box; }}
  #plots canvas {{ width: 100%; display: block; cursor: col-resize; }}
  .joint-name {{ font-weight: bold; margin: 6px 0 0 0; }}
  #plot-controls label {{ white-space: nowrap; display: inline-block; margin-right: 6px; }}
  #replay-status {{ color: #a00; }}
  table {{ border-collapse: collapse; }} td, th {{ padding: 2px 8px; border-bottom: 1px solid #ddd; text-align: right; }}
  .dg.ac {{ right: 40vw !important; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="side">
<h3>{title}</h3>
<p>{caption}</p>
<p id="replay-status">Loading the 3-D scene&hellip;</p>
{metrics}
<p>{plot_caption}</p>
<div id="plot-controls"></div>
<div id="plots"></div>
</div>
<script>
{meshcat_js}
</script>
<script type="application/octet-stream" id="meshcat-commands" data-encoding="gzip">{commands}</script>
<script type="application/octet-stream" id="meshcat-animation" data-encoding="gzip">{animation}</script>
<script type="application/json" id="meshcat-shared">{shared}</script>
<script type="application/json" id="replay-data">{data}</script>
<script>
{replay_js}
</script>
</body>
</html>
"""


def _meshcat_js() -> str:
    import meshcat

    return (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text()


def _replay_js() -> str:
    return (Path(__file__).parent / "replay.js").read_text()


def _pack(blobs: Sequence[bytes]) -> str:
    """msgpack commands as one gzip stream (uint32 LE length before each), base64: the page inflates it."""
    import gzip
    import struct

    raw = b"".join(struct.pack("<I", len(b)) + b for b in blobs)
    return base64.b64encode(gzip.compress(raw, compresslevel=9, mtime=0)).decode("ascii") if raw else ""


def unpack_commands(text: str) -> list[bytes]:
    """The msgpack commands of a ``meshcat-commands`` / ``meshcat-animation`` block (inverse of the writer)."""
    import gzip
    import struct

    text = text.strip()
    if not text:
        return []
    raw, out, off = gzip.decompress(base64.b64decode(text)), [], 0
    while off < len(raw):
        (n,) = struct.unpack_from("<I", raw, off)
        out.append(raw[off + 4: off + 4 + n])
        off += 4 + n
    return out


def export_html(res: SimResult, robot: Robot, path: str | Path, *, fps: float = DEFAULT_FPS,
                ghost: bool = True, transient: float | None = None, units: Sequence[str] | None = None,
                title: str | None = None, repetitions: int = 1) -> Path:
    """Write a self-contained HTML replay of ``res``: meshcat scene + animation + signal plots.

    The plots (e, |s| against F(t), u and τ per joint, one axis each at a fixed height, with
    a joint and signal selector) are drawn by the page on <canvas> and carry a cursor at
    meshcat's animation time; clicking an axis seeks the animation. The page works offline.

    Parameters
    ----------
    res : SimResult
    robot : Robot
        The robot that was simulated (its ``model`` must match ``res``). A URDF whose mesh files
        are missing warns, naming them, and those links are drawn as capsules and joint spheres.
    path : str or Path
        Ends in ``.html`` or ``.htm``; checked before any work, written atomically (a
        reader sees the old page or the new one, never a partial one).
    fps : float
        Animation frames per simulated second (the run is decimated to it).
    ghost : bool
        Draw the reference q_d as a translucent green robot (it shares the robot's meshes).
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

    Notes
    -----
    Size: meshes are sent once, as float32 vertices and 16-bit indices (the ghost reuses the
    robot's geometry in the browser), the scene and the animation are gzip-compressed (the
    page inflates them with the browser's ``DecompressionStream``), and each plotted series
    is :data:`PLOT_BUCKETS` min/max pairs. A 10 s Panda replay is about 3 MB.
    """
    import meshcat

    from .experiments import joint_units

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
    if res.n_steps == 0:
        raise ValueError("export_html: cannot replay a run with no logged step")
    rec = SceneRecorder()
    viewer = meshcat.Visualizer(window=rec)
    viz, ghost_viz = build_scene(viewer, robot, ghost=ghost)
    viz.display(res.q[0])
    if ghost_viz is not None:
        ghost_viz.display(res.q_d[0])
    viewer.set_animation(make_animation(viewer, res, viz, ghost_viz, fps), play=True, repetitions=int(repetitions))
    pairs = _share_ghost(rec) if ghost_viz is not None else []
    title = title or f"{res.meta.get('robot', robot.name)}: {res.meta.get('controller', '')}"
    caption = (f"{res.t[-1] + res.meta.get('control_dt', 0.0):.3g} s simulated, status {html.escape(res.status)}. "
               f"Solid robot: q(t); translucent green: the reference q_d(t). "
               f"Animation at {fps:g} frames per simulated second (meshcat's Animations panel replays it).")
    plot_caption = ("Red line: the animation's time (click or drag on a plot to seek). Each trace is the min–max "
                    f"envelope of the log over {min(PLOT_BUCKETS, res.n_steps)} slices; shaded: the transient.")
    data = json.dumps(replay_data(res, transient=transient, units=units, fps=fps))
    blobs = rec.commands()
    animation = [blobs.pop()] if rec.animation is not None else []
    shared = json.dumps({"pairs": pairs, "color": list(GHOST_COLOR)})
    page = _PAGE.format(title=html.escape(title), caption=caption, metrics=_metrics_rows(res, transient, units),
                        plot_caption=plot_caption, meshcat_js=_meshcat_js(), commands=_pack(blobs),
                        animation=_pack(animation), shared=shared.replace("</", "<\\/"),
                        data=data.replace("</", "<\\/"), replay_js=_replay_js())
    return write_text(path, page, what="export_html.path")


def _share_ghost(rec: SceneRecorder) -> list[list[str]]:
    """Drop the ghost's copies of the robot's geometry from ``rec``; return the (ghost, robot) node pairs.

    The page gives each ghost node a mesh sharing the robot node's geometry, in the ghost's
    translucent material, so the meshes are sent once.
    """
    import umsgpack

    pairs = []
    prefix_g, prefix_r = f"/meshcat/{_GHOST_NODE}/", f"/meshcat/{_ROBOT_NODE}/"
    for path, node in rec.nodes.items():
        if not path.startswith(prefix_g) or node["object"] is None:
            continue
        twin = rec.nodes.get(prefix_r + path[len(prefix_g):])
        if twin is None or twin["object"] is None:
            continue
        ghost_obj = umsgpack.unpackb(node["object"])["object"]
        robot_obj = umsgpack.unpackb(twin["object"])["object"]
        if ghost_obj.get("object", {}).get("type") != "Mesh" or robot_obj.get("object", {}).get("type") != "Mesh":
            continue  # meshcat's DAE loader objects and the like: keep the ghost's own copy
        node["object"] = None
        pairs.append([path, prefix_r + path[len(prefix_g):]])
    return pairs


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