"""The turntable model of registration (``registration.turntable_model: axis``,
scanner.registration.axis_model) on synthetic sample pairs: views turned about a known
axis by known angles, each pair's samples off by the kind of error ICP leaves on a
near-round object (a small turn about the object's centre, mostly a tilt off the
table's axis), against the free (6 dof a view) Pulli solution of the same samples."""

from __future__ import annotations

import numpy as np
import pytest

from scanner.geometry import make_transform, rotation_angle_deg, rotation_from_rotvec, turntable_transform
from scanner.registration.axis_model import Axis, angle_between_deg, fit_axis, signed_angle, turntable_model
from scanner.registration.clouds import RegView, transform_points
from scanner.registration.pulli import Samples, pulli

AXIS = Axis(np.array([5.0, 40.0, 610.0]), np.array([0.02, -1.0, 0.04]) / np.linalg.norm([0.02, -1.0, 0.04]))
CENTRE = np.array([5.0, -15.0, 610.0])  # the object's centre at view 0, camera frame (mm)
RADIUS = 40.0


class Synthetic:
    """Scan sets of views about ``AXIS``: set 0 upright, set 1 turned over by hand (its
    own placement); the true poses, the priors (from a calibration ``tilt_deg`` and
    ``shift_mm`` off, at the commanded angles) and sample pairs between neighbours."""

    def __init__(self, per_set: int = 8, sets: int = 1, tilt_deg: float = 0.3, shift_mm: float = 1.0,
                 pair_tilt_deg: float = 0.15, pair_turn_deg: float = 0.01, seed: int = 1) -> None:
        rng = np.random.default_rng(seed)
        self.views, self.true, self.prior, self.angle = [], {}, {}, {}
        cal = Axis(AXIS.point + [shift_mm, 0, 0], rotation_from_rotvec([np.radians(tilt_deg), 0, 0]) @ AXIS.direction)
        self.calibrated = cal
        for s in range(sets):
            # scan frame: the object's centre at the origin; set 1's object lies turned over
            g = make_transform(rotation_from_rotvec([np.pi * s, 0, 0]), np.zeros(3)) @ make_transform(np.eye(3), -CENTRE)
            for k in range(per_set):
                v = s * per_set + k
                commanded = 2 * np.pi * k / per_set
                self.angle[v] = commanded + (np.radians(rng.normal(0, 0.3)) if k else 0.0)  # backlash, noise
                self.true[v] = g @ turntable_transform(AXIS.point, AXIS.direction, -self.angle[v])
                self.prior[v] = g @ turntable_transform(cal.point, cal.direction, -commanded)
                self.views.append(RegView(v, s, transform_points(np.linalg.inv(self.true[v]), np.zeros((1, 3))),
                                          np.zeros((1, 3)), self.prior[v]))
        self.samples = []
        n = per_set * sets
        pairs = [(a, s * per_set + (a - s * per_set + k) % per_set) for s in range(sets)
                 for a in range(s * per_set, (s + 1) * per_set) for k in (1, 2)]
        pairs += [(a, a + per_set) for a in range(n - per_set)]  # across the sets
        for a, b in pairs:
            x = rng.normal(size=(200, 3))
            x = RADIUS * x / np.linalg.norm(x, axis=1, keepdims=True)  # object frame: centre at 0
            up = self.true[a][:3, :3] @ AXIS.direction  # the table's axis in the scan frame at view a
            w = np.cross(up, rng.normal(size=3))
            w = np.radians(pair_tilt_deg) * w / np.linalg.norm(w) + np.radians(pair_turn_deg) * rng.normal() * up
            err = make_transform(rotation_from_rotvec(w), np.zeros(3))  # ICP's error: a turn about the centre
            pa = transform_points(np.linalg.inv(self.true[a]), x) + rng.normal(0, 0.02, x.shape)
            pb = transform_points(np.linalg.inv(self.true[b]) @ err, x) + rng.normal(0, 0.02, x.shape)
            self.samples.append(Samples(a, b, pa, pb))

    def errors_deg(self, poses: dict[int, np.ndarray], anchor: int = 0) -> float:
        """The worst view's rotation error (deg) relative to ``anchor``, against the truth."""
        worst = 0.0
        for v, pose in poses.items():
            est = np.linalg.inv(poses[anchor]) @ pose
            true = np.linalg.inv(self.true[anchor]) @ self.true[v]
            worst = max(worst, rotation_angle_deg((np.linalg.inv(true) @ est)[:3, :3]))
        return worst


def test_fit_axis_of_turns_about_a_line():
    """The line of exact turns about it: direction and point to 1e-9."""
    motions = [turntable_transform(AXIS.point, AXIS.direction, np.radians(a)) for a in (30, -75, 160)]
    got = fit_axis(motions, like=AXIS.direction, near=CENTRE)
    assert np.allclose(got.direction, AXIS.direction, atol=1e-9)
    assert AXIS.distance(got.point) < 1e-9 and np.allclose(got.point, AXIS.foot(CENTRE), atol=1e-9)
    assert fit_axis([np.eye(4)]) is None
    assert signed_angle(motions[1][:3, :3], AXIS.direction) == pytest.approx(np.radians(-75), abs=1e-12)


