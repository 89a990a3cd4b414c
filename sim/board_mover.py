"""A scripted board mover: the calibration board at a planned set of poses in front of
the rig (tilted both ways, moved toward the image's edges and corners), as a careful
user would hold it. The poses are planned for the rig at hand: at its working distance
(where its scene is, else where camera and projector look together), close enough that
the board fills a good part of the image, and always wholly in view and in the
projector's light (a board half in the dark gives corners found far off)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scanner.calibration.boards import Board, CharucoBoardConfig, TwoPlaneObjectConfig
from scanner.calibration.model import RigidTransform
from scanner.config import RigConfig
from scanner.geometry import invert_transform, make_transform, rotation_from_rotvec
from scanner.optics import Lens
from scanner.scene_config import (CharucoTexture, CheckerTexture, NoiseTexture, PlaneObject, SceneConfig,
                                  SphereObject)

from .scene import build_body
from .world import SimWorld

# (tilt about x deg, tilt about y deg, in-plane deg, toward x, toward y, depth): toward is
# how far toward the image's left / right (top / bottom) edge, 1 as far as the board stays
# wholly in view and lit; depth 0 is the near end of the working range, 1 the far end
PLAN = [
    (0, 0, 0, 0, 0, 0.5),
    (28, 0, 5, 0, -0.7, 0.6),
    (-28, 0, -5, 0, 0.7, 0.6),
    (0, 30, 3, -0.7, 0, 0.7),
    (0, -30, -3, 0.7, 0, 0.7),
    (22, 22, 10, -1, -1, 0.9),
    (-22, 22, -10, -1, 1, 0.9),
    (22, -22, -8, 1, -1, 0.9),
    (-22, -22, 8, 1, 1, 0.9),
    (12, -15, 0, 0, 0, 0.0),
]
FILL = 0.5  # the board's corners span at least this share of the image's width or height
FILL_SHIFTED = 0.35  # moved toward an edge or corner: room to reach it (the corners pin k3)
VIEW_MARGIN = 0.03  # of the image size: the plate stays this far inside the camera's image
LIGHT_MARGIN = 0.02  # and its squares (and a little white round them) inside the projector's
QUIET_MM = 10.0  # the white round the squares that must be lit too (the finders look at it)
MIN_SPREAD = 0.08  # the working range spans at least this fraction either side of its middle
BOARD_BODY = "calibration-board"


@dataclass(frozen=True)
class _Views:
    """The camera and projector as the planner sees them (the sim's true lenses)."""

    camera: Lens
    projector: Lens
    projector_from_world: np.ndarray

    @classmethod
    def of(cls, rig: RigConfig) -> "_Views":
        return cls(rig.camera.lens.lens(), rig.projector.lens.lens(),
                   invert_transform(rig.projector.world_from_projector.matrix()))

    def field(self, z: float) -> tuple[np.ndarray, np.ndarray]:
        """The middle (x, y) and half size of what both see and the projector lights on
        the plane at depth ``z`` (pinhole, inside the margins): the inner rectangle of the
        two footprints."""
        m = VIEW_MARGIN
        w, h = self.camera.size_wh
        K = self.camera.K
        lo = (np.array([m * w, m * h]) - K[:2, 2]) / [K[0, 0], K[1, 1]] * z
        hi = (np.array([(1 - m) * w, (1 - m) * h]) - K[:2, 2]) / [K[0, 0], K[1, 1]] * z
        m = LIGHT_MARGIN
        pw, ph = self.projector.size_wh
        Kp = self.projector.K
        corners = np.array([[m * pw, m * ph], [(1 - m) * pw, m * ph], [m * pw, (1 - m) * ph],
                            [(1 - m) * pw, (1 - m) * ph]])
        rays = np.concatenate([(corners - Kp[:2, 2]) / [Kp[0, 0], Kp[1, 1]], np.ones((4, 1))], axis=1)
        world_from_projector = invert_transform(self.projector_from_world)
        d = rays @ world_from_projector[:3, :3].T
        o = world_from_projector[:3, 3]
        if np.all(d[:, 2] > 1e-6):
            foot = o[:2] + d[:, :2] * ((z - o[2]) / d[:, 2])[:, None]  # TL, TR, BL, BR
            lo = np.maximum(lo, [max(foot[0, 0], foot[2, 0]), max(foot[0, 1], foot[1, 1])])
            hi = np.minimum(hi, [min(foot[1, 0], foot[3, 0]), min(foot[2, 1], foot[3, 1])])
        return (lo + hi) / 2, np.maximum((hi - lo) / 2, 1.0)

    def sees(self, plate: np.ndarray, squares: np.ndarray) -> bool:
        """The plate's outline points (N, 3) in the camera's image and the squares'
        outline lit by the projector, in front of both and inside with the margins."""
        pp = squares @ self.projector_from_world[:3, :3].T + self.projector_from_world[:3, 3]
        return _inside(self.camera, plate, VIEW_MARGIN) and _inside(self.projector, pp, LIGHT_MARGIN)


def _inside(lens: Lens, points: np.ndarray, margin: float) -> bool:
    if np.any(points[:, 2] <= 1.0):
        return False
    w, h = lens.size_wh
    lo, hi = margin * np.array([w, h]), (1 - margin) * np.array([w, h])
    K = lens.K
    pin = points[:, :2] / points[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    if np.any(pin < -0.5 * np.array([w, h])) or np.any(pin > 1.5 * np.array([w, h])):
        return False  # far outside: the distortion polynomial may fold it back in
    uv = lens.project(points)
    return bool(np.all(uv >= lo) and np.all(uv <= hi))


def _outline(size_mm: tuple[float, float]) -> np.ndarray:
    """The plate's corners and edge midpoints (board frame, z = 0): what must stay in view."""
    w, h = size_mm[0] / 2, size_mm[1] / 2
    xs, ys = np.meshgrid([-w, 0.0, w], [-h, 0.0, h])
    return np.stack([xs.ravel(), ys.ravel(), np.zeros(9)], axis=1)


def working_range(rig: RigConfig, grid_px: int = 16) -> tuple[float, float]:
    """(near, far) distance in mm along the camera's axis where the rig works: the 10th
    and 90th percentiles of the depth of the scene the camera sees and the projector
    lights (the calibration board itself left out); with no such scene, where the
    projector's central ray passes the camera's optical axis, +-10 %."""
    views = _Views.of(rig)
    objects = [o for o in (rig.scene.objects if rig.scene is not None else []) if o.name != BOARD_BODY]
    depths = np.empty(0)
    if objects:
        w, h = views.camera.size_wh
        xs, ys = np.meshgrid(np.arange(grid_px / 2, w, grid_px), np.arange(grid_px / 2, h, grid_px))
        d = views.camera.rays(np.stack([xs.ravel(), ys.ravel()], axis=1))
        o = np.zeros_like(d)
        t = np.min([build_body(obj).intersect(o, d)[0] for obj in objects], axis=0)
        hit = np.isfinite(t)
        pts = d[hit] * t[hit, None]
        if len(pts):
            pp = pts @ views.projector_from_world[:3, :3].T + views.projector_from_world[:3, 3]
            front = pp[:, 2] > 1.0
            uv = np.full((len(pts), 2), -1.0)
            uv[front] = views.projector.project(pp[front])
            pw, ph = views.projector.size_wh
            lit = front & (uv[:, 0] >= 0) & (uv[:, 0] < pw) & (uv[:, 1] >= 0) & (uv[:, 1] < ph)
            depths = pts[lit, 2]
    if len(depths) >= 10:
        near, far = np.percentile(depths, [10, 90])
    else:
        near = far = _convergence_mm(views)
    mid = (near + far) / 2
    return float(min(near, mid * (1 - MIN_SPREAD))), float(max(far, mid * (1 + MIN_SPREAD)))


def _convergence_mm(views: _Views) -> float:
    """Depth of the point where the projector's central ray passes nearest the camera's
    optical axis (the middle of what both see); 600 mm if they do not converge."""
    world_from_projector = invert_transform(views.projector_from_world)
    w, h = views.projector.size_wh
    p = world_from_projector[:3, 3]
    d = world_from_projector[:3, :3] @ views.projector.rays(np.array([[(w - 1) / 2, (h - 1) / 2]]))[0]
    z = np.array([0.0, 0.0, 1.0])
    b = d @ z
    if abs(1 - b * b) < 1e-9:
        return 600.0
    s = ((p @ z) * b - p @ d) / (1 - b * b)  # along the projector's ray
    depth = float((p + s * d)[2])
    return depth if depth > 50.0 else 600.0


def plan_board_poses(rig: RigConfig, plate_mm: tuple[float, float], span_mm: tuple[float, float],
                     squares_mm: tuple[float, float] | None = None, plan=PLAN) -> list[np.ndarray]:
    """world_from_board (4x4) for each pose of ``plan`` on this rig, for a plate of
    ``plate_mm`` whose corners span ``span_mm`` and whose squares cover ``squares_mm``
    (default: the plate): at its depth in the rig's working range, but no farther than
    where the corners span FILL of the image, and no nearer than where the whole plate
    is in view and its squares lit; then moved toward the edges it names."""
    squares_mm = plate_mm if squares_mm is None else tuple(s + 2 * QUIET_MM for s in squares_mm)
    views = _Views.of(rig)
    near, far = working_range(rig)
    cam = views.camera
    w, h = cam.size_wh

    def fill_mm(fill: float) -> float:  # the depth at which the corners span ``fill`` of the image
        return max(cam.K[0, 0] * span_mm[0] / (fill * w), cam.K[1, 1] * span_mm[1] / (fill * h))

    outline = _outline(plate_mm)
    squares = _outline(tuple(min(p, s) for p, s in zip(plate_mm, squares_mm)))
    poses = []
    for ax, ay, az, tx, ty, depth in plan:
        tilt = rotation_from_rotvec(np.radians([ax, 0, 0])) @ rotation_from_rotvec(np.radians([0, ay, 0]))
        rot = tilt @ rotation_from_rotvec(np.radians([0, 0, az]))
        z = min(near + depth * (far - near), fill_mm(FILL_SHIFTED if tx or ty else FILL))

        def seen(c: np.ndarray) -> bool:
            return views.sees(outline @ rot.T + c, squares @ rot.T + c)

        for _ in range(80):  # in the middle of what both see; too big for it: step back
            middle, half = views.field(z)
            centre = np.append(middle, z)
            if seen(centre):
                break
            z *= 1.03
        else:
            raise ValueError(f"no pose of the {plate_mm[0]:.0f} x {plate_mm[1]:.0f} mm board is wholly "
                             "in view of the camera and in the projector's light")
        if tx or ty:  # the largest shift along (tx, ty) that keeps it in view
            step = np.array([tx, ty]) * half
            lo, hi = 0.0, 1.0
            for _ in range(30):
                mid = (lo + hi) / 2
                if seen(centre + np.append(mid * step, 0.0)):
                    lo = mid
                else:
                    hi = mid
            centre = centre + np.append(lo * step, 0.0)
        poses.append(make_transform(rot, centre))
    return poses


def board_plate(rig: RigConfig, board: Board, margin_mm: float = 20.0) -> PlaneObject:
    """The plate the board mover holds: the rig's own board when its scene has a body
    named calibration-board (a board that need not match the board file, as a real one
    may not), else the board file's print on a plate with ``margin_mm`` around it."""
    if rig.scene is not None:
        for obj in rig.scene.objects:
            if obj.name == BOARD_BODY and isinstance(obj, PlaneObject):
                return obj
    cols, rows = board.inner_corners
    size = ((cols + 1) * board.square_mm + 2 * margin_mm, (rows + 1) * board.square_mm + 2 * margin_mm)
    return PlaneObject(kind="plane", name=BOARD_BODY, size_mm=size, albedo=0.85, texture=printed(board))


def _printed_size(plate: PlaneObject) -> tuple[tuple[float, float], tuple[float, float]]:
    """The span of the plate's inner corners and of its squares (mm)."""
    tex = plate.texture
    if isinstance(tex, CheckerTexture):
        cols, rows = tex.inner_corners
        sq = tex.square_mm
        return ((cols - 1) * sq, (rows - 1) * sq), ((cols + 1) * sq, (rows + 1) * sq)
    if isinstance(tex, CharucoTexture):
        cols, rows = tex.board.squares
        sq = tex.board.square_mm
        return ((cols - 2) * sq, (rows - 2) * sq), (cols * sq, rows * sq)
    return (plate.size_mm[0] * 0.8, plate.size_mm[1] * 0.8), tuple(plate.size_mm)


def planned_board_poses(rig: RigConfig | None = None, board: Board | None = None) -> list[np.ndarray]:
    """world_from_board (4x4) for each pose of PLAN, for ``board`` (default: the shipped
    sim board) held in front of ``rig`` (default: the shipped sim rig)."""
    from scanner.calibration.boards import load_board
    from scanner.config import load_rig
    from scanner.resources import find_config

    rig = load_rig(find_config(None)) if rig is None else rig
    board = load_board(find_config(None, "board")) if board is None else board
    plate = board_plate(rig, board)
    return plan_board_poses(rig, tuple(plate.size_mm), *_printed_size(plate))


def printed(board: Board) -> CheckerTexture | CharucoTexture:
    """The board's print as a scene texture."""
    if isinstance(board, CharucoBoardConfig):
        return CharucoTexture(kind="charuco", board=board)
    return CheckerTexture(kind="checker", inner_corners=board.inner_corners, square_mm=board.square_mm)


def rig_with_board(rig: RigConfig, board: Board, margin_mm: float = 20.0) -> RigConfig:
    """The same rig with its scene replaced by the board on a plate (its own, if the
    rig's scene holds one)."""
    plate = board_plate(rig, board, margin_mm)
    ambient = rig.scene.ambient if rig.scene is not None else 0.03
    return rig.model_copy(update={"scene": SceneConfig(ambient=ambient, objects=[plate])})


def artefact_scene(rig: RigConfig, artefact) -> SceneConfig:
    """The rig's own scene if it holds the artefact (its spheres of the artefact's radius
    and spacing, and a plane if it has one), else the artefact built at the rig's working distance:
    its spheres in a row across the view, its plane behind them turned 20 degrees (as in
    VDI/VDE 2634 part 2), large enough to fill the view."""
    ambient = rig.scene.ambient if rig.scene is not None else 0.03
    objects = [o for o in (rig.scene.objects if rig.scene is not None else []) if o.name != BOARD_BODY]
    if artefact is None:
        return rig.scene
    spheres = [o for o in objects if isinstance(o, SphereObject)
               and abs(o.radius_mm - artefact.sphere_radius_mm) < 1e-6]
    planes = [o for o in objects if isinstance(o, PlaneObject)]
    centres = np.array([o.pose.translation_mm for o in spheres]).reshape(-1, 3)
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    spaced = artefact.sphere_spacing_mm is None or artefact.spheres < 2 or bool(
        np.any(np.abs(gaps - artefact.sphere_spacing_mm) < 0.5))
    if len(spheres) >= artefact.spheres and spaced and (planes or not artefact.plane):
        return SceneConfig(ambient=ambient, objects=objects)
    near, far = working_range(rig)
    cam = rig.camera.lens.lens()
    w, h = cam.size_wh
    r, n = artefact.sphere_radius_mm, artefact.spheres
    spacing = artefact.sphere_spacing_mm or 4 * r
    half_row = spacing * (n - 1) / 2 + r
    z = max((near + far) / 2, half_row / (0.8 * w / (2 * cam.K[0, 0])), 4 * r)
    built = [SphereObject(kind="sphere", name=f"sphere-{i}", radius_mm=r, albedo=0.8,
                          pose=RigidTransform(translation_mm=(spacing * (i - (n - 1) / 2), 0.0, z)))
             for i in range(n)]
    if artefact.plane:
        behind = z + max(100.0, 4 * r)
        size = (1.3 * behind * w / cam.K[0, 0], 1.3 * behind * h / cam.K[1, 1])
        built.append(PlaneObject(kind="plane", name="plane", size_mm=size, albedo=0.8,
                                 pose=RigidTransform(translation_mm=(0.0, 0.0, behind), rotvec_deg=(0.0, 20.0, 0.0)),
                                 texture=NoiseTexture(kind="noise", low=0.4, high=0.9, scale_mm=40, seed=7)))
    return SceneConfig(ambient=ambient, objects=built)


def rig_with_board_on_table(rig: RigConfig, board: Board, margin_mm: float = 20.0) -> RigConfig:
    """The rig with its scene replaced by the board on a stand on the turntable: its
    centre on the table's axis, level with the camera's optical axis, its face toward the
    camera at angle 0."""
    if rig.turntable is None or rig.turntable.kind != "sim":
        raise ValueError("the rig has no sim turntable")
    plated = rig_with_board(rig, board, margin_mm)
    plate = plated.scene.objects[0]
    p = np.asarray(rig.turntable.axis.point_mm, np.float64)
    d = np.asarray(rig.turntable.axis.direction, np.float64)
    d /= np.linalg.norm(d)
    # the point of the axis closest to the optical axis (the line through 0 along z)
    z = np.array([0.0, 0.0, 1.0])
    b = d @ z
    s = ((p @ z) * b - p @ d) / (1.0 - b * b)
    centre = p + s * d
    pose = RigidTransform(translation_mm=tuple(map(float, centre)))
    plate = plate.model_copy(update={"on_turntable": True, "pose": pose})
    return plated.model_copy(update={"scene": plated.scene.model_copy(update={"objects": [plate]})})


class SimStation:
    """The scripted board mover of the sim: the board at the poses planned for the rig
    (plan_board_poses) for the camera and projector steps (the first of them for the
    response step), standing on the turntable for the axis step, and for the validate
    step the artefact (the rig's own scene if it holds it, else the artefact built at
    the rig's working distance). Implements scanner.calibration.station.Station."""

    def __init__(self, config: RigConfig, board: Board | TwoPlaneObjectConfig,
                 table_angles_deg=(-45, -30, -15, 0, 15, 30, 45),
                 validation_scene: Path | None = None, artefact=None) -> None:
        if not config.is_sim:
            raise ValueError("the sim station needs a sim rig")
        self.config = config
        self.board = board
        self.table_angles_deg = table_angles_deg
        self.artefact = artefact
        self.validation_scene = validation_scene  # a scene file to scan instead
        self._poses: list[np.ndarray] | None = None

    def board_poses(self) -> list[np.ndarray]:
        """The planned poses for this rig and board (computed once)."""
        if self._poses is None:
            self._poses = planned_board_poses(self.config, self.board)
        return self._poses

    def config_for(self, step: str) -> RigConfig:
        if step == "two-plane":
            return rig_with_two_plane_object(self.config, self.board)[0]
        if step == "validate":  # the artefact in front of the rig, off the table
            from scanner.scene_config import load_scene

            scene = (load_scene(self.validation_scene) if self.validation_scene is not None
                     else artefact_scene(self.config, self.artefact))
            return self.config.model_copy(update={"scene": scene, "turntable": None})
        if step == "turntable":
            return rig_with_board_on_table(self.config, self.board)
        return rig_with_board(self.config, self.board)

    def poses(self, step: str, rig, hint):
        world = rig.backend(SimWorld)
        if step in ("validate", "two-plane"):
            yield 0.0
            return
        if step == "turntable":
            for a in self.table_angles_deg:
                yield float(np.radians(a))
            return
        if step == "response":
            # the board itself: the response fit uses its light squares only
            world.set_body_pose(BOARD_BODY, self.board_poses()[0])
            yield 0.0
            return
        for pose in self.board_poses():
            world.set_body_pose(BOARD_BODY, pose)
            yield 0.0


TWO_PLANES = ("two-plane-face-0", "two-plane-face-1")


def rig_with_two_plane_object(rig: RigConfig, obj: TwoPlaneObjectConfig, edge_mm=(0.0, 0.0, 700.0),
                              pitch_deg: float = 15.0) -> tuple[RigConfig, np.ndarray]:
    """The rig with the two-plane calibration object in front of it, its edge at
    ``edge_mm`` pointing away from the camera, tilted back by ``pitch_deg``. Returns the
    rig and the true world_from_object."""
    world_from_object = make_transform(rotation_from_rotvec(np.radians([pitch_deg, 0.0, 0.0])), edge_mm)
    planes = []
    for face, name in enumerate(TWO_PLANES):
        pose = world_from_object @ obj.object_from_face(face)
        planes.append(PlaneObject(kind="plane", name=name, size_mm=obj.face_size_mm(), albedo=0.85,
                                  pose=RigidTransform.from_matrix(pose),
                                  texture=CheckerTexture(kind="checker", inner_corners=obj.face.inner_corners,
                                                         square_mm=obj.face.square_mm)))
    ambient = rig.scene.ambient if rig.scene is not None else 0.03
    return rig.model_copy(update={"scene": SceneConfig(ambient=ambient, objects=planes)}), world_from_object
