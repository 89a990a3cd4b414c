"""The (b,s)-BCSL colour stripe boundary codec (issue 11): patterns, the decoder on
synthetic frames with known sub-pixel columns (hypothesis round trips for random
projector sizes), a plane and a coloured plane on a small sim rig (every visible
boundary, the texture against noise-free white and black frames), and the validation
scene end to end (configs/sim-rig-bcsl.yaml) against ground truth."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter1d

from scanner.codecs.base import make_codec
from scanner.codecs.bcsl import BCSLCodec, BCSLConfig, palette
from scanner.config import load_rig, parse_rig
from scanner.errors import ConfigError
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack
from sim.world import SimWorld

from .conftest import CONFIGS, SimCapture, capture_sim

MIX = [[1.0, 0.10, 0.0], [0.08, 1.0, 0.10], [0.0, 0.12, 1.0]]  # crosstalk, as docs/sim.md's


# ------------------------------------------------------------------ patterns
def test_four_patterns_of_complementary_primary_stripes():
    codec = BCSLCodec()
    size = (1280, 800)
    names = codec.pattern_names(size)
    assert names == ("slide0-pos", "slide0-neg", "slide1-pos", "slide1-neg")
    assert codec.reference_index("white", size) is None
    seq = codec.generate(size)
    assert seq.is_rgb and seq.images.shape == (4, 800, 1280, 3)
    assert (seq.images[1::2] == 255 - seq.images[0::2]).all()
    assert (seq.images == seq.images[:, :1]).all()  # vertical stripes
    line = seq.images[:, 0]  # (4, W, 3)
    assert set(map(tuple, line[0].tolist())) == {(255, 0, 0), (0, 255, 0), (0, 0, 255)}
    width, offset = codec.layout(size)
    assert (width, offset) == (34, 11) and codec.code.boundaries == 36
    cols = codec.boundary_columns(size)
    assert cols[0] == 11 + 34 - 0.5 and np.all(np.diff(cols) == 34)
    # every boundary is an edge in both slides (no ghost), and only there
    change = (line[0::2, 1:] != line[0::2, :-1]).any(axis=2)  # (slides, W - 1)
    edges = np.nonzero(change.any(axis=0))[0] + 0.5
    np.testing.assert_array_equal(edges, cols)
    assert change[:, (cols - 0.5).astype(int)].all()
    # stripe codes beside each boundary give its index through the table
    stripe = codec.stripe_of_column(size)
    codes = codec.code.codes()[stripe]
    left, right = codes[(cols - 0.5).astype(int)], codes[(cols + 0.5).astype(int)]
    np.testing.assert_array_equal(codec.code.table[left, right], np.arange(36))


def test_palette_layout_and_config_errors():
    assert palette(3).tolist() == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    assert palette(5).tolist()[3:] == [[1, 1, 1], [1, 1, 0]]
    four = BCSLCodec(colors=4)
    assert four.code.boundaries == 144 and len(four.pattern_names((1280, 800))) == 4
    assert BCSLCodec(stripe_width=20).layout((1280, 800)) == (20, 270)
    with pytest.raises(ConfigError, match="stripe_width: 37 stripes of 40 columns need 1480"):
        BCSLCodec(stripe_width=40).generate((1280, 800))
    with pytest.raises(ConfigError, match="145 stripes.*under 4"):
        BCSLCodec(colors=4).generate((320, 200))
    with pytest.raises(ValueError, match="2 colours"):
        BCSLConfig(colors=2, slides=2)
    with pytest.raises(ValueError, match="ray-plane"):
        BCSLConfig().check_triangulation("ray-ray")
    codec = make_codec({"kind": "bcsl", "slides": 3})
    assert isinstance(codec, BCSLCodec) and codec.code.boundaries == 216
    assert make_codec(codec.params()) == codec


def test_rig_files_refuse_a_grey_camera_or_ray_ray():
    data = yaml.safe_load((CONFIGS / "sim-rig-bcsl.yaml").read_text())
    assert load_rig(CONFIGS / "sim-rig-bcsl.yaml").scan.codec.kind == "bcsl"
    grey = yaml.safe_load(yaml.safe_dump(data))
    grey["camera"]["color"] = False
    with pytest.raises(ConfigError, match="rig.yaml: .*bcsl codec decodes colour frames.*color: true"):
        parse_rig(grey, CONFIGS / "rig.yaml")
    data["scan"]["triangulation"]["method"] = "ray-ray"
    with pytest.raises(ConfigError, match="ray-ray: the bcsl codec codes projector columns only"):
        parse_rig(data, CONFIGS / "rig.yaml")


# ------------------------------------------------------------------ synthetic frames
def _render(codec: BCSLCodec, proj_w: int, cam_w: int, scale: float, u0: float, rows: int = 3,
            tint=(0.9, 0.8, 0.7), gain: float = 180.0, ambient: float = 5.0, sigma: float = 1.0,
            noise: float = 0.0, mix=None, dtype=np.uint8) -> tuple[np.ndarray, np.ndarray]:
    """Frames of a camera whose pixel x sees projector column u0 + x / scale (8x
    supersampled, Gaussian blur of ``sigma`` camera pixels), a surface of colour ``tint``
    lit with ``gain`` grey levels per unit emission over ``ambient``; the projector's
    black is 2 %. Returns the frames and each pixel's true column."""
    seq = codec.generate((proj_w, 4))
    emission = 0.02 + 0.98 * seq.images[:, 0].astype(np.float64) / 255  # (N, Wp, 3)
    if mix is not None:
        emission = emission @ np.asarray(mix, np.float64).T
    ss = 8
    u = u0 + ((np.arange(cam_w * ss) + 0.5) / ss - 0.5) / scale
    light = emission[:, np.clip(np.floor(u + 0.5).astype(int), 0, proj_w - 1)]
    light = light.reshape(len(seq), cam_w, ss, 3).mean(axis=2)
    signal = gaussian_filter1d(gain * light * np.asarray(tint) + ambient, sigma, axis=1, mode="nearest")
    frames = np.repeat(signal[:, None], rows, axis=1)
    frames = frames + noise * np.random.default_rng(5).standard_normal(frames.shape)
    full = 65535 if dtype == np.uint16 else 255
    frames = np.clip(np.rint(frames * (full / 255)), 0, full).astype(dtype)
    return frames, u0 + np.arange(cam_w) / scale


