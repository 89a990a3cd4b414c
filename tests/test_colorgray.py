"""The colour Gray code codec (issue 11, the lecture's taxonomy): three bits a frame in
the primaries with inverse frames; patterns, noise-free round trips under strong
crosstalk (unmixed, and what happens when it is not), frame by frame against batch and
the one-pass decode, a quarter-size sim rig against plain Gray code on the same scene,
and the validation scene end to end (configs/sim-rig-colorgray.yaml)."""

from __future__ import annotations


import numpy as np
import pytest
import yaml

from scanner.codecs.base import make_codec
from scanner.codecs.colorgray import ColorGrayCodec, ColorGrayConfig
from scanner.codecs.graycode import GrayCodeCodec
from scanner.config import load_rig, parse_rig
from scanner.errors import ConfigError
from scanner.triangulation import Triangulator

from .conftest import CONFIGS, capture_sim
from .test_rainbow import COLOURED, small_rig

STRONG = [[1.0, 0.6, 0.5], [0.5, 1.0, 0.6], [0.6, 0.5, 1.0]]  # a channel's sign can flip


def test_eighteen_patterns_carry_plain_gray_codes_bits():
    codec = ColorGrayCodec()
    size = (1280, 800)
    names = codec.pattern_names(size)
    assert len(names) == 18 and names[:4] == ("white", "black", "col-rgb00", "col-rgb00-inv")
    assert names[-2:] == ("row-rgb03", "row-rgb03-inv")
    assert len(ColorGrayCodec(rows=False).pattern_names(size)) == 10
    seq = codec.generate(size)
    assert seq.is_rgb and seq.images.shape == (18, 800, 1280, 3)
    assert (seq.images[3::2] == 255 - seq.images[2::2]).all()  # every primary inverted
    grey = GrayCodeCodec().generate(size).images
    for i, slots in enumerate(codec.slots(size)):  # each primary is one grey bit pattern
        for c, k in enumerate(slots):
            if k >= 0:
                np.testing.assert_array_equal(seq.images[2 + 2 * i, :, :, c], grey[k])
                np.testing.assert_array_equal(seq.images[3 + 2 * i, :, :, c], grey[k + 1])
    used = sorted(int(k) for k in codec.slots(size).ravel() if k >= 0)
    assert used == list(range(2, 44, 2))  # 11 column and 10 row bits, each once


def test_config_and_rig_checks():
    with pytest.raises(ValueError, match="rows: true"):
        ColorGrayConfig(rows=False).check_triangulation("ray-ray")
    with pytest.raises(ValueError, match="too alike"):
        ColorGrayConfig(color_mixing=((1, 1, 0), (1, 1, 0), (0, 0, 1)))
    codec = make_codec({"kind": "colorgray", "edges": True})
    assert isinstance(codec, ColorGrayCodec) and make_codec(codec.params()) == codec
    assert codec.grey == GrayCodeCodec(edges=True)
    assert load_rig(CONFIGS / "sim-rig-colorgray.yaml").scan.codec.kind == "colorgray"
    data = yaml.safe_load((CONFIGS / "sim-rig-colorgray.yaml").read_text())
    data["camera"]["color"] = False
    with pytest.raises(ConfigError, match="rig.yaml: .*colorgray codec decodes colour frames"):
        parse_rig(data, CONFIGS / "rig.yaml")


