"""The robot in the viewer: its URDF's visual geometry, loaded and drawn by
Pinocchio (``buildGeomFromUrdfString`` and ``MeshcatVisualizer``), placed in
the view's scene frame by its ``scene_M_root`` (the screen frame for laser spots,
the root itself for the kinds without a screen).

Joint values map to the URDF model's joints by name; joints off the chain
(e.g. Panda's fingers) stay at Pinocchio's neutral configuration. By default
only the links that move with the chain and the base they stand on are drawn
(:func:`drawn_links`): a dual-arm robot's other arm and head would only make
the scene file larger.
"""

from __future__ import annotations

import logging
import sys
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
from lxml import etree

from calib.errors import UrdfError
from calib.model.bundled import example_robot_data_dir
from calib.model.urdf import is_shipped
from calib.measurements.kinds.marks import Model
from calib.viz.meshcat_package import meshcat

log = logging.getLogger(__name__)

ROBOT = "robot"
"""The robot's node under ``/meshcat``."""


def meshcat_visualizer() -> type:
    """Pinocchio's ``MeshcatVisualizer`` class, imported without its optional Viser viewer.

    ``pinocchio.visualize`` imports every viewer it knows; its Viser one imports trimesh when trimesh happens to be
    installed (0.7-0.9 s of a 3 s ``calib run``), though calib never uses it. Shadowing trimesh during that import
    makes Pinocchio skip the Viser viewer, as it does on a machine without trimesh; trimesh stays importable after.
    """
    if "pinocchio.visualize" not in sys.modules and "trimesh" not in sys.modules:
        sys.modules["trimesh"] = None  # an ImportError for `import trimesh` (Python's documented way)
        try:
            import pinocchio.visualize  # noqa: F401
        finally:
            del sys.modules["trimesh"]
    from pinocchio.visualize import MeshcatVisualizer

    return MeshcatVisualizer


def package_dirs(*urdfs: Path) -> list[str]:
    """Folders where mesh URIs (``package://``, relative) are looked up.

    Every folder above each URDF, then example-robot-data's ``share/`` and
    ``robots/`` folders, so that a URDF copied out of that package still finds
    ``package://example-robot-data/robots/...`` and ``package://ur_description/...``.
    """
    dirs: list[str] = []
    for urdf in urdfs:
        dirs += [str(p) for p in Path(urdf).resolve().parents if str(p) not in dirs]
    try:
        robots = example_robot_data_dir()
        dirs += [d for d in (str(robots.parent.parent), str(robots)) if d not in dirs]
    except (FileNotFoundError, ImportError):  # example-robot-data is not installed
        pass
    return dirs


def without_meshes(urdf_text: str) -> str:
    """The URDF text with every ``<visual>`` whose geometry is a mesh removed (primitives are kept)."""
    root = etree.fromstring(urdf_text.encode("utf-8"))
    for visual in root.iter("visual"):
        if visual.find("geometry/mesh") is not None:
            visual.getparent().remove(visual)
    return etree.tostring(root, encoding="unicode")


def only_visuals_of(urdf_text: str, links: set[str]) -> str:
    """The URDF text with the ``<visual>`` elements of every link not in ``links`` removed, so that Pinocchio loads
    no mesh that is not drawn (another arm's, a head's: most of a humanoid's meshes, seconds of Assimp)."""
    root = etree.fromstring(urdf_text.encode("utf-8"))
    for link in root.iter("link"):
        if link.get("name") not in links:
            for visual in link.findall("visual"):
                link.remove(visual)
    return etree.tostring(root, encoding="unicode")


def drawn_links(robot, chain) -> set[str]:
    """The links drawn by default: those that move with the chain, and the base they stand on.

    That is every link below the chain's first movable joint (the arm, and all it
    carries: a tool, a gripper's fingers, a laser module), and the links before
    that joint with everything fixed to them (a pedestal, a torso), but nothing
    that another movable joint of the base carries (another arm, a head).

    Args:
        robot: The :class:`~calib.model.urdf.Robot`.
        chain: Its joints from the root to the chain's last link, root first.
    """
    children: dict[str, list] = {}
    for joint in robot.joints.values():
        children.setdefault(joint.parent, []).append(joint)

    def below(link: str, fixed_only: bool) -> set[str]:
        out, stack = {link}, [link]
        while stack:
            for joint in children.get(stack.pop(), ()):
                if not fixed_only or joint.type == "fixed":
                    out.add(joint.child)
                    stack.append(joint.child)
        return out

    first = next((i for i, j in enumerate(chain) if j.movable), len(chain))
    base = {robot.root} | {j.child for j in chain[:first]}
    links = set().union(*(below(link, fixed_only=True) for link in base))
    return links | (below(chain[first].child, fixed_only=False) if first < len(chain) else set())


