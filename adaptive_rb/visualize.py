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

__all__ = ["SceneRecorder", "build_scene", "make_animation", "export_html", "replay_data", "unpack_commands",
           "live", "LiveReplay", "GHOST_COLOR", "DEFAULT_FPS", "PLOT_BUCKETS"]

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


def _joint_markers(robot: Robot, links: set[int] | None = None) -> pin.GeometryModel:
    """Primitive geometry from the kinematic tree: a sphere at every joint, a capsule per link.

    A link's capsule runs from its joint to each child joint (to twice its centre of mass for a
    leaf link). ``links`` limits the capsules to those joints' links (all when None).
    """
    import coal

    model = robot.model
    geom = pin.GeometryModel()
    color = np.array([0.2, 0.4, 0.8, 1.0])

    def add(name, parent, placement, shape):
        obj = pin.GeometryObject(name, parent, placement, shape)
        obj.meshColor = color
        geom.addGeometryObject(obj)

    children: dict[int, list[int]] = {}
    for i in range(1, model.njoints):
        children.setdefault(model.parents[i], []).append(i)
    for i in range(1, model.njoints):
        add(f"joint_marker_{i}", i, pin.SE3.Identity(), coal.Sphere(0.03))
    for i in range(0 if links is None else 1, model.njoints):
        if links is not None and i not in links:
            continue
        ends = [model.jointPlacements[c].translation for c in children.get(i, [])]
        if not ends and i > 0:
            ends = [2.0 * model.inertias[i].lever]
        for c, end in enumerate(ends):
            length = float(np.linalg.norm(end))
            if length < 1e-6:
                continue
            z = np.asarray(end) / length
            rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).matrix()
            add(f"link_capsule_{i}_{c}", i, pin.SE3(rot, 0.5 * np.asarray(end)), coal.Capsule(0.015, length))
    return geom


def _urdf_text(robot: Robot) -> tuple[str, Path | None] | None:
    """The URDF ``robot`` was loaded from (its text and directory), or None for a preset/registry name."""
    src = getattr(robot, "source", "") or ""
    if "<robot" in src:
        return src, None
    path = Path(src)
    if src and path.suffix.lower() in (".urdf", ".xml") and path.is_file():
        return path.read_text(), path.parent
    return None


def _resolve_mesh(filename: str, base: Path | None) -> Path | None:
    """Where a URDF ``<mesh filename>`` points on disk (package:// searched above the URDF), or None."""
    name = filename
    if name.startswith("file://"):
        name = name[len("file://"):]
    if name.startswith("package://"):
        rest = name[len("package://"):]
        rel = Path(rest.split("/", 1)[1]) if "/" in rest else Path(rest)
        roots = [base, *(base.parents if base is not None else [])] if base is not None else []
        for root in roots:
            for cand in (root / rest, root / rel):
                if cand.is_file():
                    return cand
        return None
    cand = Path(name)
    if not cand.is_absolute() and base is not None:
        cand = base / cand
    return cand if cand.is_file() else None


def _missing_mesh_fallback(robot: Robot) -> pin.GeometryModel | None:
    """If the robot's URDF names mesh files that are not on disk: warn, and build what can be drawn.

    The ``<visual>`` elements whose mesh is missing are dropped, the rest is built on
    ``robot.model``, and every link that lost a visual gets the primitive skeleton
    (:func:`_joint_markers`). None when the URDF names no missing mesh.
    """
    import warnings
    import xml.etree.ElementTree as ET

    found = _urdf_text(robot)
    if found is None:
        return None
    text, base = found
    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return None
    missing, lost_links = [], set()
    for link in root.iter("link"):
        for vis in list(link.findall("visual")):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            fname = mesh.get("filename", "")
            if _resolve_mesh(fname, base) is None:
                missing.append(fname)
                lost_links.add(link.get("name", ""))
                link.remove(vis)
    if not missing:
        return None
    where = "URDF string" if base is None else f"URDF {robot.source!r}"
    warnings.warn(f"{where}: {len(missing)} mesh file(s) not found, drawing those links as capsules and joint "
                  f"spheres instead: {', '.join(sorted(set(missing)))}", UserWarning, stacklevel=3)
    joints = set()
    for f in robot.model.frames:  # links by the joint that moves them (a reduced model keeps their frames)
        if f.name in lost_links:
            joints.add(int(f.parentJoint) if hasattr(f, "parentJoint") else int(f.parent))
    geom = None
    try:
        geom = pin.buildGeomFromUrdfString(robot.model, ET.tostring(root, encoding="unicode"),
                                           pin.GeometryType.VISUAL,
                                           package_dirs=[] if base is None else [str(base)])
    except Exception:  # the rest does not build either: the skeleton alone
        geom = None
    skeleton = _joint_markers(robot, links=joints if geom is not None else None)
    if geom is None:
        return skeleton
    for obj in skeleton.geometryObjects:
        geom.addGeometryObject(obj)
    return geom


