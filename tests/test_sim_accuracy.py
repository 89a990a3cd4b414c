"""Decode and 3D accuracy on the default sim rig, against the sim's ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from scanner.codecs import GrayCodeCodec
from scanner.fitting import fit_plane, fit_sphere
from scanner.triangulation import Triangulator

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def decoded(sim_capture):
    return sim_capture.codec.decode(sim_capture.stack, sim_capture.projector_size)


def test_decode_coverage_and_correctness(sim_capture, decoded):
    gt, corr = sim_capture.truth, decoded
    lit = gt.seen & (gt.lit_fraction == 1)  # every sub-sample of the pixel is lit
    shadow = gt.seen & (gt.lit_fraction == 0)
    assert lit.sum() > 500_000 and shadow.sum() > 50_000
    coverage = corr.valid[lit].mean()
    good = lit & corr.valid
    within1 = ((np.abs(corr.u - gt.u) <= 1) & (np.abs(corr.v - gt.v) <= 1))[good].mean()
    exact = ((corr.u == np.rint(gt.u)) & (corr.v == np.rint(gt.v)))[good].mean()
    shadow_points = corr.valid[shadow].mean()
    print(f"coverage {coverage:.4f} within1 {within1:.5f} exact {exact:.4f} shadow {shadow_points:.5f}")
    assert coverage >= 0.98
    assert within1 >= 0.995
    assert exact >= 0.90
    assert shadow_points < 0.001


def test_opencv_rule_loses_stripe_edges(sim_capture):
    """OpenCV's any-bit rule keeps far fewer lit pixels (about 78 %) than the default."""
    gt = sim_capture.truth
    lit = gt.seen & (gt.lit_fraction == 1)
    strict = GrayCodeCodec(rule="opencv", shadow_threshold=15, bit_threshold=5)
    corr = strict.decode(sim_capture.stack, sim_capture.projector_size)
    assert 0.70 < corr.valid[lit].mean() < 0.86


def _segment(sim_capture, cloud, body: int) -> np.ndarray:
    """Points whose pixel sees only ``body`` (ground-truth segmentation, as VDI 2634 does
    by selecting the artefact's region)."""
    gt = sim_capture.truth
    ids = gt.object_id.ravel()[cloud.pixels]
    pure = gt.pure.ravel()[cloud.pixels]
    return cloud.points[(ids == body) & pure]


def check_3d(sim_capture, cloud, radius_tol=0.15, spacing_tol=0.2, plane_rms=0.6,
             normal_deg=0.05, surface_rms_frac=0.001):
    world = sim_capture.world
    names = [b.name for b in world.bodies]
    spheres = [fit_sphere(_segment(sim_capture, cloud, names.index(n)), trim_sigma=4.0)
               for n in ("sphere-left", "sphere-right")]
    for s in spheres:
        assert abs(s.radius - 25.0) <= radius_tol, s
    spacing = float(np.linalg.norm(spheres[0].center - spheres[1].center))
    assert abs(spacing - 180.0) <= spacing_tol
    plane = fit_plane(_segment(sim_capture, cloud, names.index("plane")))
    true_n = world.bodies[names.index("plane")].pose[:3, 2]
    angle = np.degrees(np.arccos(min(1.0, abs(float(plane.normal @ true_n)))))
    assert plane.rms <= plane_rms
    assert angle <= normal_deg
    dist = world.distance_to_surface(cloud.points)
    rms = float(np.sqrt(np.mean(dist**2)))
    working_distance = 600.0
    assert rms <= surface_rms_frac * working_distance
    return spheres, spacing, plane, angle, rms


def test_ray_ray_meets_3d_targets(sim_capture, decoded):
    cloud = Triangulator(sim_capture.calibration, "ray-ray", 1.5)(decoded)
    assert len(cloud) > 900_000
    spheres, spacing, plane, angle, rms = check_3d(sim_capture, cloud)
    print(f"radii {spheres[0].radius:.3f} {spheres[1].radius:.3f} spacing {spacing:.3f} "
          f"plane rms {plane.rms:.3f} normal {angle:.4f} deg surface rms {rms:.3f}")


def test_ray_plane_meets_3d_targets(sim_capture, decoded):
    cloud = Triangulator(sim_capture.calibration, "ray-plane", 1.5)(decoded)
    spheres, spacing, plane, angle, rms = check_3d(sim_capture, cloud)
    print(f"radii {spheres[0].radius:.3f} {spheres[1].radius:.3f} spacing {spacing:.3f} "
          f"plane rms {plane.rms:.3f} normal {angle:.4f} deg surface rms {rms:.3f}")


@pytest.mark.parametrize("method", ["ray-ray", "ray-plane"])
def test_triangulation_is_exact_for_true_correspondences(sim_capture, decoded, method):
    """With the sim's true (sub-pixel) u, v the triangulated point is the true point, to
    float32's resolution: thousands of times closer than with the decoded (integer) u, v.
    Ray-plane too, though the projector's distortion curves its columns."""
    from dataclasses import replace

    gt = sim_capture.truth
    ok = gt.seen & (gt.lit_fraction == 1)
    exact = replace(decoded, u=np.where(ok, gt.u, np.nan).astype(np.float32),
                    v=np.where(ok, gt.v, np.nan).astype(np.float32), valid=ok, subpixel=True)
    tri = Triangulator(sim_capture.calibration, method, 1.5)
    truth = gt.points.reshape(-1, 3)
    cloud = tri(exact)
    err = np.linalg.norm(cloud.points - truth[cloud.pixels], axis=1)
    coarse = tri(replace(decoded, valid=decoded.valid & ok))
    coarse_err = np.linalg.norm(coarse.points - truth[coarse.pixels], axis=1)
    rms = float(np.sqrt(np.mean(err**2)))
    coarse_rms = float(np.sqrt(np.mean(coarse_err**2)))
    print(f"{method} true u, v: {len(cloud)} of {ok.sum()} points, error rms {1e3 * rms:.3f} um, "
          f"p99 {1e3 * np.percentile(err, 99):.3f} um, max {1e3 * err.max():.3f} um; "
          f"decoded u, v: rms {coarse_rms:.3f} mm")
    assert len(cloud) == ok.sum()
    assert rms < 2e-4 and err.max() < 1e-3  # mm; measured 0.04 and 0.18 um
    assert rms < coarse_rms / 1000


def test_validation_finds_the_artefact_without_ground_truth(sim_capture, decoded):
    """The wizard's validate step: RANSAC plane, clustered spheres, no ground truth used."""
    from scanner.validation import load_artefact, validate_cloud

    from .conftest import CONFIGS

    cloud = Triangulator(sim_capture.calibration, "ray-ray", 1.5)(decoded)
    rep = validate_cloud(cloud.points, load_artefact(CONFIGS / "artefacts" / "vdi2634.yaml"))
    print(rep.summary())
    assert len(rep.radii_mm) == 2
    assert max(abs(e) for e in rep.radius_errors_mm) <= 0.15
    assert abs(rep.spacing_error_mm) <= 0.2 and rep.plane_rms_mm <= 0.6
    assert rep.plane_points > 500_000
