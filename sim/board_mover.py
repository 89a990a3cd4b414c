"""A scripted board mover: the calibration board at a planned set of poses in front of
the rig (tilted both ways, moved across the image), as a careful user would hold it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scanner.calibration.boards import Board, CharucoBoardConfig, TwoPlaneObjectConfig
from scanner.calibration.model import RigidTransform
from scanner.config import RigConfig
from scanner.scene_config import CharucoTexture, CheckerTexture, PlaneObject, SceneConfig, load_scene
from scanner.geometry import make_transform, rotation_from_rotvec
from scanner.resources import find_config

from .world import SimWorld

# (tilt about x deg, tilt about y deg, in-plane deg, x mm, y mm, distance mm)
PLAN = [
    (0, 0, 0, 0, 0, 600),
    (28, 0, 5, 0, -25, 620),
    (-28, 0, -5, 0, 25, 620),
    (0, 30, 3, -35, 0, 630),
    (0, -30, -3, 35, 0, 630),
    (22, 22, 10, -25, -20, 650),
    (-22, 22, -10, -25, 20, 650),
    (22, -22, -8, 25, -20, 650),
    (-22, -22, 8, 25, 20, 650),
    (12, -15, 0, 0, 0, 560),
]


def planned_board_poses(center_mm=(0.0, 0.0, 0.0)) -> list[np.ndarray]:
    """world_from_board (4x4) for each pose of PLAN, offset by ``center_mm``."""
    poses = []
    for ax, ay, az, x, y, z in PLAN:
        tilt = rotation_from_rotvec(np.radians([ax, 0, 0])) @ rotation_from_rotvec(np.radians([0, ay, 0]))
        rot = tilt @ rotation_from_rotvec(np.radians([0, 0, az]))
        poses.append(make_transform(rot, np.add(center_mm, (x, y, z))))
    return poses


BOARD_BODY = "calibration-board"


def printed(board: Board) -> CheckerTexture | CharucoTexture:
    """The board's print as a scene texture."""
    if isinstance(board, CharucoBoardConfig):
        return CharucoTexture(kind="charuco", board=board)
    return CheckerTexture(kind="checker", inner_corners=board.inner_corners, square_mm=board.square_mm)


def rig_with_board(rig: RigConfig, board: Board, margin_mm: float = 20.0) -> RigConfig:
    """The same rig with its scene replaced by the printed board on a plate."""
    cols, rows = board.inner_corners
    size = ((cols + 1) * board.square_mm + 2 * margin_mm, (rows + 1) * board.square_mm + 2 * margin_mm)
    plate = PlaneObject(kind="plane", name=BOARD_BODY, size_mm=size, albedo=0.85, texture=printed(board))
    ambient = rig.scene.ambient if rig.scene is not None else 0.03
    return rig.model_copy(update={"scene": SceneConfig(ambient=ambient, objects=[plate])})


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
    """The scripted board mover of the sim: the board at PLAN's poses for the camera and
    projector steps (the first of them for the response step), standing on the turntable
    for the axis step. Implements scanner.calibration.station.Station."""

    def __init__(self, config: RigConfig, board: Board | TwoPlaneObjectConfig,
                 table_angles_deg=(-45, -30, -15, 0, 15, 30, 45),
                 validation_scene: Path | None = None) -> None:
        if not config.is_sim:
            raise ValueError("the sim station needs a sim rig")
        self.config = config
        self.board = board
        self.table_angles_deg = table_angles_deg
        # the shipped VDI/VDE 2634 scene, found with the package (not the working directory)
        self.validation_scene = find_config(None, "scene") if validation_scene is None else validation_scene

    def config_for(self, step: str) -> RigConfig:
        if step == "two-plane":
            return rig_with_two_plane_object(self.config, self.board)[0]
        if step == "validate":  # the artefact in front of the rig, off the table
            return self.config.model_copy(update={"scene": load_scene(self.validation_scene),
                                                  "turntable": None})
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
            world.set_body_pose(BOARD_BODY, planned_board_poses()[0])
            yield 0.0
            return
        for pose in planned_board_poses():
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