def _render(codec: ColorGrayCodec, size, mix, dtype=np.uint8) -> np.ndarray:
    """Frames of a camera that sees the projector pixel for pixel (no blur, no noise), a
    random colour per pixel, coloured ambient light, the projector's black 2 %, through
    the mixing matrix ``mix``."""
    rng = np.random.default_rng(1)
    w, h = size
    seq = codec.generate(size)
    light = (0.02 + 0.98 * seq.images.astype(np.float64) / 255) @ np.asarray(mix, np.float64).T
    albedo = rng.uniform(0.55, 1.0, (h, w, 3))  # neighbours within 2x (the shadow rule)
    signal = 150 * albedo * light + rng.uniform(2, 8, 3) * albedo
    full = 65535 if dtype == np.uint16 else 255
    return np.clip(np.rint(signal * (full / 255)), 0, full).astype(dtype)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_unmixing_recovers_every_code_under_strong_crosstalk(dtype):
    """With 50-60 % crosstalk some channels' positive - negative has the wrong sign; told
    the matrix, every pixel's column and row is exact; not told, many are wrong."""
    size = (96, 40)
    told = ColorGrayCodec(color_mixing=STRONG)
    frames = _render(told, size, STRONG, dtype)
    from scanner.types import CaptureStack

    stack = CaptureStack(frames, told.pattern_names(size))
    corr = told.decode(stack, size)
    u, v = np.meshgrid(np.arange(size[0]), np.arange(size[1]))
    assert corr.valid.all()
    np.testing.assert_array_equal(corr.u, u)
    np.testing.assert_array_equal(corr.v, v)
    assert corr.texture.shape == (40, 96, 3) and corr.texture.dtype == dtype
    naive = ColorGrayCodec().decode(stack, size)
    wrong = naive.valid & ((naive.u != u) | (naive.v != v))
    print(f"crosstalk not told: {naive.valid.mean():.3f} valid, {wrong.mean():.3f} wrong")
    assert wrong.mean() + (1 - naive.valid.mean()) > 0.3


def test_a_channel_without_light_leaves_the_pixel_out():
    """A surface that reflects no blue: its pixels' blue bits are unknown, so none is valid."""
    size = (48, 24)
    codec = ColorGrayCodec()
    frames = _render(codec, size, np.eye(3))
    frames[:, :, :24, 2] = frames[:, :, :24, 2] // 40  # white - black under min_contrast
    from scanner.types import CaptureStack

    corr = codec.decode(CaptureStack(frames, codec.pattern_names(size)), size)
    assert not corr.valid[:, :24].any() and corr.valid[:, 24:].all()


# ------------------------------------------------------------------ the sim rig
@pytest.fixture(scope="module")
def quarter():
    """The validation scene at a quarter of the resolution, colour Gray code and plain Gray
    code (the same devices, a grey camera) on it."""
    cfg = small_rig("sim-rig-colorgray")
    colour = capture_sim(cfg, make_codec(cfg.scan.codec))
    grey_cfg = small_rig("sim-rig")
    grey = capture_sim(grey_cfg, make_codec(grey_cfg.scan.codec))
    return colour, grey


def _exact(cap, corr) -> tuple[float, float]:
    """(share of fully lit pixels decoded, share of those with the exact column and row)."""
    gt = cap.truth
    lit = gt.seen & (gt.lit_fraction == 1)
    ok = corr.valid & lit
    exact = (np.round(corr.u) == np.round(gt.u)) & (np.round(corr.v) == np.round(gt.v))
    return float(ok.sum() / lit.sum()), float(exact[ok].mean())


def test_quarter_size_scene_decodes_like_plain_gray_code(quarter):
    colour, grey = quarter
    c_map = colour.codec.decode(colour.stack, colour.projector_size)
    g_map = grey.codec.decode(grey.stack, grey.projector_size)
    c_share, c_exact = _exact(colour, c_map)
    g_share, g_exact = _exact(grey, g_map)
    shadow = colour.truth.lit_fraction == 0
    print(f"quarter size: colour Gray code {len(colour.stack.pattern_names)} frames, {c_share:.4f} "
          f"decoded, {c_exact:.4f} exact; Gray code {len(grey.stack.pattern_names)} frames, "
          f"{g_share:.4f}, {g_exact:.4f}")
    assert len(colour.stack.pattern_names) == 14 and len(grey.stack.pattern_names) == 36
    assert c_share > g_share - 0.005 and c_exact > g_exact - 0.01
    assert (c_map.valid & shadow).sum() <= 0.001 * shadow.sum()


