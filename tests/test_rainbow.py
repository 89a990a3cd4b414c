"""The rainbow codec (issue 11, the lecture's taxonomy): the hue-ramp pattern and its
table, round trips on synthetic frames (coloured albedo, ambient light, crosstalk,
gamma), a quarter-size sim rig, and the validation scene end to end
(configs/sim-rig-rainbow.yaml) against ground truth, grey and with coloured albedo."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from scanner.codecs.base import make_codec
from scanner.codecs.rainbow import RainbowCodec, RainbowConfig, hues
from scanner.config import load_rig, parse_rig
from scanner.errors import ConfigError
from scanner.triangulation import Triangulator

from .conftest import CONFIGS, capture_sim

MIX = [[1.0, 0.06, 0.0], [0.05, 1.0, 0.07], [0.0, 0.08, 1.0]]  # the shipped rig's crosstalk
COLOURED = {"ambient": 0.03, "ambient_color": [1.0, 0.9, 0.7], "objects": [
    {"name": "sphere-left", "kind": "sphere", "radius_mm": 25.0, "albedo": 0.8, "color": [0.9, 0.5, 0.3],
     "pose": {"translation_mm": [-90.0, 0.0, 600.0]}},
    {"name": "sphere-right", "kind": "sphere", "radius_mm": 25.0, "albedo": 0.8, "color": [0.3, 0.8, 0.9],
     "pose": {"translation_mm": [90.0, 0.0, 600.0]}},
    {"name": "plane", "kind": "plane", "size_mm": [500.0, 400.0],
     "pose": {"translation_mm": [0.0, 0.0, 700.0], "rotvec_deg": [0.0, 20.0, 0.0]},
     "texture": {"kind": "noise", "low": 0.4, "high": 0.9, "scale_mm": 40, "seed": 7,
                 "colors": [[0.3, 0.5, 0.9], [0.9, 0.8, 0.3]]}}]}


def small_rig(name: str, div: int = 4, scene: dict | None = None, codec: dict | None = None):
    """A shipped rig at 1/``div`` of the resolution (same fields of view), optionally with
    another scene and codec settings."""
    data = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
    for lens in (data["camera"]["lens"], data["projector"]["lens"]):
        lens["size_wh"] = [n // div for n in lens["size_wh"]]
        for k in ("fx", "fy"):
            lens[k] /= div
        for k in ("cx", "cy"):
            lens[k] = (lens[k] + 0.5) / div - 0.5
    if scene is not None:
        data["scene"] = scene
    data["scan"]["codec"].update(codec or {})
    return parse_rig(data, CONFIGS / f"{name}.yaml")


# ------------------------------------------------------------------ patterns
def test_three_patterns_a_saturated_hue_ramp_and_its_table():
    codec = RainbowCodec()
    size = (1280, 800)
    assert codec.pattern_names(size) == ("white", "black", "rainbow")
    assert codec.reference_index("white", size) == 0 and codec.reference_index("black", size) == 1
    seq = codec.generate(size)
    assert seq.is_rgb and seq.images.shape == (3, 800, 1280, 3)
    assert (seq.images[0] == 255).all() and (seq.images[1] == 0).all()
    ramp = seq.images[2]
    assert (ramp == ramp[:1]).all()  # vertical: columns only
    line = ramp[0].astype(int)
    assert (line.max(axis=1) == 255).all() and (line.min(axis=1) == 0).all()  # saturated
    lin = (line / 255.0) ** 2.2
    h = hues(lin)
    assert h[0] < 0.01 and 4.99 < h[-1] <= 5.0 and (np.diff(h) >= 0).all()  # red to magenta
    table_h, table_x = codec.table(1280)
    assert (np.diff(table_h) > 0).all() and (np.diff(table_x) > 0).all()
    # 918 distinct hues over 1280 columns: gamma-compensated 8-bit levels are coarse near
    # full level (a step of 0.9 % of the light there)
    assert len(table_h) == 918
    # gamma pre-compensation: the light is linear in the column within a sector
    x = np.arange(40, 200)
    np.testing.assert_allclose(lin[x, 1], 5 * (x + 0.5) / 1280, atol=0.006)


def test_config_errors_and_rig_refusals():
    with pytest.raises(ValueError, match="ray-plane"):
        RainbowConfig().check_triangulation("ray-ray")
    assert RainbowConfig().rows is False  # what the wizard's projector step asks
    with pytest.raises(ValueError, match="too alike"):
        RainbowConfig(color_mixing=((1, 1, 0), (1, 1, 0), (0, 0, 1)))
    codec = make_codec({"kind": "rainbow", "gamma": 1.0})
    assert isinstance(codec, RainbowCodec) and make_codec(codec.params()) == codec
    assert load_rig(CONFIGS / "sim-rig-rainbow.yaml").scan.codec.kind == "rainbow"
    data = yaml.safe_load((CONFIGS / "sim-rig-rainbow.yaml").read_text())
    grey = yaml.safe_load(yaml.safe_dump(data))
    grey["camera"]["color"] = False
    with pytest.raises(ConfigError, match="rig.yaml: .*rainbow codec decodes colour frames"):
        parse_rig(grey, CONFIGS / "rig.yaml")
    data["scan"]["triangulation"]["method"] = "ray-ray"
    with pytest.raises(ConfigError, match="ray-ray: the rainbow codec codes projector columns only"):
        parse_rig(data, CONFIGS / "rig.yaml")


# ------------------------------------------------------------------ synthetic frames
def _render(codec: RainbowCodec, proj_w: int, mix, gamma: float, dtype, rows: int = 4):
    """Frames of a camera whose pixel x sees projector column x (no blur), through
    ``mix`` and a projector of response ``gamma`` (black 2 %), on a random colour per
    pixel with coloured ambient light: I = u + r M lut(levels)."""
    rng = np.random.default_rng(3)
    seq = codec.generate((proj_w, rows))
    lut = 0.02 + 0.98 * (seq.images.astype(np.float64) / 255) ** gamma  # (3, rows, W, 3)
    light = lut @ np.asarray(mix, np.float64).T
    albedo = rng.uniform(0.25, 1.0, (rows, proj_w, 3))
    ambient = rng.uniform(2, 8, 3)
    signal = 200 * albedo * light + ambient * albedo
    full = 65535 if dtype == np.uint16 else 255
    return np.clip(np.rint(signal * (full / 255)), 0, full).astype(dtype)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_round_trip_cancels_albedo_ambient_crosstalk_and_gamma(dtype):
    """Every pixel decodes to its column: to the 8-bit pattern's own resolution (the mean
    column of a run of equal levels) from 16-bit frames, and within about 1.4 columns RMS
    from 8-bit ones (their levels quantise the ratios: white - black is 50 to 200 levels
    here); crosstalk not told costs many columns."""
    proj_w = 1280
    # per-pixel random albedo: neither smoothing, nor depth-edge or shadow-spill tests
    codec = RainbowCodec(color_mixing=MIX, smooth_px=0, edge_px=0, shadow_threshold_rel=0)
    frames = _render(codec, proj_w, MIX, 2.2, dtype)
    dec = codec.decoder((proj_w, 4), frames.shape[1:3])
    for i in (2, 0, 1):  # any order
        dec.feed(i, frames[i])
    corr = dec.result()
    assert corr.valid.all() and corr.v is None and corr.subpixel
    err = corr.u - np.arange(proj_w)[None]
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"{np.dtype(dtype).name}: column error rms {rms:.3f}, max {np.abs(err).max():.3f}")
    if dtype == np.uint16:  # the column a run of equal levels decodes to: its mean column
        table_h, table_x = codec.table(proj_w)
        own = table_x[np.searchsorted(table_h, hues((codec.ramp_levels(proj_w) / 255.0) ** 2.2))]
        assert np.abs(corr.u - own[None]).max() < 0.05
        assert rms < 0.45 and np.abs(err).max() < 1.5  # measured 0.39
    else:
        assert rms < 1.6 and np.abs(err).max() < 8  # measured 1.42, 6.6
    wrong = RainbowCodec(smooth_px=0, edge_px=0, shadow_threshold_rel=0).decoder((proj_w, 4), frames.shape[1:3])
    for i in range(3):
        wrong.feed(i, frames[i])
    bad = wrong.result()
    assert np.sqrt(np.nanmean((bad.u - np.arange(proj_w)[None]) ** 2)) > 5 * max(rms, 0.5)


def test_decoder_refuses_grey_and_mismatched_frames():
    codec = RainbowCodec()
    dec = codec.decoder((64, 8), (8, 16))
    with pytest.raises(ValueError, match="colour frames"):
        dec.feed(0, np.zeros((8, 16), np.uint8))
    dec.feed(0, np.zeros((8, 16, 3), np.uint8))
    with pytest.raises(ValueError, match="fed twice"):
        dec.feed(0, np.zeros((8, 16, 3), np.uint8))
    with pytest.raises(ValueError, match="uint16, the earlier frames are uint8"):
        dec.feed(1, np.zeros((8, 16, 3), np.uint16))
    with pytest.raises(ValueError, match="missing frames: black, rainbow"):
        dec.result()


# ------------------------------------------------------------------ the sim rig
def _errors(cap, corr) -> tuple[float, float, np.ndarray]:
    gt = cap.truth
    lit = gt.seen & (gt.lit_fraction == 1)
    ok = corr.valid & lit
    err = (corr.u - gt.u)[ok]
    return float(ok.sum() / lit.sum()), float(np.sqrt(np.mean(err**2))), err


def test_quarter_size_validation_scene_columns():
    """The validation scene at a quarter of the resolution (320 projector columns: a hue
    step is a quarter of a column): 98 % of lit pixels decoded, columns about 0.6 px RMS,
    and shadowed pixels stay out."""
    cap = capture_sim(small_rig("sim-rig-rainbow"), make_codec(small_rig("sim-rig-rainbow").scan.codec))
    corr = cap.codec.decode(cap.stack, cap.projector_size)
    share, rms, err = _errors(cap, corr)
    shadow = cap.truth.lit_fraction == 0
    print(f"quarter size: {share:.4f} of lit pixels decoded, columns {rms:.3f} px RMS, p99 "
          f"{np.percentile(np.abs(err), 99):.3f}; {int((corr.valid & shadow).sum())} shadowed valid")
    assert share > 0.98 and rms < 0.7 and np.percentile(np.abs(err), 99) < 3  # 0.59, 2.46
    assert (corr.valid & shadow).sum() <= 0.001 * shadow.sum()


def _scene_figures(cap, corr, cloud):
    from .test_sim_accuracy import _segment
    from scanner.fitting import fit_plane, fit_sphere

    names = [b.name for b in cap.world.bodies]
    spheres = [fit_sphere(_segment(cap, cloud, names.index(n)), trim_sigma=4.0)
               for n in ("sphere-left", "sphere-right")]
    plane = fit_plane(_segment(cap, cloud, names.index("plane")))
    return spheres, plane


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["grey", "coloured"])
def test_validation_scene_figures(scene):
    """configs/sim-rig-rainbow.yaml on the validation scene (ray-plane, true calibration),
    and on the same bodies in colour (orange and cyan spheres, a blue-to-yellow plane, warm
    ambient light). One frame's hue is noisy: columns about 1 px RMS, a plane residual of
    about 2 mm (Gray code: 0.39) and radii about 1 mm short; in colour the darker channels
    raise the noise (about 1.8 px, 3.2 mm), but the white frame keeps the albedo out."""
    cfg = load_rig(CONFIGS / "sim-rig-rainbow.yaml")
    if scene == "coloured":
        cfg = cfg.model_copy(update={"scene": parse_rig({**yaml.safe_load(
            (CONFIGS / "sim-rig-rainbow.yaml").read_text()), "scene": COLOURED},
            CONFIGS / "sim-rig-rainbow.yaml").scene})
    cap = capture_sim(cfg, make_codec(cfg.scan.codec))
    corr = cap.codec.decode(cap.stack, cap.projector_size)
    share, rms, err = _errors(cap, corr)
    cloud = Triangulator(cap.calibration, "ray-plane", 1.5)(corr)
    spheres, plane = _scene_figures(cap, corr, cloud)
    print(f"{scene}: {len(cloud)} points, {share:.4f} of lit decoded, columns {rms:.3f} px RMS; "
          f"radii {spheres[0].radius:.3f} {spheres[1].radius:.3f}, form {spheres[0].rms:.3f} "
          f"{spheres[1].rms:.3f}, plane rms {plane.rms:.3f} mm")
    assert share > 0.98
    if scene == "grey":
        assert rms < 1.3 and plane.rms < 2.3
        assert all(abs(s.radius - 25) < 1.5 for s in spheres)
    else:
        assert rms < 2.2 and plane.rms < 4.0
        assert all(abs(s.radius - 25) < 2.0 for s in spheres)