def _decode(codec: BCSLCodec, frames: np.ndarray, proj_w: int, order=None):
    dec = codec.decoder((proj_w, 4), frames.shape[1:3])
    for i in (range(len(frames)) if order is None else order):
        dec.feed(int(i), frames[i])
    return dec.result()


def _expected(codec: BCSLCodec, proj_w: int, truth_u: np.ndarray, margin_px: float) -> np.ndarray:
    """The boundaries a row sees at least ``margin_px`` camera pixels from its ends."""
    cols = codec.boundary_columns((proj_w, 4))
    scale = 1 / (truth_u[1] - truth_u[0])
    return cols[(cols > truth_u[0] + margin_px / scale) & (cols < truth_u[-1] - margin_px / scale)]


def test_every_boundary_at_sub_pixel_columns_with_the_texture():
    codec = BCSLCodec()
    proj_w = 480
    frames, truth = _render(codec, proj_w, 600, 1.21, 3.3, noise=1.5)
    out = _decode(codec, frames, proj_w)
    assert out.v is None and out.subpixel and out.projector_size_wh == (proj_w, 4)
    found = np.sort(out.u[0][out.valid[0]])
    expected = _expected(codec, proj_w, truth, 6)
    assert len(found) == len(expected) == 36  # all of them, on every row
    assert out.valid.sum(axis=1).tolist() == [36, 36, 36]
    err = (out.u - truth[None])[out.valid]
    print(f"noise 1.5 DN: u error rms {np.sqrt(np.mean(err**2)):.4f}, max {np.abs(err).max():.4f} px")
    assert np.sqrt(np.mean(err**2)) < 0.05 and np.abs(err).max() < 0.12
    assert np.isnan(out.u[~out.valid]).all() and (out.confidence[~out.valid] == 0).all()
    assert (out.confidence[out.valid] > 0.8).all()  # |pos - neg| / (pos + neg), ambient 5 of 180
    # texture: r = white - black (180 * 0.98 * tint), u = ambient + the 2 % black
    r_true = 180 * 0.98 * np.array([0.9, 0.8, 0.7])
    rel = (out.texture[:, 10:-10].astype(float) - r_true) / r_true
    assert np.sqrt(np.mean(rel**2)) < 0.02 and abs(rel.mean()) < 0.005
    u_true = 5 + 180 * 0.02 * np.array([0.9, 0.8, 0.7])
    assert np.abs(out.ambient[:, 10:-10].mean(axis=(0, 1)) - u_true).max() < 0.5


