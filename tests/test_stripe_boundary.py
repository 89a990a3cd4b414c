"""The 4-frame stripe boundary codec (issue 11, Rusinkiewicz, Hall-Holt and Levoy 2002):
the patterns, the decoder on synthetic rows with known sub-pixel columns (static and
moving, hypothesis round trips for random projector sizes), the real-time decoder's
window, and end to end on the sim: the validation scene (configs/sim-rig-stripe-boundary.yaml)
and a sphere moving at 20 mm/s over a 30-frame run, against the sim's true projector
column at every boundary pixel; and `scanner capture` / `scanner process` with it."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter1d

from scanner import read_ply
from scanner.codecs.base import make_codec
from scanner.codecs.stripe_boundary import StripeBoundaryCodec, StripeBoundaryConfig
from scanner.config import load_rig, parse_rig
from scanner.errors import ConfigError
from scanner.fitting import fit_plane, fit_sphere_robust
from scanner.rig import build_rig
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack, PatternSequence
from sim.world import SimWorld

from .conftest import CONFIGS, capture_sim
from .test_config_errors import run_cli
from .test_sim_accuracy import _segment

SIZE = (1280, 800)


# ------------------------------------------------------------------ patterns
def test_four_binary_patterns_whose_boundaries_never_ghost_twice_running():
    codec = StripeBoundaryCodec()
    names = codec.pattern_names(SIZE)
    assert names == ("stripes0", "stripes1", "stripes2", "stripes3")
    assert codec.reference_index("white", SIZE) is None
    seq = codec.generate(SIZE)
    assert not seq.is_rgb and seq.images.shape == (4, 800, 1280)
    assert set(np.unique(seq.images).tolist()) == {0, 255}
    assert (seq.images == seq.images[:, :1]).all()  # vertical stripes
    width, offset = codec.layout(SIZE)
    assert (width, offset) == (11, 18) and codec.code.boundaries == 112
    cols = codec.boundary_columns(SIZE)
    line = seq.images[:, 0] > 0  # (4, W)
    change = line[:, 1:] != line[:, :-1]  # (frames, W - 1): an edge between columns x, x + 1
    np.testing.assert_array_equal(np.nonzero(change.any(axis=0))[0] + 0.5, cols)
    at = change[:, (cols - 0.5).astype(int)]  # (frames, boundaries): seen in that frame
    assert (at.sum(axis=0) >= 2).all()
    assert not (~at & ~np.roll(at, -1, axis=0)).any()  # no ghost twice running, cyclically
    assert (~at).sum() > 50  # ... but ghosts there are
    codes = codec.code.codes()[codec.stripe_of_column(SIZE)]
    left, right = codes[(cols - 0.5).astype(int)], codes[(cols + 0.5).astype(int)]
    np.testing.assert_array_equal(codec.code.table[left, right], np.arange(112))


def test_config_and_layout_errors():
    with pytest.raises(ValueError, match="ray-plane"):
        StripeBoundaryConfig().check_triangulation("ray-ray")
    StripeBoundaryConfig().check_triangulation("ray-plane")
    with pytest.raises(ValueError):
        StripeBoundaryConfig(frames=2)
    with pytest.raises(ConfigError, match="113 stripes.*under 4"):
        StripeBoundaryCodec().generate((400, 300))
    with pytest.raises(ConfigError, match="stripe_width: 113 stripes of 12 columns need 1356"):
        StripeBoundaryCodec(stripe_width=12).generate(SIZE)
    assert StripeBoundaryCodec(stripe_width=8).layout(SIZE) == (8, 188)
    codec = make_codec({"kind": "stripe-boundary", "frames": 3})
    assert isinstance(codec, StripeBoundaryCodec) and len(codec.pattern_names(SIZE)) == 3
    assert make_codec(codec.params()) == codec
    assert not StripeBoundaryConfig.dense  # boundaries only: no projector calibration


def test_rig_file_refuses_ray_ray():
    data = yaml.safe_load((CONFIGS / "sim-rig-stripe-boundary.yaml").read_text())
    assert load_rig(CONFIGS / "sim-rig-stripe-boundary.yaml").scan.codec.kind == "stripe-boundary"
    data["scan"]["triangulation"]["method"] = "ray-ray"
    with pytest.raises(ConfigError, match="ray-ray: the stripe-boundary codec codes projector "
                       "columns only"):
        parse_rig(data, CONFIGS / "rig.yaml")


# ------------------------------------------------------------------ synthetic rows
def _render(codec: StripeBoundaryCodec, proj_w: int, cam_w: int, scale: float, u0: float,
            frames: int | None = None, shift: float = 0.0, rows: int = 3, sigma: float = 1.0,
            noise: float = 0.0, seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``frames`` frames (default one per pattern) of the patterns over and over, seen by
    a camera whose pixel x sees projector column u0 + t * shift + x / scale in frame t (a
    surface sliding across the stripes by ``shift`` columns a frame); 8x supersampled,
    blurred by ``sigma`` camera pixels, a textured albedo, 2 % projector black and an
    ambient level. Returns the frames, each one's pattern and each pixel's true column
    in each frame (frames, W)."""
    n = len(codec.pattern_names((proj_w, 4))) if frames is None else frames
    seq = codec.generate((proj_w, 4))
    emission = 0.02 + 0.98 * seq.images[:, 0].astype(np.float64) / 255  # (patterns, Wp)
    ss = 8
    sub = ((np.arange(cam_w * ss) + 0.5) / ss - 0.5) / scale
    albedo = 0.6 + 0.25 * np.sin(np.arange(cam_w) / 37.0)
    out, truth, patterns = [], [], np.arange(n) % len(seq)
    for t in range(n):
        u = u0 + t * shift + sub
        light = emission[patterns[t], np.clip(np.floor(u + 0.5).astype(int), 0, proj_w - 1)]
        light = light.reshape(cam_w, ss).mean(axis=1)
        out.append(gaussian_filter1d(200 * light * albedo + 6.0, sigma, mode="nearest"))
        truth.append(u0 + t * shift + np.arange(cam_w) / scale)
    img = np.repeat(np.array(out)[:, None], rows, axis=1)
    img = img + noise * np.random.default_rng(seed).standard_normal(img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), patterns, np.array(truth)