def _visual_model(robot: Robot) -> pin.GeometryModel:
    """``robot.visual_model``; else example-robot-data's meshes rebuilt on ``robot.model``; else primitives.

    A URDF whose mesh files are missing warns, naming them, and falls back to primitive
    geometry for those links (:func:`_missing_mesh_fallback`).
    """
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
    fallback = _missing_mesh_fallback(robot)
    if fallback is not None:
        return fallback
    return _joint_markers(robot)


_MESH_CACHE: dict[tuple[str, float], list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}


def _mesh_parts(path: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A mesh file as (rgba (4,), vertices (V, 3) float32, faces (F, 3)) per colour, vertices merged.

    The file's own node transforms are applied (its units: trimesh converts a DAE's to metres);
    Pinocchio's ``meshScale`` stays in the node transform, as for meshcat's own loader.
    """
    import trimesh

    p = Path(path)
    key = (str(p.resolve()), p.stat().st_mtime)
    if key in _MESH_CACHE:
        return _MESH_CACHE[key]
    scene = trimesh.load(str(p), force="scene")
    groups: dict[tuple, list] = {}
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        mesh = scene.geometry[name]
        if not isinstance(mesh, trimesh.Trimesh) or not len(mesh.faces):
            continue
        mesh = mesh.copy()
        mesh.apply_transform(transform)
        color = None
        visual = mesh.visual
        material = getattr(visual, "material", None)
        if material is not None and getattr(material, "main_color", None) is not None:
            color = tuple(int(c) for c in material.main_color)
        elif getattr(visual, "kind", None) in ("face", "vertex"):
            color = tuple(int(c) for c in visual.face_colors[0])
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
        groups.setdefault(color, []).append(mesh)
    parts = []
    for color, meshes in groups.items():
        mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        rgba = np.array(color if color is not None else (-1, -1, -1, -1), dtype=float) / 255.0
        parts.append((rgba, np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces)))
    _MESH_CACHE[key] = parts
    return parts


def _packed_mesh(vertices: np.ndarray, faces: np.ndarray, rgba, uuid: str) -> dict:
    """A three.js BufferGeometry + MeshPhong object, indices in 16 bits when they fit (msgpack-lite ext 0x14)."""
    import umsgpack

    index = faces.astype(np.uint16 if len(vertices) < 65536 else np.uint32)
    itype, icode = ("Uint16Array", 0x14) if index.dtype == np.uint16 else ("Uint32Array", 0x16)
    color = int(round(255 * rgba[0])) * 65536 + int(round(255 * rgba[1])) * 256 + int(round(255 * rgba[2]))
    material = {"uuid": uuid + "-m", "type": "MeshPhongMaterial", "color": color, "vertexColors": False,
                "side": 2, "shininess": 30}
    if rgba[3] < 1.0:
        material.update(transparent=True, opacity=float(rgba[3]))
    return {
        "metadata": {"version": 4.5, "type": "Object"},
        "geometries": [{"uuid": uuid + "-g", "type": "BufferGeometry", "data": {
            "attributes": {"position": {"itemSize": 3, "type": "Float32Array", "normalized": False,
                                        "array": umsgpack.Ext(0x17, np.ascontiguousarray(vertices).tobytes())}},
            "index": {"itemSize": 1, "type": itype, "normalized": False,
                      "array": umsgpack.Ext(icode, np.ascontiguousarray(index).tobytes())}}}],
        "materials": [material],
        "object": {"uuid": uuid, "type": "Mesh", "geometry": uuid + "-g", "material": uuid + "-m",
                   "matrix": [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]},
    }


def _compact_meshes(viewer, viz, color=None) -> None:
    """Re-send ``viz``'s mesh files as binary triangle meshes, one object per material colour.

    meshcat's loader ships a DAE as its XML text (1–2 MB a Panda link, normals and all);
    float32 vertices and 16-bit indices are a fifth of that, and decode without a parser.
    A file that does not load is left as meshcat sent it.
    """
    import uuid as _uuid

    for obj in viz.visual_model.geometryObjects:
        if not obj.meshPath or Path(obj.meshPath).suffix.lower() not in (".dae", ".obj", ".stl"):
            continue
        try:
            parts = _mesh_parts(obj.meshPath)
        except Exception:  # keep meshcat's own copy
            continue
        if not parts:
            continue
        node = viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)
        override = color is not None or obj.overrideMaterial
        for k, (rgba, vertices, faces) in enumerate(parts):
            if override or rgba[0] < 0:
                rgba = np.asarray(color if color is not None else obj.meshColor, dtype=float)
            path = node if k == 0 else f"{node}/part{k}"
            packed = _packed_mesh(vertices, faces, rgba, str(_uuid.uuid1()))
            viewer.window.send(_RawObject(viewer[path].path, packed))


class _RawObject:
    """A ``set_object`` command with an already-lowered three.js object."""

    def __init__(self, path, obj):
        self.path, self.obj = path, obj

    def lower(self):
        return {"type": "set_object", "path": self.path.lower(), "object": self.obj}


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
        _compact_meshes(viewer, viz)
        ghost_viz = None
        if ghost:
            ghost_viz = MeshcatVisualizer(robot.model, None, _ghost_model(visual))
            ghost_viz.initViewer(viewer=viewer)
            ghost_viz.loadViewerModel(rootNodeName=_GHOST_NODE, visual_color=list(GHOST_COLOR))
            _compact_meshes(viewer, ghost_viz, color=GHOST_COLOR)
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

#: Points per plotted series in the HTML replay: each is the min and max of its slice of the log,
#: so spikes and chattering stay visible at any decimation.
PLOT_BUCKETS = 1000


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


def _b64f32(x) -> str:
    return base64.b64encode(np.ascontiguousarray(x, dtype=np.float32).tobytes()).decode("ascii")


def _envelope(x: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per bucket (rows ``starts[i]:starts[i+1]``) the min and max of ``x``, NaN-free."""
    x = np.where(np.isfinite(x), x, np.nan)
    filled = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
    return np.minimum.reduceat(filled, starts, axis=0), np.maximum.reduceat(filled, starts, axis=0)