def test_colour_mixing_keeps_the_code_and_corrects_the_texture():
    """Crosstalk between the channels: the boundaries decode as before; the texture is
    wrong by the crosstalk unless the codec is told the mixing matrix."""
    plain, told = BCSLCodec(), BCSLCodec(color_mixing=MIX)
    frames, truth = _render(plain, 480, 600, 1.21, 3.3, mix=MIX)
    a, b = _decode(plain, frames, 480), _decode(told, frames, 480)
    assert a.valid.sum() == b.valid.sum() == 3 * 36
    assert np.abs((a.u - truth)[a.valid]).max() < 0.12
    r_true = 180 * 0.98 * np.array([0.9, 0.8, 0.7]) * np.asarray(MIX).sum(axis=1)
    err_plain = np.abs(a.texture[:, 10:-10].mean(axis=(0, 1)) / r_true - 1)
    err_told = np.abs(b.texture[:, 10:-10].mean(axis=(0, 1)) / r_true - 1)
    print(f"texture error: mixing ignored {err_plain.round(3)}, corrected {err_told.round(4)}")
    assert err_plain.max() > 0.08 and err_told.max() < 0.01


def test_frames_in_any_order_and_at_16_bits_decode_alike():
    codec = BCSLCodec()
    frames, _ = _render(codec, 480, 600, 1.21, 3.3, noise=1.0)
    ref = _decode(codec, frames, 480)
    shuffled = _decode(codec, frames, 480, order=[3, 1, 0, 2])
    np.testing.assert_array_equal(shuffled.u, ref.u)
    deep = _decode(codec, frames.astype(np.uint16) * 257, 480)
    np.testing.assert_allclose(deep.u, ref.u, atol=1e-3, equal_nan=True)
    assert deep.texture.dtype == np.uint16 and ref.texture.dtype == np.uint8
    np.testing.assert_allclose(deep.texture / 257.0, ref.texture, atol=0.6)
    batch = codec.decode(CaptureStack(frames, codec.pattern_names((480, 4))), (480, 4))
    np.testing.assert_array_equal(batch.u, ref.u)


def test_decoder_refuses_grey_missing_repeated_and_misshapen_frames():
    codec = BCSLCodec()
    dec = codec.decoder((480, 4), (3, 10))
    frame = np.zeros((3, 10, 3), np.uint8)
    with pytest.raises(ValueError, match="colour frames.*color: true"):
        dec.feed(0, np.zeros((3, 10), np.uint8))
    dec.feed(0, frame)
    with pytest.raises(ValueError, match="fed twice"):
        dec.feed(0, frame)
    with pytest.raises(ValueError, match="expected 10x3"):
        dec.feed(1, np.zeros((10, 3, 3), np.uint8))
    with pytest.raises(ValueError, match="4 patterns"):
        dec.feed(4, frame)
    with pytest.raises(ValueError, match="uint16, the earlier frames are uint8"):
        dec.feed(1, frame.astype(np.uint16))
    with pytest.raises(ValueError, match="missing frames: slide0-neg, slide1-pos, slide1-neg"):
        dec.result()


@settings(max_examples=12, deadline=None)
@given(code=st.sampled_from([(3, 2), (3, 1), (4, 2), (3, 3)]), extra=st.integers(0, 300),
       scale=st.floats(1.05, 2.0), u0=st.floats(-3.0, 3.0), sigma=st.floats(0.4, 1.2))
