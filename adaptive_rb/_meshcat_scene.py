"""The meshcat scene of a run: the robot's visual geometry (its meshes, or a sphere per joint and a capsule
per link when it has none or they are missing), the translucent ghost of the reference, the camera, a
recorder that keeps the scene instead of sending it, and the animation of q and q_d.

Used by :mod:`adaptive_rb.visualize` (the HTML and live replays), which re-exports the public names.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from .log import SimResult
from .model import Robot

__all__ = ["SceneRecorder", "build_scene", "make_animation", "GHOST_COLOR", "DEFAULT_FPS"]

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
