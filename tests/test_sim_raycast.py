"""The compiled sim caster and sensor passes against the numpy code they replaced."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from scanner.config import parse_rig
from sim import raycast, sensor
from sim.world import SimWorld

from .conftest import CONFIGS


def small_rig(name: str, width: int = 200, height: int = 160):
    """A rig file with its camera at a low resolution (same field of view)."""
    path = CONFIGS / name
    data = yaml.safe_load(path.read_text())
    lens = data["camera"]["lens"]
    scale = width / lens["size_wh"][0]
    lens.update(size_wh=[width, height], fx=lens["fx"] * scale, fy=lens["fy"] * scale,
                cx=lens["cx"] * scale, cy=lens["cy"] * scale)
    return parse_rig(data, path)


def numpy_nearest(bodies, o, d, t_min):
    """The numpy reference: each body's Shape.intersect, nearest strictly first."""
    n = len(d)
    t_best, idx, normal = np.full(n, np.inf), np.full(n, -1, np.int16), np.zeros((n, 3))
    for i, body in enumerate(bodies):
        t, nrm = body.intersect(o, d, t_min)
        closer = t < t_best
        t_best[closer], idx[closer], normal[closer] = t[closer], i, nrm[closer]
    return t_best, idx, normal


def numpy_shade(world: SimWorld, d: np.ndarray):
    """The numpy shading the compiled caster replaced (lookup tables of one ray block)."""
    n = len(d)
    t, idx, normal = numpy_nearest(world.bodies, np.zeros_like(d), d, 1e-6)
    hit = idx >= 0
    p = d * np.where(hit, t, 0.0)[:, None]
    normal[np.einsum("ij,ij->i", normal, d) > 0] *= -1
    albedo = np.zeros(n)
    for i, body in enumerate(world.bodies):
        sel = idx == i
        if sel.any():
            albedo[sel] = body.albedo_at(p[sel])
    pfw = world.projector_from_world
    pp = p @ pfw[:3, :3].T + pfw[:3, 3]
    front = hit & (pp[:, 2] > 1.0)
    uv = np.full((n, 2), -1e4)
    uv[front] = world.projector_lens.project(pp[front])
    pw, ph = world.projector_lens.size_wh
    inside = front & (uv[:, 0] >= -0.5) & (uv[:, 0] <= pw - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= ph - 0.5)
    to_proj = world.world_from_projector[:3, 3] - p
    dist = np.linalg.norm(to_proj, axis=1)
    to_proj /= np.maximum(dist, 1e-9)[:, None]
    cos_p = np.einsum("ij,ij->i", normal, to_proj)
    lit = inside & (cos_p > 0)
    sel = np.flatnonzero(lit)
    t_occ, _, _ = numpy_nearest(world.bodies, p[sel] + normal[sel] * 1e-4, to_proj[sel], 1e-4)
    lit[sel[t_occ < dist[sel] - 1e-3]] = False
    white, ref = world.cam_cfg.white_level_dn, world.cam_cfg.reference_distance_mm
    gain = np.where(lit, albedo * white * cos_p * (ref / np.maximum(dist, 1e-9)) ** 2, 0.0)
    uv[~lit] = -1e4
    p[~hit] = np.nan
    return (uv[:, 0].astype(np.float32), uv[:, 1].astype(np.float32), gain.astype(np.float32),
            (albedo * white * world.ambient).astype(np.float32), lit, idx, p)


@pytest.mark.parametrize("name, angle_deg", [("sim-rig.yaml", 0.0), ("sim-turntable.yaml", 45.0)])
def test_compiled_cast_matches_the_numpy_shading(name, angle_deg):
    world = SimWorld(small_rig(name))
    world.set_turntable_angle(np.radians(angle_deg))
    rays = world._rays(np.array([-0.25, 0.25]))
    cast = world._cast_rays(rays, keep_points=True)
    ref = numpy_shade(world, rays.reshape(-1, 3))
    got = (cast.map_u, cast.map_v, cast.gain, cast.ambient, cast.lit, cast.hit_id, cast.points)
    hits = np.bincount(ref[5] + 1, minlength=len(world.bodies) + 1)
    assert (hits > 100).all() and 0.02 < ref[4].mean() < 0.98  # misses, every body, lit and not
    for a, b in zip(got[4:6], ref[4:6]):  # hit body and shadow: the same decisions
        assert np.array_equal(a.ravel(), b)
    for a, b in zip(got[:4], ref[:4]):  # float32 tables: equal, or within the last bits
        assert np.allclose(a.ravel(), b, rtol=1e-6, atol=0)
    assert np.allclose(got[6].reshape(-1, 3), ref[6], rtol=1e-12, atol=1e-9, equal_nan=True)