def test_round_trip_on_noise_free_renders_for_random_projector_sizes(code, extra, scale, u0, sigma):
    """Generate, render (magnified by ``scale``, blurred), decode: every boundary of the
    code (8 camera pixels or more from the ends of the row) is found once, and each one
    found is at its column within 0.15 projector pixels (linear interpolation of the zero
    crossings errs by up to about 0.1 px on the sharpest, narrowest edges drawn here:
    4-column stripes, blur 0.4 px)."""
    b, s = code
    codec = BCSLCodec(colors=b, slides=s)
    proj_w = (codec.code.boundaries + 1) * 4 + extra
    cam_w = int(proj_w * scale) + 8
    frames, truth = _render(codec, proj_w, cam_w, scale, u0, rows=2, sigma=sigma)
    out = _decode(codec, frames, proj_w)
    expected = _expected(codec, proj_w, truth, 8)
    assert len(expected) >= codec.code.boundaries - 2
    for row in range(2):
        xs = np.nonzero(out.valid[row])[0]
        assert np.abs(out.u[row, xs] - truth[xs]).max() < 0.15
        near = np.abs(out.u[row, xs][:, None] - expected[None]) < 0.5
        assert (near.sum(axis=0) == 1).all(), expected[near.sum(axis=0) != 1]


# ------------------------------------------------------------------ small sim rig
PLANE = {"ambient": 0.03, "objects": [{"name": "plane", "kind": "plane", "size_mm": [900.0, 700.0],
         "pose": {"translation_mm": [0.0, 0.0, 650.0], "rotvec_deg": [0.0, 10.0, 0.0]},
         "texture": {"kind": "noise", "low": 0.4, "high": 0.9, "scale_mm": 40, "seed": 7}}]}