def _expected(codec: StripeBoundaryCodec, proj_w: int, truth_u: np.ndarray, margin_px: float) -> np.ndarray:
    """The boundaries a row sees at least ``margin_px`` camera pixels from its ends."""
    cols = codec.boundary_columns((proj_w, 4))
    scale = 1 / (truth_u[1] - truth_u[0])
    return cols[(cols > truth_u[0] + margin_px / scale) & (cols < truth_u[-1] - margin_px / scale)]


def _decode(codec: StripeBoundaryCodec, frames: np.ndarray, proj_w: int, order=None):
    dec = codec.decoder((proj_w, 4), frames.shape[1:3])
    for i in (range(len(frames)) if order is None else order):
        dec.feed(int(i), frames[i])
    return dec.result()


def _check_row(out, row: int, truth: np.ndarray, expected: np.ndarray, tol: float) -> None:
    xs = np.nonzero(out.valid[row])[0]
    assert np.abs(out.u[row, xs] - truth[xs]).max() < tol
    near = np.abs(out.u[row, xs][:, None] - expected[None]) < 0.5
    assert (near.sum(axis=0) == 1).all(), expected[near.sum(axis=0) != 1]


def test_every_boundary_at_sub_pixel_columns():
    codec = StripeBoundaryCodec()
    frames, _, truth = _render(codec, 1280, 1500, 1.2, 3.3, noise=1.5)
    out = _decode(codec, frames, 1280)
    assert out.v is None and out.subpixel and out.projector_size_wh == (1280, 4)
    expected = _expected(codec, 1280, truth[0], 6)
    assert len(expected) >= 111
    for row in range(3):
        _check_row(out, row, truth[0], expected, 0.2)
    err = (out.u - truth[0])[out.valid]
    print(f"noise 1.5 DN: {out.valid.sum()} boundary pixels, u error rms "
          f"{np.sqrt(np.mean(err**2)):.4f}, max {np.abs(err).max():.4f} px")
    assert np.sqrt(np.mean(err**2)) < 0.06
    assert np.isnan(out.u[~out.valid]).all() and (out.confidence[~out.valid] == 0).all()
    # confidence: step over the sum of both sides, (bright - dark) / (bright + dark)
    assert (out.confidence[out.valid] > 0.6).all() and np.median(out.confidence[out.valid]) > 0.8
    # no white frame: texture and ambient are each pixel's brightest and darkest frame
    np.testing.assert_array_equal(out.texture, frames.max(axis=0))
    np.testing.assert_array_equal(out.ambient, frames.min(axis=0))