def _limits(values: np.ndarray, window: np.ndarray, what: str) -> tuple[float, float, str]:
    """y limits of a linear axis: the whole range, unless a part (the transient, rare spikes) flattens the rest.

    Returns (lo, hi, note): the note says what was cut off, for the axis label.
    """
    v = values[np.isfinite(values)]
    if v.size == 0:
        return -1.0, 1.0, ""
    lo, hi = float(v.min()), float(v.max())
    note = ""
    w = values[window & np.isfinite(values)]
    if w.size >= 10:
        plo, phi = np.percentile(w, [0.5, 99.5])
        if hi - lo > 5 * max(phi - plo, 1e-300):
            lo, hi = float(plo), float(phi)
            note = f" ({what} clipped: range {v.min():.3g} … {v.max():.3g})"
    pad = 0.08 * max(hi - lo, abs(hi) * 1e-3, 1e-12)
    return lo - pad, hi + pad, note


def replay_data(res: SimResult, *, transient: float, units: Sequence[str], fps: float = DEFAULT_FPS,
                buckets: int = PLOT_BUCKETS) -> dict:
    """The HTML replay's plot data: per joint the e, |s| and F(t), u and τ envelopes, and their values at each frame.

    Parameters
    ----------
    res : SimResult
    transient : float
        s; shaded, and the axes' scale is chosen over t ≥ transient when the transient would flatten the rest.
    units : sequence of {"m", "rad"}
    fps : float
        Frames per simulated second of the animation (the cursor reads frame ``round(t · fps)``).
    buckets : int
        Points per series: each is the min and max of its slice of the log.

    Returns
    -------
    dict
        JSON-ready: ``t`` (buckets,) s, float32 base64; ``joints``: per joint ``name`` and ``axes``
        (``signal``, ``label``, ``unit``, ``log``, ``lo``, ``hi``, ``frame`` values and ``series``
        with ``lo``/``hi`` envelopes); ``signals``; ``fps``, ``nframes``, ``t0``, ``t1``, ``transient``.
    """
    n_steps = res.n_steps
    b = int(min(max(buckets, 1), n_steps))
    starts = np.unique(np.linspace(0, n_steps, b + 1).astype(int)[:-1])
    ends = np.append(starts[1:], n_steps)
    t_mid = res.t[(starts + ends - 1) // 2]
    frames = _frames(res, fps)
    window = res.t >= (transient if res.t[-1] >= transient else 0.0)
    names = res.meta.get("joint_names") or [f"joint {j}" for j in range(res.n_joints)]
    d = res.diagnostics
    milli = {"m": "mm", "rad": "mrad"}
    effort = {"m": "N", "rad": "N·m"}
    rate = {"m": "m/s", "rad": "rad/s"}
    has_s = "s" in d
    has_f = "funnel_boundary" in d and bool(np.any(d["funnel_boundary"] > 0))
    e_all, e_hi_all = _envelope(1e3 * res.error, starts)
    u_lo_all, u_hi_all = _envelope(res.u, starts)
    tau_lo_all, tau_hi_all = _envelope(res.tau, starts)
    joints = []
    for j in range(res.n_joints):
        unit = units[j]
        axes = []
        e = 1e3 * res.error[:, j]
        lo, hi, note = _limits(e, window, "transient")
        axes.append({"signal": "e", "label": f"e = q − q_d [{milli[unit]}]{note}", "unit": milli[unit],
                     "log": False, "lo": lo, "hi": hi, "frame": _b64f32(e[frames]),
                     "series": [{"name": "e", "color": "#1f77b4", "dash": False,
                                 "lo": _b64f32(e_all[:, j]), "hi": _b64f32(e_hi_all[:, j])}]})
        if has_s:
            s_abs = np.abs(d["s"][:, j])
            series = []
            slo, shi = _envelope(s_abs, starts)
            series.append({"name": "|s|", "color": "#1f77b4", "dash": False, "lo": _b64f32(slo), "hi": _b64f32(shi)})
            top = [float(np.nanmax(s_abs))] if np.isfinite(s_abs).any() else [1.0]
            if has_f:
                fb = d["funnel_boundary"][:, j]
                flo, fhi = _envelope(fb, starts)
                series.append({"name": "F(t)", "color": "#000000", "dash": True, "lo": _b64f32(flo),
                               "hi": _b64f32(fhi)})
                top.append(float(np.nanmax(fb)))
            pos = s_abs[window & (s_abs > 0) & np.isfinite(s_abs)]
            floor = float(np.percentile(pos, 1)) if pos.size else 1e-9
            hi_s = max(max(top), floor * 10)
            axes.append({"signal": "s", "label": f"|s| and the funnel F(t) [{rate[unit]}], log scale",
                         "unit": rate[unit], "log": True, "lo": floor / 2, "hi": hi_s * 1.5,
                         "frame": _b64f32(s_abs[frames]), "series": series})
        u = res.u[:, j]
        lo, hi, note = _limits(np.concatenate([u, res.tau[:, j]]), np.concatenate([window, window]), "spikes")
        axes.append({"signal": "u", "label": f"u (command), τ (after the deadzone) [{effort[unit]}]{note}",
                     "unit": effort[unit], "log": False, "lo": lo, "hi": hi, "frame": _b64f32(u[frames]),
                     "series": [{"name": "u", "color": "#1f77b4", "dash": False, "lo": _b64f32(u_lo_all[:, j]),
                                 "hi": _b64f32(u_hi_all[:, j])},
                                {"name": "τ", "color": "#ff7f0e", "dash": False, "lo": _b64f32(tau_lo_all[:, j]),
                                 "hi": _b64f32(tau_hi_all[:, j])}]})
        joints.append({"name": str(names[j]), "axes": axes})
    signals = [["e", "error e"]] + ([["s", "|s| and F"]] if has_s else []) + [["u", "command u"]]
    return {"t": _b64f32(t_mid), "t0": float(res.t[0]), "t1": float(max(res.t[-1], res.t[0] + 1e-9)),
            "transient": float(transient), "fps": float(fps), "nframes": int(len(frames)),
            "joints": joints, "signals": signals}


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
