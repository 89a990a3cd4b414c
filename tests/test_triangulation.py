"""Triangulation against exact synthetic geometry: oriented column planes, sub-pixel
ray-plane and ray-ray (pinhole and distorting projector lenses), nearly parallel rays.

Each scene is a smooth surface seen by every camera pixel; its points are projected into
the projector in float64, so every camera pixel has its exact sub-pixel (u, v)."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import load_rig
from scanner.calibration import Calibration, LensParams, RigidTransform
from scanner.geometry import invert_transform, make_transform, rotation_from_rotvec
from scanner.triangulation import Triangulator
from scanner.types import CorrespondenceMap
from sim.world import SimWorld

from .conftest import CONFIGS

PINHOLE = [0.0] * 5
DISTORTED = [0.02, -0.01, 0.0005, 0.0003, 0.0]  # the default sim projector's lens
STRONG = [0.08, -0.03, 0.001, 0.001, 0.0]


def synthetic_calibration(baseline_mm: float, projector_dist: list[float]) -> Calibration:
    """A small camera (with distortion) and a projector ``baseline_mm`` to its side (and
    a little below), turned to look at the camera's axis 500 mm away."""
    cam = LensParams(size_wh=(320, 240), fx=400.0, fy=400.0, cx=161.3, cy=118.9,
                     dist=[-0.1, 0.05, 0.0008, -0.0005, 0.0])
    proj = LensParams(size_wh=(300, 200), fx=380.0, fy=380.0, cx=149.0, cy=190.0,
                      dist=list(projector_dist))
    centre = np.array([baseline_mm, 0.3 * baseline_mm, 0.0])
    rot = rotation_from_rotvec(np.radians([0.0, -np.degrees(np.arctan2(baseline_mm, 500.0)), 0.0]))
    return Calibration(camera=cam, projector=proj, source="test",
                       proj_from_cam=RigidTransform.from_matrix(make_transform(rot, -rot @ centre)))


def synthetic_scene(cal: Calibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N, 3), exact projector (u, v) (N, 2), lit mask) per camera pixel, float64:
    a tilted, rippled surface about 500 mm away."""
    cam, proj = cal.camera.lens(), cal.projector.lens()
    w, _ = cam.size_wh
    gx, gy = cam.pixel_grid().T
    depth = 500 + 0.2 * (gx - w / 2) + 25 * np.sin(gx / 37.0) * np.cos(gy / 23.0)
    points = cam.rays(cam.pixel_grid()) * depth[:, None]
    pfc = cal.proj_from_cam.matrix()
    pp = points @ pfc[:3, :3].T + pfc[:3, 3]
    uv = proj.project(pp)
    pw, ph = proj.size_wh
    lit = ((pp[:, 2] > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= pw - 0.5)
           & (uv[:, 1] >= -0.5) & (uv[:, 1] <= ph - 0.5))
    return points, uv, lit


def correspondences(cal: Calibration, uv: np.ndarray, lit: np.ndarray,
                    subpixel: bool = True) -> CorrespondenceMap:
    """The map of the exact (u, v), or of the integer projector pixels that contain them."""
    w, h = cal.camera.size_wh
    u = np.where(lit, uv[:, 0], np.nan)
    v = np.where(lit, uv[:, 1], np.nan)
    if not subpixel:
        u, v = np.rint(u), np.rint(v)
    zeros = np.zeros((h, w), np.uint8)
    mask = lit.reshape(h, w)
    return CorrespondenceMap(u.reshape(h, w).astype(np.float32), v.reshape(h, w).astype(np.float32),
                             mask, mask.astype(np.float32), zeros, zeros, subpixel=subpixel)


def errors(cal: Calibration, method: str, subpixel: bool = True) -> tuple[np.ndarray, int]:
    """3D error (mm) of each triangulated point, and how many pixels were lit."""
    points, uv, lit = synthetic_scene(cal)
    cloud = Triangulator(cal, method, 1e3)(correspondences(cal, uv, lit, subpixel))
    assert len(cloud) == lit.sum()
    return np.linalg.norm(cloud.points - points[cloud.pixels], axis=1), int(lit.sum())


def test_column_planes_are_oriented_alike_on_the_default_rig():
    """Every column's plane normal points along the projector's x axis, with unit
    component there (eigh's signs are arbitrary: one of the 1279 adjacent pairs of the
    default rig came out flipped before)."""
    cal = SimWorld(load_rig(CONFIGS / "sim-rig.yaml")).true_calibration()
    normals = Triangulator(cal, "ray-plane").tables.planes[:3].T.astype(np.float64)
    x_axis = invert_transform(cal.proj_from_cam.matrix())[:3, 0]
    dots = np.einsum("ij,ij->i", normals[:-1], normals[1:])
    unit = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    turn = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", unit[:-1], unit[1:]), -1, 1)))
    print(f"{len(dots)} adjacent pairs, normals turn {turn.min():.4f} to {turn.max():.4f} deg")
    assert len(dots) == 1279 and (dots > 0).all()
    np.testing.assert_allclose(normals @ x_axis, 1.0, atol=1e-6)


@pytest.mark.parametrize("lens", [PINHOLE, DISTORTED, STRONG], ids=["pinhole", "distorted", "strong"])
@pytest.mark.parametrize("method", ["ray-plane", "ray-ray"])
def test_sub_pixel_correspondences_give_the_exact_points(method, lens):
    """Exact sub-pixel (u, v): points within a micrometre or so (float32 tables), a
    thousandth of the error of the integer pixels. Ray-plane on a pinhole projector is
    the column planes interpolated in u; with distortion the columns curve and
    ray-plane follows the curve."""
    cal = synthetic_calibration(150.0, lens)
    err, lit = errors(cal, method)
    coarse, _ = errors(cal, method, subpixel=False)
    rms, worst = float(np.sqrt(np.mean(err**2))), float(err.max())
    coarse_rms = float(np.sqrt(np.mean(coarse**2)))
    print(f"{method} {lit} points: rms {rms:.2e} max {worst:.2e} mm; integer pixels rms {coarse_rms:.3f} mm")
    assert lit > 10_000
    assert rms < 5e-4 and worst < 2e-3
    assert rms < coarse_rms / 1000


def closest_reference(d: np.ndarray, p: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth along camera rays ``d`` (N, 3) of their points closest to the projector rays
    ``p`` from ``c``, and the rays' distance: the 2x2 normal equations, in long double
    (at 1e-5 rad the normal equations lose ten digits)."""
    d, p, c = (np.asarray(x, np.longdouble) for x in (d, p, c))
    a, b, e = np.einsum("ij,ij->i", d, d), np.einsum("ij,ij->i", d, p), np.einsum("ij,ij->i", p, p)
    f, g = d @ c, p @ c
    den = a * e - b * b
    s = (f * e - b * g) / den
    t = (b * f - a * g) / den
    gap = np.sqrt(np.sum((d * s[:, None] - c - p * t[:, None]) ** 2, axis=1))
    return s.astype(np.float64), gap.astype(np.float64)