def test_frame_by_frame_and_one_pass_match_batch(quarter):
    colour, _ = quarter
    codec, stack, size = colour.codec, colour.stack, colour.projector_size
    batch = codec.decode(stack, size)
    dec = codec.decoder(size, stack.shape)
    order = list(range(len(stack.pattern_names)))[::-1]  # any order: references last
    for i in order:
        dec.feed(i, stack.frames[i])
    live = dec.result()
    np.testing.assert_array_equal(live.valid, batch.valid)
    np.testing.assert_array_equal(live.u, batch.u)
    np.testing.assert_array_equal(live.v, batch.v)
    assert live.texture is stack.frames[0] or (live.texture == stack.frames[0]).all()
    tri = Triangulator(colour.calibration, "ray-ray", 6.0)
    fused = codec.decode_points(stack, size, tri)
    two = tri(batch)
    np.testing.assert_array_equal(fused.cloud.pixels, two.pixels)
    np.testing.assert_allclose(fused.cloud.points, two.points, atol=1e-4)
    np.testing.assert_array_equal(fused.cloud.colors, two.colors)
    assert codec.decode_points(stack, size, tri) is not None
    assert ColorGrayCodec(edges=True).decode_points(stack, size, tri) is None


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["grey", "coloured", "edges"])
def test_validation_scene_close_to_gray_code(scene):
    """configs/sim-rig-colorgray.yaml (18 frames, ray-ray, true calibration) on the
    validation scene and on coloured bodies: exact columns and rows on 94.3 % of the
    decoded pixels (plain Gray code 94.6 %; coloured 91 %), plane residual 0.39-0.40 mm
    (Gray code 0.389), radii within 0.02 mm. With ``edges: true`` (the unmixed bits'
    zero crossings) as Gray code with edges: codes 0.04 px RMS, plane 0.049 mm (0.048),
    radii +0.027 mm (+0.025 / +0.027)."""
    from .test_rainbow import _scene_figures

    data = yaml.safe_load((CONFIGS / "sim-rig-colorgray.yaml").read_text())
    if scene == "coloured":
        data["scene"] = COLOURED
    if scene == "edges":
        data["scan"]["codec"]["edges"] = True
    cfg = parse_rig(data, CONFIGS / "sim-rig-colorgray.yaml")
    cap = capture_sim(cfg, make_codec(cfg.scan.codec))
    corr = cap.codec.decode(cap.stack, cap.projector_size)
    share, exact = _exact(cap, corr)
    cloud = Triangulator(cap.calibration, "ray-ray", 1.5)(corr)
    spheres, plane = _scene_figures(cap, corr, cloud)
    print(f"{scene}: {len(cloud)} points, {share:.4f} of lit decoded, {exact:.4f} exact; radii "
          f"{spheres[0].radius:.4f} {spheres[1].radius:.4f}, plane rms {plane.rms:.4f} mm")
    assert share > 0.997
    if scene == "edges":
        gt = cap.truth
        ok = corr.valid & gt.seen & (gt.lit_fraction == 1)
        err = np.concatenate([(corr.u - gt.u)[ok], (corr.v - gt.v)[ok]])
        rms = float(np.sqrt(np.mean(err[np.abs(err) < 1] ** 2)))
        print(f"edges: codes {rms:.4f} px RMS")
        assert rms < 0.05 and plane.rms < 0.06
        assert all(abs(s.radius - 25) < 0.04 for s in spheres)
        return
    # coloured: 91 % (the darker channels' noise blurs more stripe edges)
    assert exact > (0.935 if scene == "grey" else 0.9)
    assert plane.rms < 0.42 and all(abs(s.radius - 25) < 0.03 for s in spheres)


@pytest.mark.slow
@pytest.mark.parametrize("rig,frames", [("sim-rig-colorgray", 14), ("sim-rig-rainbow", 3)])
def test_capture_command_scans_with_the_colour_codes(tmp_path, rig, frames):
    """``scanner capture`` with each shipped rig at a quarter of the resolution: a session
    whose codec is that rig's, its frames per view, and a cloud on the true surfaces."""
    import json
    import subprocess
    import sys

    from scanner.ply import read_ply
    from sim.world import SimWorld

    cfg = small_rig(rig)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    res = subprocess.run([sys.executable, "-m", "scanner", "capture", "--rig", str(path), "--out",
                          str(tmp_path / "scan"), "--quiet"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    session = json.loads((tmp_path / "scan" / "session.json").read_text())
    assert session["rig"]["scan"]["codec"]["kind"] == cfg.scan.codec.kind
    assert np.load(tmp_path / "scan" / "view-000" / "frames.npy", mmap_mode="r").shape[0] == frames
    cloud = read_ply(tmp_path / "scan" / "scan.ply")
    dist = SimWorld(cfg).distance_to_surface(cloud.points)
    rms = float(np.sqrt(np.mean(dist**2)))
    print(f"{rig} capture: {len(cloud)} points, {rms:.3f} mm RMS to the true surface")
    assert len(cloud) > 50_000 and rms < (2.0 if rig == "sim-rig-colorgray" else 4.5)  # 1.55, 3.37