def test_frames_in_any_order_at_16_bits_and_in_colour_decode_alike():
    codec = StripeBoundaryCodec()
    frames, _, _ = _render(codec, 1280, 1500, 1.2, 3.3, noise=1.0)
    ref = _decode(codec, frames, 1280)
    shuffled = _decode(codec, frames, 1280, order=[3, 1, 0, 2])
    np.testing.assert_array_equal(shuffled.u, ref.u)
    deep = _decode(codec, frames.astype(np.uint16) * 257, 1280)
    np.testing.assert_allclose(deep.u, ref.u, atol=1e-3, equal_nan=True)
    assert deep.texture.dtype == np.uint16
    colour = _decode(codec, np.repeat(frames[..., None], 3, axis=3), 1280)
    np.testing.assert_allclose(colour.u, ref.u, atol=1e-3, equal_nan=True)
    assert colour.texture.shape == (*frames.shape[1:], 3)
    batch = codec.decode(CaptureStack(frames, codec.pattern_names((1280, 4))), (1280, 4))
    np.testing.assert_array_equal(batch.u, ref.u)


def test_decoder_refuses_missing_repeated_and_misshapen_frames():
    codec = StripeBoundaryCodec()
    dec = codec.decoder((1280, 4), (3, 40))
    frame = np.zeros((3, 40), np.uint8)
    dec.feed(0, frame)
    with pytest.raises(ValueError, match="fed twice"):
        dec.feed(0, frame)
    with pytest.raises(ValueError, match="expected 40x3"):
        dec.feed(1, np.zeros((40, 3), np.uint8))
    with pytest.raises(ValueError, match="4 patterns"):
        dec.feed(4, frame)
    with pytest.raises(ValueError, match="uint16, the earlier frames are uint8"):
        dec.feed(1, frame.astype(np.uint16))
    with pytest.raises(ValueError, match="missing frames: stripes1, stripes2, stripes3"):
        dec.result()