def test_nearest_hits_match_each_shape():
    world = SimWorld(small_rig("sim-turntable.yaml"))
    world.bodies += SimWorld(small_rig("sim-rig.yaml")).bodies  # spheres and a plane too
    rng = np.random.default_rng(4)
    origin = rng.normal(size=(5_000, 3)) * 30 + [0, 0, 300]
    target = rng.normal(size=(5_000, 3)) * [80, 60, 40] + [0, 0, 610]
    d = target - origin
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, idx, normals = raycast.nearest_hits(raycast.pack(world.bodies), origin, d, 1e-4)
    t_ref, idx_ref, n_ref = numpy_nearest(world.bodies, origin, d, 1e-4)
    assert set(range(len(world.bodies))) <= set(np.unique(idx_ref))  # every body is hit
    # Embree takes float32 rays, built here and there from float64 equal to the last bits
    assert np.array_equal(idx, idx_ref)
    assert np.allclose(t, t_ref, rtol=1e-6)
    assert np.isclose(normals, n_ref, atol=1e-12).all(axis=1).mean() > 0.9999


def test_camera_rays_are_cast_once_per_lens():
    rig = small_rig("sim-rig.yaml")
    a, b = SimWorld(rig), SimWorld(rig)
    offsets = np.array([-0.25, 0.25])
    rays = a._rays(offsets)
    assert b._rays(offsets) is rays and not rays.flags.writeable
    pix = np.array([[-0.25, 0.25], [-0.25, -0.25]])  # samples (row 1, column 0) and (0, 0)
    assert np.array_equal(rays[1, 0], a.camera_lens.rays(pix[:1])[0])
    assert np.array_equal(rays[0, 0], a.camera_lens.rays(pix[1:])[0])
    assert a._rays(np.zeros(1)).shape == (160, 200, 3)


@pytest.mark.parametrize("scale, gain", [(1.0, 1.0), (0.37, 2.5)])
def test_sensor_passes_are_the_numpy_expressions_bit_for_bit(scale, gain):
    rng = np.random.default_rng(2)
    light, g, amb = (rng.random((3, 64, 96), dtype=np.float32) * [[[1.0]], [[300.0]], [[9.0]]]).astype(np.float32)
    expected = light * g + amb
    if scale != 1.0:
        expected *= np.float32(scale)
    assert np.array_equal(sensor.signal(light, g, amb, scale), expected)
    signal = (rng.random((64, 96), dtype=np.float32) * 320 - 20).astype(np.float32)  # dark to saturated
    z = rng.standard_normal(signal.shape, dtype=np.float32)
    s = np.maximum(signal, 0)
    noisy = s + np.sqrt(1.5**2 + s * (255.0 / 10000.0)) * z
    if gain != 1.0:
        noisy *= np.float32(gain)
    expected = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    assert np.array_equal(sensor.grey_levels(signal, z, 1.5, 10000.0, gain), expected)


def test_smooth_shading_of_a_mesh_follows_the_surface_it_approximates():
    """``shading: smooth``: a coarse sphere mesh lit with its vertex normals interpolated
    is within about a degree of the true sphere's normal where the flat facets are
    off by degrees; the hit distances are the same."""
    import open3d as o3d

    from sim.scene import Mesh

    ico = o3d.geometry.TriangleMesh.create_sphere(40.0, resolution=12)
    v, t = np.asarray(ico.vertices), np.asarray(ico.triangles)
    flat, smooth = Mesh(v, t), Mesh(v, t, smooth=True)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rays = np.concatenate([-150.0 * d + rng.uniform(-15, 15, (5000, 3)), d], axis=1).astype(np.float32)
    (t_flat, n_flat), (t_smooth, n_smooth) = flat.cast(rays), smooth.cast(rays)
    hit = np.isfinite(t_flat)
    assert hit.sum() > 4000 and np.array_equal(t_flat, t_smooth)
    p = rays[hit, :3] + rays[hit, 3:] * t_flat[hit, None]
    true = p / np.linalg.norm(p, axis=1, keepdims=True)

    def rms_deg(n):
        return np.sqrt(np.mean(np.degrees(np.arccos(np.clip(np.sum(n[hit] * true, axis=1), -1, 1))) ** 2))

    print(rms_deg(n_flat), rms_deg(n_smooth))
    assert rms_deg(n_flat) > 3.0 and rms_deg(n_smooth) < 0.25 * rms_deg(n_flat)
