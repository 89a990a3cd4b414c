"""The turntable model of registration (``registration.turntable_model: axis``): within a
scan set the object only turns about the table's axis, which is fixed in the camera
frame (camera and projector do not move), so a set's poses are
``pose_v = G_s . Rot(axis, -theta_v)``: one axis line shared by every set (4 dof: it is
the same table; only the placement ``G_s`` differs per set turned over by hand), one
angle per view. Re-solved by least squares over the global step's sample pairs, from
the free (6 dof a view) solution: every view's tilt off the axis is then fitted from all
the views at once, and only each view's angle about the axis is free. The fitted axis
against the calibrated one, and each view's angle against the commanded one, are a
check of the turntable's calibration."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..geometry import make_transform, rotation_angle_deg, rotation_from_rotvec, turntable_transform
from .clouds import RegView, transform_points
from .pulli import Samples, sample_rms


@dataclass(frozen=True)
class Axis:
    """A rotation axis line in the camera frame: a point on it (mm) and a unit direction."""

    point: np.ndarray  # (3,)
    direction: np.ndarray  # (3,) unit

    def foot(self, x: np.ndarray) -> np.ndarray:
        """The point of the line nearest ``x``."""
        return self.point + float((x - self.point) @ self.direction) * self.direction

    def distance(self, x: np.ndarray) -> float:
        return float(np.linalg.norm(x - self.foot(x)))


@dataclass
class AxisResult:
    """The poses on the model, the fitted axis, each view's angle (rad, about the fitted
    axis, from its set's reference view) and the report."""

    poses: dict[int, np.ndarray]
    axis: Axis
    angles: dict[int, float]
    report: dict


def signed_angle(rot: np.ndarray, direction: np.ndarray) -> float:
    """The angle (rad, in (-pi, pi]) of the rotation ``rot`` about unit ``direction``
    (of its part about that direction: exact for a rotation about it)."""
    vee = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    return float(np.arctan2(0.5 * vee @ direction, 0.5 * (np.trace(rot) - 1.0)))


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (deg) between two lines' directions (unit vectors; either sign)."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), abs(float(a @ b)))))


def fit_axis(motions: list[np.ndarray], like: np.ndarray | None = None, near: np.ndarray | None = None) -> Axis | None:
    """The axis line of rigid motions that turn about one line (4x4, camera frame):
    the direction from their rotation vectors (each turned to agree with ``like``, else
    with the first, weighted by its angle), the point by least squares of
    ``(I - R) p = t``, taken nearest ``near``. None when no motion turns (less than
    0.5 deg)."""
    vecs = []
    for m in motions:
        r = m[:3, :3]
        vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        if rotation_angle_deg(r) < 0.5 or np.linalg.norm(vee) < 1e-9:
            continue
        vecs.append((m, vee / np.linalg.norm(vee) * np.radians(rotation_angle_deg(r))))
    if not vecs:
        return None
    ref = np.asarray(like, np.float64) if like is not None else vecs[0][1]
    d = sum(v if v @ ref >= 0 else -v for _, v in vecs)
    d = d / np.linalg.norm(d)
    a = np.concatenate([np.eye(3) - m[:3, :3] for m, _ in vecs])
    b = np.concatenate([m[:3, 3] for m, _ in vecs])
    p = np.linalg.lstsq(a, b, rcond=None)[0]
    axis = Axis(p - (p @ d) * d, d)
    return Axis(axis.foot(near), d) if near is not None else axis