def test_nearly_parallel_rays_match_a_high_precision_reference():
    """A 0.5 mm baseline at 500 mm: camera and projector rays 0.01 to 3 mrad apart. On
    the same (float32) rays the kernel agrees with long-double normal equations to
    float32's resolution, where 1 - (d1 . d2)^2 in float32 (the earlier form) is off by
    percents; with the exact sub-pixel (u, v) the points stay within 0.04 mm."""
    cal = synthetic_calibration(0.5, PINHOLE)
    points, uv, lit = synthetic_scene(cal)
    tri = Triangulator(cal, "ray-ray", 1e3)
    cloud = tri(correspondences(cal, uv, lit, subpixel=False))
    pixels = np.flatnonzero(lit)
    d = tri.tables.cam[:, pixels].T.astype(np.float64)
    k = (np.rint(uv[pixels, 1]) * cal.projector.size_wh[0] + np.rint(uv[pixels, 0])).astype(np.int64)
    p = tri.tables.projector_rays(k)
    c = tri.tables.center
    s_ref, gap_ref = closest_reference(d, p, c)
    ahead = s_ref > 0  # rounded to whole pixels, some rays meet behind the camera
    np.testing.assert_array_equal(cloud.pixels, pixels[ahead])
    d, p, s_ref, gap_ref = d[ahead], p[ahead], s_ref[ahead], gap_ref[ahead]
    angle = np.arcsin(np.linalg.norm(np.cross(d, p / np.linalg.norm(p, axis=1, keepdims=True)), axis=1))
    s = np.einsum("ij,ij->i", cloud.points.astype(np.float64), d) / np.einsum("ij,ij->i", d, d)
    rel = np.abs(s / s_ref - 1)
    d32, p32 = d.astype(np.float32), (p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)
    c32 = c.astype(np.float32)
    bb = np.einsum("ij,ij->i", d32, p32)
    with np.errstate(divide="ignore", invalid="ignore"):  # (d . p)^2 even rounds to 1
        naive = (d32 @ c32 - bb * (p32 @ c32)) / (np.float32(1) - bb * bb)
    naive_rel = np.abs(naive / s_ref - 1)
    print(f"ray angle {np.degrees(angle.min()):.4f}..{np.degrees(angle.max()):.4f} deg; kernel vs reference "
          f"max rel {rel.max():.1e}, gap max diff {np.abs(cloud.gaps - gap_ref).max():.1e} mm; "
          f"float32 1-(d.p)^2 form median rel {np.median(naive_rel):.1e} max {naive_rel.max():.1e}")
    assert angle.max() < 3e-3
    assert rel.max() < 3e-7  # float32 output: 6e-8
    np.testing.assert_allclose(cloud.gaps, gap_ref, atol=1e-4)
    assert np.median(naive_rel) > 100 * rel.max()  # the case is ill-conditioned indeed

    exact = tri(correspondences(cal, uv, lit))
    err = np.linalg.norm(exact.points - points[exact.pixels], axis=1)
    print(f"exact (u, v): rms {np.sqrt(np.mean(err**2)):.4f} max {err.max():.4f} mm")
    assert np.sqrt(np.mean(err**2)) < 0.05 and err.max() < 0.2


