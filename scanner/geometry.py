"""Rigid transforms and rotations (4x4 matrices named dst_from_src)."""

from __future__ import annotations

import cv2
import numpy as np


def rotation_from_rotvec(rotvec_rad: np.ndarray) -> np.ndarray:
    """3x3 rotation for an axis-angle vector (radians)."""
    rot, _ = cv2.Rodrigues(np.asarray(rotvec_rad, np.float64).reshape(3, 1))
    return rot


def rotvec_from_rotation(rot: np.ndarray) -> np.ndarray:
    vec, _ = cv2.Rodrigues(np.asarray(rot, np.float64))
    return vec.ravel()


def rotation_about_axis(direction: np.ndarray, angle_rad: float) -> np.ndarray:
    """Right-handed rotation by ``angle_rad`` about unit vector ``direction``."""
    d = np.asarray(direction, np.float64)
    return rotation_from_rotvec(d / np.linalg.norm(d) * angle_rad)


def make_transform(rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = np.asarray(t, np.float64).ravel()
    return m


def invert_transform(m: np.ndarray) -> np.ndarray:
    rot = m[:3, :3]
    return make_transform(rot.T, -rot.T @ m[:3, 3])


def turntable_transform(point: np.ndarray, direction: np.ndarray, angle_rad: float) -> np.ndarray:
    """4x4 rotation by ``angle_rad`` about the axis through ``point`` along ``direction``."""
    rot = rotation_about_axis(direction, angle_rad)
    p = np.asarray(point, np.float64)
    return make_transform(rot, p - rot @ p)


def rotation_angle_deg(rot: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (for comparing two rotations: R1 @ R2.T)."""
    c = (np.trace(rot) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def rigid_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid transform minimising the squared distances from ``src`` points (N, 3) to
    ``dst`` (Kabsch): registration's alignment steps and the sim's best-fit placements."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return make_transform(rot, cd - rot @ cs)