class RobotView:
    """The robot's visual geometry, from its URDF through Pinocchio.

    Args:
        prediction: The model to draw; a calibrated one is drawn from its
            calibrated URDF text.
        search: More URDFs whose folders (and the folders above) hold meshes,
            e.g. the nominal URDF when a calibrated copy was written elsewhere.
        all_links: Draw every link, not only :func:`drawn_links`.
        scene_M_root: (4, 4) where the robot's root frame sits in the scene (the view's); None = the identity.

    Raises:
        UrdfError: Pinocchio cannot load the URDF's visual geometry.
    """

    def __init__(self, prediction: Model, search: tuple[Path, ...] = (), all_links: bool = False,
                 scene_M_root: np.ndarray | None = None) -> None:
        rig = prediction.rig
        text = prediction.urdf_text()
        dirs = package_dirs(rig.robot.path, *search)
        try:
            self.model = pin.buildModelFromXML(text)
        except (RuntimeError, ValueError) as e:
            raise UrdfError(f"Pinocchio cannot load the URDF: {e}", path=rig.robot.path) from e
        if not all_links:  # the meshes of the links not drawn are not even loaded
            text = only_visuals_of(text, drawn_links(rig.robot, rig.chain))
        try:
            self.visual_model = pin.buildGeomFromUrdfString(self.model, text, pin.GeometryType.VISUAL,
                                                            package_dirs=dirs)
        except (RuntimeError, ValueError, OSError) as e:
            # missing mesh files were reported once, when the URDF was loaded (calib.model.urdf.load_robot)
            known = bool(rig.robot.missing_meshes) or is_shipped(rig.robot.path)
            log.log(logging.DEBUG if known else logging.WARNING, "%s: the robot is drawn without its meshes, which "
                    "Pinocchio cannot load (%s). Mesh URIs (package:// or relative) are looked up in the folders "
                    "above the URDF and in example-robot-data.", rig.robot.path, str(e).strip().splitlines()[0])
            self.visual_model = pin.buildGeomFromUrdfString(self.model, without_meshes(text), pin.GeometryType.VISUAL)
        if not all_links:
            self._keep(drawn_links(rig.robot, rig.chain))
        self.data = self.model.createData()
        self.visual_data = pin.GeometryData(self.visual_model)
        self.scene_M_root = np.eye(4) if scene_M_root is None else np.asarray(scene_M_root, dtype=float)
        self._columns = [self._column(name, rig.robot.path) for name in rig.joint_names]
        # a chain from another link than the root ([chain] base): every pose is drawn in that link's frame
        self._base = self.model.getFrameId(rig.base) if rig.base != rig.robot.root else None
        self._viz = None

    def _keep(self, links: set[str]) -> None:
        """Remove the visuals of every link not in ``links`` (a visual's parent frame is its link's frame)."""
        names = [str(g.name) for g in self.visual_model.geometryObjects  # copied first: removing moves the rest
                 if self.model.frames[g.parentFrame].name not in links]
        for name in names:
            self.visual_model.removeGeometryObject(name)

    def _column(self, name: str, path: Path) -> tuple[int, int]:
        jid = self.model.getJointId(name)
        if jid >= self.model.njoints:
            raise UrdfError(f"joint '{name}' is not in the URDF Pinocchio loaded.", path=path)
        joint = self.model.joints[jid]
        return joint.idx_q, joint.nq

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """(nq,) Pinocchio configuration from joint values (n_joints,); other joints stay neutral."""
        config = pin.neutral(self.model)
        for value, (idx, nq) in zip(q, self._columns):
            config[idx:idx + nq] = [np.cos(value), np.sin(value)] if nq == 2 else value  # continuous: (cos, sin)
        return config

    def load(self, vis: meshcat.Visualizer) -> None:
        """Send the visual geometry to the viewer, under ``/meshcat/robot``."""
        MeshcatVisualizer = meshcat_visualizer()
        self._viz = MeshcatVisualizer(self.model, None, self.visual_model)
        with warnings.catch_warnings(record=True) as caught:  # unsupported geometry is skipped, not fatal
            warnings.simplefilter("always", UserWarning)
            self._viz.initViewer(viewer=vis)
            self._viz.loadViewerModel(rootNodeName=ROBOT)
        for w in caught:
            log.warning("robot visual skipped: %s", w.message)
        vis[ROBOT].set_transform(self.scene_M_root)

    def placements(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``{node path: (n, 4, 4)}`` placements of every visual in the chain's base frame, per pose.

        Call :meth:`load` first: the node paths are the ones Pinocchio's visualizer chose.
        """
        if self._viz is None:
            raise RuntimeError("RobotView.load() must be called before placements()")
        n = len(q)
        out = {self._viz.getViewerNodeName(g, pin.GeometryType.VISUAL): np.empty((n, 4, 4))
               for g in self.visual_model.geometryObjects}
        for i, qi in enumerate(q):
            pin.forwardKinematics(self.model, self.data, self.configuration(qi))
            pin.updateGeometryPlacements(self.model, self.data, self.visual_model, self.visual_data)
            base_M_root = (np.eye(4) if self._base is None else
                           pin.updateFramePlacement(self.model, self.data, self._base).inverse().homogeneous)
            for g_id, g in enumerate(self.visual_model.geometryObjects):
                T = base_M_root @ self.visual_data.oMg[g_id].homogeneous
                T[:3, :3] = T[:3, :3] * np.asarray(g.meshScale)  # as Pinocchio's MeshcatVisualizer does
                out[self._viz.getViewerNodeName(g, pin.GeometryType.VISUAL)][i] = T
        return out