def _small_rig(scene: dict, mixing=None, codec_mixing: bool = False, div: int = 4):
    """configs/sim-rig-bcsl.yaml at 1/``div`` of the resolution with another scene."""
    data = yaml.safe_load((CONFIGS / "sim-rig-bcsl.yaml").read_text())
    for lens in (data["camera"]["lens"], data["projector"]["lens"]):
        lens["size_wh"] = [n // div for n in lens["size_wh"]]
        for k in ("fx", "fy"):
            lens[k] /= div
        for k in ("cx", "cy"):
            lens[k] = (lens[k] + 0.5) / div - 0.5
    data["scene"] = scene
    if mixing is not None:
        data["projector"]["color_mixing"] = mixing
        if codec_mixing:
            data["scan"]["codec"]["color_mixing"] = mixing
    return parse_rig(data, CONFIGS / "sim-rig-bcsl.yaml")


def _capture(cfg, reference: bool = False) -> tuple[SimCapture, np.ndarray | None]:
    """A scan's frames and truth; with ``reference``, also white - black rendered without
    sensor noise (what the texture should be) and that black frame."""
    cap = capture_sim(cfg, make_codec(cfg.scan.codec))
    if not reference:
        return cap, None
    quiet = cfg.model_copy(update={"cameras": {cfg.camera_name: cfg.camera.model_copy(
        update={"read_noise_dn": 0.0, "full_well_e": 1e12})}})
    ref = SimWorld(quiet)
    w, h = cfg.projector.lens.size_wh
    levels = []
    for level in (255, 0):
        ref.set_pattern(np.full((h, w, 3), level, np.uint8))
        levels.append(ref.render(np.random.default_rng(0)).astype(np.float64))
    return cap, np.stack(levels)


def _texture_error(cap: SimCapture, corr, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per channel on fully lit pixels: RMS of texture - (white - black) over the RMS of
    white - black, and the mean of that difference over the mean (a bias)."""
    gt = cap.truth
    lit = gt.seen & (gt.lit_fraction == 1) & gt.pure
    true_r = (ref[0] - ref[1])[lit]
    diff = corr.texture.astype(np.float64)[lit] - true_r
    rms = np.sqrt(np.mean(diff**2, axis=0)) / np.sqrt(np.mean(true_r**2, axis=0))
    return rms, diff.mean(axis=0) / true_r.mean(axis=0)


def _check_every_boundary(cap: SimCapture, corr) -> None:
    """On each camera row the projector lights: each boundary whose column the row sees
    (two stripes from the ends of its lit part) is found once, at the right column; and
    every boundary found is right."""
    gt = cap.truth
    lit = gt.seen & (gt.lit_fraction == 1)
    cols = cap.codec.boundary_columns(cap.projector_size)
    width = cap.codec.layout(cap.projector_size)[0]
    rows = np.nonzero(lit.sum(axis=1) > 0.5 * lit.shape[1])[0]  # the projector's view
    assert len(rows) > 0.7 * lit.shape[0]
    missing = total = 0
    for y in rows:
        lo, hi = np.min(gt.u[y][lit[y]]), np.max(gt.u[y][lit[y]])
        want = cols[(cols > lo + 2 * width) & (cols < hi - 2 * width)]
        xs = np.nonzero(corr.valid[y])[0]
        near = np.abs(corr.u[y, xs][:, None] - want[None]) < 0.5
        missing += int((near.sum(axis=0) != 1).sum())
        total += len(want)
    err = (corr.u - gt.u)[corr.valid]
    extra = int((~(np.abs(err) < 0.5)).sum())  # a boundary taken for another, or no boundary
    print(f"{len(rows)} rows: {missing} of {total} boundaries missed, {extra} wrong; u error rms "
          f"{np.sqrt(np.mean(err**2)):.4f}, p99 {np.percentile(np.abs(err), 99):.4f}, max "
          f"{np.abs(err).max():.4f} px")
    assert extra == 0
    # a boundary where the albedo steps by more than max_step is taken for a depth edge:
    # the noise texture does that about once in 5000 boundaries at this resolution
    assert missing <= total // 2000
    assert np.sqrt(np.mean(err**2)) < 0.06 and np.percentile(np.abs(err), 99) < 0.15
    assert np.abs(err).max() < 0.4


@pytest.fixture(scope="module")
def plane_scan():
    cap, ref = _capture(_small_rig(PLANE), reference=True)
    return cap, ref, cap.codec.decode(cap.stack, cap.projector_size)


def test_on_a_plane_every_visible_boundary_is_decoded_and_correct(plane_scan):
    cap, ref, corr = plane_scan
    _check_every_boundary(cap, corr)
    rms, bias = _texture_error(cap, corr, ref)
    print(f"grey plane texture: rms {rms.round(4)}, bias {bias.round(4)} of white - black")
    assert rms.max() <= 0.05 and np.abs(bias).max() <= 0.01


def test_on_a_coloured_plane_under_crosstalk_the_boundaries_and_texture_hold():
    """Coloured albedo (blue to yellow), a warm ambient light and the projector's colour
    crosstalk, told to the codec: every boundary, and the texture within 5 % RMS."""
    scene = yaml.safe_load(yaml.safe_dump(PLANE))
    scene["ambient_color"] = [1.0, 0.9, 0.7]
    scene["objects"][0]["texture"]["colors"] = [[0.3, 0.5, 0.9], [0.9, 0.8, 0.3]]
    cap, ref = _capture(_small_rig(scene, MIX, codec_mixing=True), reference=True)
    corr = cap.codec.decode(cap.stack, cap.projector_size)
    _check_every_boundary(cap, corr)
    rms, bias = _texture_error(cap, corr, ref)
    print(f"coloured plane texture: rms {rms.round(4)}, bias {bias.round(4)} of white - black")
    assert rms.max() <= 0.05 and np.abs(bias).max() <= 0.01
    # the texture has the albedo's colours: R / B from about 1/3 (blue) to 3 (yellow)
    lit = cap.truth.seen & (cap.truth.lit_fraction == 1)
    rb = corr.texture[..., 0][lit].astype(float) / np.maximum(corr.texture[..., 2][lit], 1)
    true_rb = (ref[0] - ref[1])[..., 0][lit] / (ref[0] - ref[1])[..., 2][lit]
    print(f"R / B: median error {np.median(np.abs(rb / true_rb - 1)):.4f}, correlation "
          f"{np.corrcoef(rb, true_rb)[0, 1]:.4f}, range {np.percentile(true_rb, [1, 99]).round(2)}")
    assert np.percentile(true_rb, 1) < 0.6 and np.percentile(true_rb, 99) > 1.8
    assert np.median(np.abs(rb / true_rb - 1)) < 0.05 and np.corrcoef(rb, true_rb)[0, 1] > 0.95


# ------------------------------------------------------------------ the validation scene
@pytest.fixture(scope="module")
def scene_scan():
    cap, ref = _capture(load_rig(CONFIGS / "sim-rig-bcsl.yaml"), reference=True)
    return cap, ref, cap.codec.decode(cap.stack, cap.projector_size)


@pytest.mark.slow
def test_the_validation_scene_meets_the_bcsl_targets(scene_scan):
    """Issue 11's targets in 4 frames, true calibration, ray-plane: no boundary decoded
    wrong, plane residual <= 0.15 mm RMS, sphere radii within 0.05 mm; the texture
    within 5 % RMS of white - black on lit pixels."""
    from .test_sim_accuracy import check_3d

    cap, ref, corr = scene_scan
    gt = cap.truth
    assert len(cap.stack.pattern_names) == 4
    err = (corr.u - gt.u)[corr.valid]
    wrong = int((np.abs(err) > 1).sum())
    good = err[np.abs(err) <= 1]
    cloud = Triangulator(cap.calibration, "ray-plane", 1.5)(corr)
    spheres, spacing, plane, angle, rms = check_3d(
        cap, cloud, radius_tol=0.05, spacing_tol=0.1, plane_rms=0.15, normal_deg=0.05,
        surface_rms_frac=0.1 / 600)
    tex_rms, tex_bias = _texture_error(cap, corr, ref)
    print(f"{len(cloud)} points, {wrong} wrong; u error rms {np.sqrt(np.mean(good**2)):.4f} px; "
          f"radii {spheres[0].radius:.4f} {spheres[1].radius:.4f} form {spheres[0].rms:.4f} "
          f"{spheres[1].rms:.4f} spacing {spacing:.4f} plane rms {plane.rms:.4f} normal "
          f"{angle:.4f} deg surface rms {rms:.4f}; texture rms {tex_rms.round(4)} bias "
          f"{tex_bias.round(4)}")
    assert wrong == 0
    assert len(cloud) > 15_000
    assert np.sqrt(np.mean(good**2)) < 0.05
    assert tex_rms.max() <= 0.05 and np.abs(tex_bias).max() <= 0.01
    colors = cloud.colors.astype(float)
    assert np.abs(colors[:, 0] - colors[:, 2]).mean() < 5  # grey bodies: grey points


@pytest.mark.slow
def test_capture_command_scans_with_the_colour_code(tmp_path):
    """``scanner capture`` with the shipped BCSL settings (at a quarter of the resolution,
    the validation scene's bodies, the left sphere orange): a session whose codec is
    bcsl, 4 frames per view, and a point cloud in the bodies' colours."""
    import json
    import subprocess
    import sys

    data = yaml.safe_load((CONFIGS / "sim-rig-bcsl.yaml").read_text())
    for lens in (data["camera"]["lens"], data["projector"]["lens"]):
        lens["size_wh"] = [n // 4 for n in lens["size_wh"]]
        for k in ("fx", "fy", "cx", "cy"):
            lens[k] = lens[k] / 4 if k in ("fx", "fy") else (lens[k] + 0.5) / 4 - 0.5
    data["scene"] = COLOURED_BODIES
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    res = subprocess.run([sys.executable, "-m", "scanner", "capture", "--rig", str(path), "--out",
                          str(tmp_path / "scan"), "--quiet"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    session = json.loads((tmp_path / "scan" / "session.json").read_text())
    assert session["rig"]["scan"]["codec"]["kind"] == "bcsl"
    assert np.load(tmp_path / "scan" / "view-000" / "frames.npy", mmap_mode="r").shape[0] == 4
    from scanner.ply import read_ply

    cloud = read_ply(tmp_path / "scan" / "scan.ply")
    assert len(cloud) > 3000 and cloud.colors is not None
    # the orange sphere's points are orange (red well above blue), the grey plane's grey
    orange = (cloud.points[:, 0] < -40) & (cloud.points[:, 2] < 640)
    grey = cloud.points[:, 2] > 660
    assert orange.sum() > 50 and grey.sum() > 2000
    assert np.median(np.abs(cloud.colors[grey, 0].astype(int) - cloud.colors[grey, 2])) <= 3
    assert np.median(cloud.colors[orange, 0].astype(int) - cloud.colors[orange, 2]) > 30


COLOURED_BODIES = {"ambient": 0.03, "objects": [
    {"name": "sphere-left", "kind": "sphere", "radius_mm": 25.0, "albedo": 0.8, "color": [0.9, 0.5, 0.3],
     "pose": {"translation_mm": [-90.0, 0.0, 600.0]}},
    {"name": "sphere-right", "kind": "sphere", "radius_mm": 25.0, "albedo": 0.8,
     "pose": {"translation_mm": [90.0, 0.0, 600.0]}},
    {"name": "plane", "kind": "plane", "size_mm": [500.0, 400.0],
     "pose": {"translation_mm": [0.0, 0.0, 700.0], "rotvec_deg": [0.0, 20.0, 0.0]}}]}