def test_real_time_decoder_tracks_a_sliding_surface_frame_by_frame():
    """A surface sliding across the stripes by 1.5 camera pixels a frame: from the fourth
    frame on, every push gives every boundary at its column in that frame (ghosts there
    moved on at their edges' speed); with the tracking radius under the motion the same
    frames lose most of them (the boundaries are matched from frame to frame, not read
    at fixed pixels)."""
    codec = StripeBoundaryCodec()
    scale, n = 1.2, 12
    frames, patterns, truth = _render(codec, 1280, 1500, scale, 3.3, frames=n, shift=1.5 / scale,
                                      noise=1.0)
    rt = codec.realtime((1280, 4), frames.shape[1:])
    found, errors = [], []
    for t in range(n):
        out = rt.push(int(patterns[t]), frames[t])
        if t < 3:
            assert out is None
            continue
        expected = _expected(codec, 1280, truth[t], 8)
        for row in range(3):
            _check_row(out, row, truth[t], expected, 0.5)
        found.append(out.valid[0].sum())
        errors.append((out.u - truth[t])[out.valid])
    err = np.concatenate(errors)
    print(f"one frame's edges (ghosts moved on): u error rms {np.sqrt(np.mean(err**2)):.4f}, "
          f"max {np.abs(err).max():.4f} px")
    assert min(found) >= 110 and np.sqrt(np.mean(err**2)) < 0.1
    # a window without one of every pattern (a dropped frame) gives no map
    assert rt.push(int(patterns[n - 1]), frames[n - 1]) is None
    slow = StripeBoundaryCodec(max_shift_px=0.5).realtime((1280, 4), frames.shape[1:])
    lost = [slow.push(int(patterns[t]), frames[t]) for t in range(n)]
    counts = [m.valid[0].sum() for m in lost[3:]]
    print(f"boundaries per frame: tracked {min(found)}, radius 0.5 px {max(counts)}")
    assert max(counts) < 0.5 * min(found)


@settings(max_examples=12, deadline=None)
@given(frames=st.sampled_from([3, 4, 5]), extra=st.integers(0, 300), scale=st.floats(1.1, 2.0),
       u0=st.floats(-3.0, 3.0), sigma=st.floats(0.4, 1.2))
def test_round_trip_on_noise_free_renders_for_random_projector_sizes(frames, extra, scale, u0, sigma):
    """Generate, render (magnified by ``scale``, blurred), decode: every boundary of the
    code (8 camera pixels or more from the ends of the row) is found once, each within
    0.2 projector pixels of its column (the mid level between two plateaus 2.5 pixels from
    the edge errs by up to 0.18 px where the blur is wide for the stripes: 5.5 camera
    pixels, 1.2 px blur)."""
    codec = StripeBoundaryCodec(frames=frames)
    proj_w = (codec.code.boundaries + 1) * 5 + extra
    cam_w = int(proj_w * scale) + 8
    img, _, truth = _render(codec, proj_w, cam_w, scale, u0, rows=2, sigma=sigma)
    out = _decode(codec, img, proj_w)
    expected = _expected(codec, proj_w, truth[0], 8)
    assert len(expected) >= codec.code.boundaries - 2
    for row in range(2):
        _check_row(out, row, truth[0], expected, 0.2)