def test_ray_plane_follows_curved_columns_at_small_triangulation_angles():
    """Down to a 5 mm baseline at 500 mm (0.6 degree) the Newton steps from the column's
    best-fit plane still land on the curved column."""
    err, _ = errors(synthetic_calibration(5.0, DISTORTED), "ray-plane")
    print(f"5 mm baseline: rms {np.sqrt(np.mean(err**2)):.2e} max {err.max():.2e} mm")
    assert err.max() < 0.02


def numpy_grid_normals(points: np.ndarray, pixels: np.ndarray, shape) -> np.ndarray:
    """The numpy form of the pixel-grid normals (what the compiled pass replaced)."""
    h, w = shape
    grid = np.full((h, w, 3), np.nan, np.float32)
    grid.reshape(-1, 3)[pixels] = points
    dx = np.full_like(grid, np.nan)
    dy = np.full_like(grid, np.nan)
    dx[:, 1:-1] = grid[:, 2:] - grid[:, :-2]
    dy[1:-1] = grid[2:] - grid[:-2]
    n = np.cross(dy.reshape(-1, 3)[pixels], dx.reshape(-1, 3)[pixels])
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
    n[np.einsum("ij,ij->i", n, points) > 0] *= -1
    n[~np.isfinite(n).all(axis=1)] = 0.0
    return n.astype(np.float32)


def test_grid_normals_equal_the_numpy_form_and_face_the_camera():
    """A bumpy surface seen on a 60x80 grid with holes, in shuffled point order."""
    from scanner.kernels import grid_normals

    rng = np.random.default_rng(5)
    h, w = 60, 80
    ys, xs = np.mgrid[0:h, 0:w]
    z = 500 + 20 * np.sin(xs / 9.0) * np.cos(ys / 7.0)
    pts = np.stack([(xs - w / 2) * z / 800, (ys - h / 2) * z / 800, z], -1).reshape(-1, 3).astype(np.float32)
    keep = rng.permutation(np.flatnonzero(rng.random(h * w) > 0.1))  # holes; any order
    pts[keep[:5]] = pts[keep[5:10]]  # some coincident neighbours: no normal there
    got = grid_normals(pts[keep], keep, (h, w))
    want = numpy_grid_normals(pts[keep], keep, (h, w))
    np.testing.assert_allclose(got, want, atol=2e-7)
    nonzero = (got != 0).any(axis=1)
    assert 0.5 < nonzero.mean() < 0.9
    assert np.allclose(np.linalg.norm(got[nonzero], axis=1), 1, atol=1e-6)
    assert (np.einsum("ij,ij->i", got[nonzero], pts[keep][nonzero]) < 0).all()
    with pytest.raises(ValueError, match="grid_normals"):
        grid_normals(pts[:3], np.array([0, 1, h * w]), (h, w))


@pytest.mark.parametrize("dist", [PINHOLE, STRONG])
def test_projector_table_rays_project_onto_their_pixels(dist):
    """The 2-float projector table, (x', y') per projector pixel, as the kernels turn it
    into rays (``RayTables.projector_rays``): every ray, taken into the projector frame
    and through the projector's own (distorting) model, lands on its pixel's centre, at
    unit depth along the projector's axis."""
    cal = synthetic_calibration(80.0, dist)
    tables = Triangulator(cal, "ray-ray").tables
    pw, ph = cal.projector.size_wh
    assert tables.proj.shape == (pw * ph, 2) and tables.proj.dtype == np.float32
    rays = tables.projector_rays(np.arange(pw * ph))
    pfc = cal.proj_from_cam.matrix()
    in_proj = rays @ pfc[:3, :3].T  # directions: the rotation only
    np.testing.assert_allclose(in_proj[:, 2], 1.0, atol=1e-12)
    uv = cal.projector.lens().project(in_proj)
    err = np.abs(uv - cal.projector.lens().pixel_grid())
    assert err.max() < 5e-5  # float32 (x', y'): 6e-6 px on this projector