@pytest.mark.parametrize("per_set, sets, worst_deg", [(12, 1, 0.055), (6, 2, 0.075)])
def test_axis_model_recovers_axis_and_angles_where_free_poses_tilt(per_set, sets, worst_deg):
    """Pair errors of 0.15 deg tilt and 0.01 deg about the axis, three seeds: the free
    solution's worst view is 0.10-0.28 deg off; on the axis model at most 0.05 deg (one
    set of 12 views; 0.015-0.050 measured) or 0.07 deg (two sets of 6, the second set's
    placement from cross-set pairs alone; 0.022-0.067), the axis within 0.03 deg and
    0.01 mm of the truth (the calibration 0.3 deg and 1 mm off, which the report shows)
    and every angle within 0.02 deg of the true one (the commanded ones 0.3 deg off)."""
    for seed in (1, 2, 3):
        syn = Synthetic(sets=sets, per_set=per_set, seed=seed)
        free = pulli(syn.prior, syn.samples, 0, 1e-7).poses
        poses, rep = turntable_model(free, syn.samples, syn.views, syn.prior, 0, syn.calibrated)
        free_deg, axis_deg = syn.errors_deg(free), syn.errors_deg(poses)
        fitted = fit_axis([np.linalg.inv(poses[0]) @ poses[v] for v in range(1, per_set)],
                          like=AXIS.direction, near=CENTRE)  # the model's poses turn about it exactly
        tilt = angle_between_deg(fitted.direction, AXIS.direction)
        angle_err = max(abs((x["fitted_deg"] - np.degrees(syn.angle[x["index"]]) + 180) % 360 - 180)
                        for x in rep["views"])
        commanded_err = max(abs(x["error_deg"]) for x in rep["views"])
        print(f"{sets} set(s) of {per_set}, seed {seed}: worst view free {free_deg:.4f} deg, axis "
              f"{axis_deg:.4f} deg; axis off the truth {tilt:.4f} deg, {AXIS.distance(fitted.point):.4f} mm; "
              f"vs calibrated {rep['vs_calibrated_deg']} deg, {rep['offset_mm']} mm; angles vs true "
              f"{angle_err:.4f} deg, vs commanded {commanded_err:.3f} deg")
        assert free_deg > 0.1
        assert axis_deg <= worst_deg and axis_deg < 0.6 * free_deg
        assert tilt <= 0.03 and AXIS.distance(fitted.point) <= 0.01
        assert rep["vs_calibrated_deg"] == pytest.approx(0.3, abs=0.04)
        assert rep["offset_mm"] == pytest.approx(1.04, abs=0.02)  # the shift and the tilt, at the object
        assert angle_err <= 0.02 and commanded_err > 0.3
        assert rep["sample_rms_mm"]["axis"] >= rep["sample_rms_mm"]["free"]  # fewer dof than free
    again, _ = turntable_model(free, syn.samples, syn.views, syn.prior, 0, syn.calibrated)
    assert all(np.array_equal(again[v], poses[v]) for v in poses)  # deterministic


def test_axis_model_skips_sets_that_do_not_turn():
    """One view a set: no axis to fit; the free poses are kept and the report says so."""
    syn = Synthetic(per_set=2)
    views = [RegView(v.index, v.index, v.points, v.normals, v.prior) for v in syn.views]
    free = pulli(syn.prior, syn.samples, 0, 1e-7).poses
    poses, rep = turntable_model(free, syn.samples, views, syn.prior, 0)
    assert "skipped" in rep and all(np.array_equal(poses[v], free[v]) for v in free)


def test_without_a_calibrated_axis_the_priors_give_it():
    """No calibrated axis given (``register_views`` called without one): the priors' own
    axis is the reference, turned so the views turn forward (view 1 commanded at 45 deg,
    not 315); the poses are the same as with the calibration's."""
    syn = Synthetic(per_set=8)
    free = pulli(syn.prior, syn.samples, 0, 1e-7).poses
    poses, rep = turntable_model(free, syn.samples, syn.views, syn.prior, 0)
    given, rep_given = turntable_model(free, syn.samples, syn.views, syn.prior, 0, syn.calibrated)
    assert [x["commanded_deg"] for x in rep["views"]] == pytest.approx([45.0 * k for k in range(8)], abs=1e-6)
    assert rep["vs_calibrated_deg"] == pytest.approx(rep_given["vs_calibrated_deg"], abs=1e-4)
    assert all(np.allclose(poses[v], given[v], atol=1e-9) for v in poses)