# ------------------------------------------------------------------ the sim
def true_boundaries(codec: StripeBoundaryCodec, size: tuple[int, int], gt, margin: int = 3
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(rows, xs) of the camera pixel pairs (x, x + 1) a projector boundary lies between
    (by the sim's true column), on one surface that is fully lit for ``margin`` pixels
    either side: the boundaries the camera can see."""
    width, offset = codec.layout(size)
    ok = (gt.lit_fraction == 1) & gt.pure & np.isfinite(gt.u)
    stripe = np.floor((np.where(ok, gt.u, -1e6) - offset + 0.5) / width)
    w = ok.shape[1]
    good = (stripe[:, 1:] - stripe[:, :-1] == 1) & (stripe[:, :-1] >= 0)
    good &= stripe[:, 1:] <= codec.code.boundaries
    for d in range(-margin, margin + 2):  # pixel x + d lit, on the surface of pixel x
        lo, hi = max(0, -d), min(w, w - d)
        same = np.zeros_like(ok)
        same[:, lo:hi] = ok[:, lo + d:hi + d] & (gt.object_id[:, lo + d:hi + d] == gt.object_id[:, lo:hi])
        good &= same[:, :w - 1]
    return np.nonzero(good)


def boundary_scores(corr, gt, codec, size, body: int | None = None) -> dict:
    """Decoded boundary pixels that are right (within half a projector column of the
    sim's true column there), and the visible boundaries found right (a right pixel at
    most one pixel from the pair), on ``body`` only when given."""
    right = corr.valid & (np.abs(corr.u - gt.u) < 0.5)
    where = np.ones(gt.u.shape, bool) if body is None else gt.object_id == body
    ys, xs = true_boundaries(codec, size, gt)
    keep = where[ys, xs]
    ys, xs = ys[keep], xs[keep]
    found = np.zeros(len(ys), bool)
    for d in (-1, 0, 1, 2):
        found |= right[ys, np.clip(xs + d, 0, gt.u.shape[1] - 1)]
    decoded = int((corr.valid & where).sum())
    return {"decoded": decoded, "right": int((right & where).sum()),
            "visible": len(ys), "found": int(found.sum())}


@pytest.fixture(scope="module")
def scene_scan():
    cfg = load_rig(CONFIGS / "sim-rig-stripe-boundary.yaml")
    cap = capture_sim(cfg, make_codec(cfg.scan.codec))
    return cap, cap.codec.decode(cap.stack, cap.projector_size)


@pytest.mark.slow
def test_the_validation_scene_meets_the_stripe_boundary_targets(scene_scan):
    """Issue 11's static target, 4 frames, true calibration, ray-plane: at least 95 % of
    the boundaries decoded right (measured 99.95 %), and of the boundaries the camera
    sees, nearly all found; plane residual and sphere radii from the boundary points."""
    cap, corr = scene_scan
    gt = cap.truth
    assert len(cap.stack.pattern_names) == 4
    s = boundary_scores(corr, gt, cap.codec, cap.projector_size)
    err = (corr.u - gt.u)[corr.valid]
    good = err[np.abs(err) < 0.5]
    cloud = Triangulator(cap.calibration, "ray-plane", 1.5)(corr)
    names = [b.name for b in cap.world.bodies]
    spheres = [fit_sphere_robust(_segment(cap, cloud, names.index(n))) for n in ("sphere-left", "sphere-right")]
    plane_pts = _segment(cap, cloud, names.index("plane"))
    plane, trimmed = fit_plane(plane_pts), fit_plane(plane_pts, trim_sigma=4.0)
    spacing = float(np.linalg.norm(spheres[0].center - spheres[1].center))
    print(f"{s['decoded']} boundary pixels, {s['right']} right ({s['right'] / s['decoded']:.4%}), "
          f"{s['decoded'] - s['right']} wrong; {s['found']} of {s['visible']} visible found "
          f"({s['found'] / s['visible']:.4%}); u error rms {np.sqrt(np.mean(good**2)):.4f} px; "
          f"{len(cloud)} points, radii {spheres[0].radius:.4f} {spheres[1].radius:.4f} form "
          f"{spheres[0].rms:.4f} {spheres[1].rms:.4f} spacing {spacing:.4f}; plane rms "
          f"{plane.rms:.4f} ({trimmed.rms:.4f} without outliers)")
    assert s["right"] >= 0.995 * s["decoded"] and s["decoded"] > 60_000
    assert s["found"] >= 0.99 * s["visible"]
    assert np.sqrt(np.mean(good**2)) < 0.06
    for sphere in spheres:
        assert abs(sphere.radius - 25.0) < 0.05 and sphere.rms < 0.06
    assert abs(spacing - 180.0) < 0.1
    assert trimmed.rms < 0.1 and plane.rms < 0.4


def _moving_rig(velocity_mm_s, crop=(220, 350, 320, 320)):
    """The shipped stripe boundary rig with the left sphere of the validation scene moving,
    the camera cropped (x, y, width, height) to the window it moves in."""
    data = yaml.safe_load((CONFIGS / "sim-rig-stripe-boundary.yaml").read_text())
    data["scene"] = yaml.safe_load((CONFIGS / "scenes" / "vdi2634.yaml").read_text())
    data["scene"]["objects"][0]["motion"] = {"velocity_mm_s": list(velocity_mm_s)}
    x0, y0, w, h = crop
    lens = data["camera"]["lens"]
    lens.update(size_wh=[w, h], cx=lens["cx"] - x0, cy=lens["cy"] - y0)
    return parse_rig(data, CONFIGS / "sim-rig-stripe-boundary.yaml")


@pytest.mark.slow
def test_a_sphere_moving_at_20_mm_s_decodes_in_real_time_over_30_frames():
    """Issue 11's moving target: the sim devices show the 4 patterns over and over at the
    camera's 60 Hz (16.7 ms exposures back to back) while the left sphere moves 20 mm/s
    across the stripes; the real-time decoder gives a map for every frame from the fourth
    on, and at least 90 % of the sphere's boundary pixels are right against the truth at
    that frame's time (measured 99.4 %), as are 90 % of the boundaries seen on it."""
    cfg = _moving_rig((20.0, 0.0, 0.0))
    codec = make_codec(cfg.scan.codec)
    n = 30
    totals = {"decoded": 0, "right": 0, "visible": 0, "found": 0}
    with build_rig(cfg) as rig:
        size = rig.projector.size_wh
        seq = codec.generate(size)
        run = PatternSequence(seq.images[np.arange(n) % len(seq)], tuple(f"f{i:02d}" for i in range(n)))
        rig.projector.load(run)
        world = rig.backend(SimWorld)
        rt = codec.realtime(size, rig.camera.size_wh[::-1])
        centres, maps = [], 0
        for i in range(n):
            grabbed = rig.camera.grab(rig.projector.show(i, 1.0), 1.0)
            corr = rt.push(i % len(seq), grabbed.image)
            gt = world.ground_truth(grabbed.t_start)
            centres.append(np.nanmean(gt.points[gt.object_id == 0], axis=0))
            if corr is None:
                assert i < 3
                continue
            maps += 1
            s = boundary_scores(corr, gt, codec, size, body=0)
            for k in totals:
                totals[k] += s[k]
    moved = np.linalg.norm(centres[-1] - centres[0])
    right, found = totals["right"] / totals["decoded"], totals["found"] / totals["visible"]
    print(f"{maps} maps, sphere moved {moved:.2f} mm; sphere: {totals['decoded']} boundary pixels, "
          f"{right:.4%} right; {totals['found']} of {totals['visible']} visible found ({found:.4%})")
    assert maps == n - 3 and moved > 8.0  # about 29 frames of 16.7 ms at 20 mm/s
    assert totals["decoded"] > 0.9 * totals["visible"] > 20_000
    assert right >= 0.9 and found >= 0.9


@pytest.mark.slow
def test_capture_and_process_commands_with_the_shipped_rig(tmp_path):
    """``scanner capture --rig configs/sim-rig-stripe-boundary.yaml`` writes a session with
    4 frames a view and scan.ply; ``scanner process`` reprocesses it to the same cloud."""
    out = tmp_path / "scan"
    res = run_cli("capture", "--rig", str(CONFIGS / "sim-rig-stripe-boundary.yaml"), "--out", str(out),
                  "--quiet")
    assert res.returncode == 0, res.stderr[-2000:]
    session = json.loads((out / "session.json").read_text())
    assert session["codec"]["kind"] == "stripe-boundary"
    assert np.load(out / "view-000" / "frames.npy", mmap_mode="r").shape == (4, 1024, 1280, 3)  # RGB
    first = read_ply(out / "scan.ply")
    assert len(first) > 60_000
    # mm, camera frame; the few boundaries taken for another (0.07 %) land elsewhere
    assert np.mean((first.points[:, 2] > 500) & (first.points[:, 2] < 800)) > 0.999
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "scan.ply").unlink()
    res = run_cli("process", str(copy))
    assert res.returncode == 0, res.stderr[-2000:]
    np.testing.assert_array_equal(read_ply(copy / "scan.ply").points, first.points)
    res = run_cli("process", str(copy), "--method", "ray-ray")
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr
    assert "stripe-boundary codec codes projector columns only" in lines[0]