def _basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to ``d`` and to each other."""
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def solve_axis_model(poses: dict[int, np.ndarray], samples: list[Samples], sets: dict[int, list[int]],
                     anchor: int, start: Axis, tolerance: float = 1e-12) -> AxisResult:
    """Poses on the turntable model fitted to ``samples`` (each pair's points in its
    views' own camera frames) from the free ``poses``: the axis from ``start``, each
    set's placement from its reference view's pose (the anchor in its own set, which
    keeps its pose: the gauge; else the set's lowest view), each view's angle from its
    free pose's turn about ``start`` relative to the reference. Views in ``poses`` but in
    no set keep their pose. Deterministic (trust-region least squares, numeric Jacobian)."""
    d0, p0 = start.direction, start.point
    u1, u2 = _basis(d0)
    refs = {s: (anchor if anchor in members else min(members)) for s, members in sets.items()}
    anchor_set = next((s for s, m in sets.items() if anchor in m), None)
    free_sets = [s for s in sorted(sets) if s != anchor_set]
    turned = [v for s in sorted(sets) for v in sorted(sets[s]) if v != refs[s]]
    set_of = {v: s for s, m in sets.items() for v in m}
    base = {s: poses[refs[s]] for s in sets}
    # inv(G_s) pose_v = Rot(axis, -theta_v)
    theta0 = np.array([-signed_angle((np.linalg.inv(base[set_of[v]]) @ poses[v])[:3, :3], d0) for v in turned])
    x0 = np.concatenate([np.zeros(4), np.zeros(6 * len(free_sets)), theta0])

    def unpack(x: np.ndarray) -> tuple[Axis, dict[int, np.ndarray]]:
        d = d0 + x[0] * u1 + x[1] * u2
        axis = Axis(p0 + x[2] * u1 + x[3] * u2, d / np.linalg.norm(d))
        g = dict(base)
        for k, s in enumerate(free_sets):
            w = x[4 + 6 * k: 10 + 6 * k]
            g[s] = make_transform(rotation_from_rotvec(w[:3]), w[3:]) @ base[s]
        out = dict(poses)
        for s in sets:
            out[refs[s]] = g[s]
        for k, v in enumerate(turned):
            out[v] = g[set_of[v]] @ turntable_transform(axis.point, axis.direction, -x[4 + 6 * len(free_sets) + k])
        return axis, out

    def residuals(x: np.ndarray) -> np.ndarray:
        _, p = unpack(x)
        return np.concatenate([(transform_points(p[s.a], s.points_a) - transform_points(p[s.b], s.points_b)).ravel()
                               for s in samples])

    sol = least_squares(residuals, x0, method="trf", x_scale="jac", xtol=tolerance, ftol=tolerance,
                        gtol=tolerance, max_nfev=200)
    axis, fitted = unpack(sol.x)
    angles = {v: 0.0 for v in refs.values()}
    angles.update({v: float(sol.x[4 + 6 * len(free_sets) + k]) for k, v in enumerate(turned)})
    changes = [_change(poses[v], fitted[v], _centroid(v, samples)) for v in sorted(set_of)]
    report = {"sets": {str(s): refs[s] for s in sorted(sets)}, "evaluations": int(sol.nfev),
              "sample_rms_mm": {"free": round(sample_rms(poses, samples), 5),
                                "axis": round(sample_rms(fitted, samples), 5)},
              "change_from_free": {"deg": round(max(c[0] for c in changes), 5),
                                   "mm": round(max(c[1] for c in changes), 5)}}
    return AxisResult(fitted, axis, angles, report)


def _centroid(view: int, samples: list[Samples]) -> np.ndarray:
    """The mean of a view's sample points (its camera frame): where its object is."""
    pts = [s.points_a for s in samples if s.a == view] + [s.points_b for s in samples if s.b == view]
    return np.concatenate(pts).mean(axis=0) if pts else np.zeros(3)


def _change(a: np.ndarray, b: np.ndarray, at: np.ndarray) -> tuple[float, float]:
    """Rotation (deg) between two poses and how far they move the point ``at`` apart (mm)."""
    d = b @ np.linalg.inv(a)
    x = transform_points(a, at[None])[0]
    return rotation_angle_deg(d[:3, :3]), float(np.linalg.norm(transform_points(d, x[None])[0] - x))


def axis_check(fitted: AxisResult, calibrated: Axis, commanded: dict[int, float], at: np.ndarray) -> dict:
    """The fitted axis against the calibrated one (the angle between them, deg; the
    distance of the fitted line's point nearest ``at``, the object's centre in the camera
    frame, from the calibrated line, mm) and each view's fitted angle against its
    commanded one (deg, from its set's reference view): a drifted axis calibration, or a
    table that does not turn as asked, shows here."""
    d = fitted.axis.direction
    foot = fitted.axis.foot(at)
    views = []
    for v in sorted(fitted.angles):
        got, asked = np.degrees(fitted.angles[v]), np.degrees(commanded.get(v, 0.0))
        err = (got - asked + 180.0) % 360.0 - 180.0
        views.append({"index": v, "commanded_deg": _deg360(asked), "fitted_deg": _deg360(asked + err),
                      "error_deg": round(float(err), 4)})
    return {"point_mm": [round(float(x), 4) for x in foot], "direction": [round(float(x), 8) for x in d],
            "calibrated": {"point_mm": [round(float(x), 4) for x in calibrated.foot(at)],
                           "direction": [round(float(x), 8) for x in calibrated.direction]},
            "vs_calibrated_deg": round(angle_between_deg(d, calibrated.direction), 5),
            "offset_mm": round(calibrated.distance(foot), 4), "views": views}


def turntable_model(poses: dict[int, np.ndarray], samples: list[Samples], views: list[RegView],
                    prior: dict[int, np.ndarray], anchor: int,
                    calibrated: Axis | None = None) -> tuple[dict[int, np.ndarray], dict]:
    """``registration.turntable_model: axis``: the free ``poses`` re-solved on the
    turntable model (``solve_axis_model``), every scan set's views (``views``' set_index)
    about one axis, from the free poses' axis. The commanded angles are the priors'
    (``prior``: the turntable's) about the ``calibrated`` axis (camera frame; None: the
    priors' own, turned so that each set's second view is a forward turn from its
    first). The poses, and the report (``axis_check`` with the fit's figures)."""
    sets: dict[int, list[int]] = {}
    for v in views:
        sets.setdefault(v.set_index, []).append(v.index)
    at = np.mean([v.centroid for v in views], axis=0)  # the object, near enough, in the camera frame
    refs = {s: (anchor if anchor in m else min(m)) for s, m in sets.items()}

    def motions(which: dict[int, np.ndarray]) -> list[np.ndarray]:  # each view's from its set's reference
        return [np.linalg.inv(which[refs[s]]) @ which[v] for s, m in sets.items() for v in m if v != refs[s]]

    if calibrated is None:
        calibrated = fit_axis(motions(prior), near=at)
        if calibrated is not None and _backward(prior, sets, calibrated):
            calibrated = Axis(calibrated.point, -calibrated.direction)
    else:
        calibrated = Axis(calibrated.foot(at), calibrated.direction / np.linalg.norm(calibrated.direction))
    start = fit_axis(motions(poses), like=calibrated.direction, near=at) if calibrated is not None else None
    if start is None:
        return poses, {"model": "axis", "skipped": "no scan set with views turned apart: every view kept free"}
    res = solve_axis_model(poses, samples, sets, anchor, start)
    commanded = {v: -signed_angle((np.linalg.inv(prior[refs[s]]) @ prior[v])[:3, :3], calibrated.direction)
                 for s, m in sets.items() for v in m}
    return res.poses, {"model": "axis", **res.report, **axis_check(res, calibrated, commanded, at)}


def _deg360(deg: float) -> float:
    """``deg`` in [0, 360), to 4 decimals (a hair under 0 is 0, not 360)."""
    return round(float(deg) % 360.0, 4) % 360.0


def _backward(prior: dict[int, np.ndarray], sets: dict[int, list[int]], axis: Axis) -> bool:
    """Whether the priors turn the first set with two views backward about ``axis`` from
    its first view to its second (a turntable's views are taken turning forward)."""
    for m in (sorted(m) for _, m in sorted(sets.items())):
        if len(m) > 1:
            return -signed_angle((np.linalg.inv(prior[m[0]]) @ prior[m[1]])[:3, :3], axis.direction) < 0
    return False
