"""The line-sweep codec (issue 10): patterns, the decoder on synthetic frames with known
sub-pixel columns, and end to end on the sim rig against ground truth (coarse-to-fine
at full size, the plain full sweep on a small rig)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from scanner.codecs.base import make_codec
from scanner.codecs.linesweep import LineSweepCodec, LineSweepConfig
from scanner.config import load_rig, parse_rig
from scanner.errors import ConfigError
from scanner.triangulation import Triangulator

from .conftest import CONFIGS, SimCapture, capture_sim
from .test_sim_accuracy import check_3d

PROJ = (160, 100)  # small synthetic projector


# ------------------------------------------------------------------ patterns
def test_pattern_counts_names_and_reference_frames():
    c2f = LineSweepCodec()
    names = c2f.pattern_names((1280, 800))
    assert len(names) == 28  # white, black, 9 half-band bit pairs, 8 shifted lines
    assert names[:2] == ("white", "black") and names[2] == "col-band-bit00"
    assert names[-8:] == tuple(f"col-shift{j:02d}" for j in range(8))
    assert c2f.reference_index("white", (1280, 800)) == 0
    assert c2f.reference_index("black", (1280, 800)) == 1
    assert len(LineSweepCodec(rows=True).pattern_names((1280, 800))) == 2 + 18 + 16 + 16
    assert len(LineSweepCodec(band_width=16).pattern_names((1280, 800))) == 2 + 16 + 16
    full = LineSweepCodec(mode="full")
    assert len(full.pattern_names((1280, 800))) == 1282
    assert len(LineSweepCodec(mode="full", rows=True).pattern_names(PROJ)) == 2 + 160 + 100


@pytest.mark.parametrize("params", [{}, {"mode": "full"}, {"rows": True}, {"band_width": 6}])
def test_each_column_is_lit_by_exactly_one_line_frame(params):
    codec = LineSweepCodec(**params)
    seq = codec.generate(PROJ)
    assert seq.images.shape == (len(codec.pattern_names(PROJ)), PROJ[1], PROJ[0])
    assert (seq.images[0] == 255).all() and (seq.images[1] == 0).all()
    cols = [i for i, n in enumerate(seq.names) if n.startswith("col-line") or n.startswith("col-shift")]
    lit = seq.images[cols] == 255
    assert (lit.all(axis=1) | ~lit.any(axis=1)).all()  # whole columns
    assert (lit[:, 0].sum(axis=0) == 1).all()  # each column in one frame
    if codec.config.mode == "coarse-to-fine":
        b = codec.config.band_width
        assert (lit[:, 0].sum(axis=1) == -(-(PROJ[0] - np.arange(b)) // b)).all()


@pytest.mark.parametrize("params", [{}, {"mode": "full"}, {"band_width": 12}, {"rows": True}])
def test_patterns_seen_by_an_identical_camera_decode_exactly(params):
    """A camera that sees the projector's own pixels: every column (band edges and the
    projector's edges included) decodes to itself, with the Gray band code and the
    line's position combined; rows too when swept."""
    codec = LineSweepCodec(**params)
    seq = codec.generate(PROJ)
    corr = codec.decoder(PROJ, (PROJ[1], PROJ[0]))
    for i in range(len(seq)):
        corr.feed(i, seq.images[i])
    out = corr.result()
    cols = np.broadcast_to(np.arange(PROJ[0], dtype=np.float32), out.shape)
    inner = np.ones(out.shape, bool)
    if codec.config.mode == "full":  # the outermost lines have no flank to fit
        inner[:, [0, -1]] = False
    assert out.valid[inner].all() and out.subpixel
    np.testing.assert_array_equal(out.u[inner], cols[inner])
    if codec.config.rows:
        rows = np.broadcast_to(np.arange(PROJ[1], dtype=np.float32)[:, None], out.shape)
        np.testing.assert_array_equal(out.v[inner], rows[inner])
    else:
        assert out.v is None


# ------------------------------------------------------------------ synthetic frames
def _render(codec: LineSweepCodec, u: np.ndarray, amp: np.ndarray, sigma: float = 0.9,
            black: float = 12.0, noise: float = 0.0, v: np.ndarray | None = None,
            echo: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Frames of a camera whose pixel sees projector column ``u`` (and row ``v``) through
    a Gaussian blur of ``sigma`` projector pixels, lit by ``amp`` grey levels over
    ``black``; ``echo`` = (mask, strength) adds a second view 43 columns lower (a reflection)."""
    seq = codec.generate(PROJ)
    h, w = u.shape
    cu = np.arange(PROJ[0])[None, :] - u.reshape(-1, 1)
    gc = np.exp(-0.5 * (cu / sigma) ** 2)
    gc /= gc.sum(axis=1, keepdims=True)
    if v is None:
        light = seq.images[:, 0, :].astype(np.float64) @ gc.T / 255  # column patterns only
    else:
        cv = np.arange(PROJ[1])[None, :] - v.reshape(-1, 1)
        gr = np.exp(-0.5 * (cv / sigma) ** 2)
        gr /= gr.sum(axis=1, keepdims=True)
        light = np.einsum("nr,prn->pn", gr, seq.images.astype(np.float64) @ gc.T) / 255
    if echo is not None:
        mask, strength = echo
        ce = np.arange(PROJ[0])[None, :] - (u.reshape(-1, 1) - 43)
        ge = np.exp(-0.5 * (ce / sigma) ** 2)
        ge /= np.sqrt(2 * np.pi) * sigma  # nothing where that column is off the projector
        light = light + strength * mask.reshape(1, -1) * (seq.images[:, 0, :] @ ge.T / 255)
    frames = black + amp.reshape(1, -1) * light
    rng = np.random.default_rng(3)
    frames = frames + noise * rng.standard_normal(frames.shape)
    return np.clip(np.rint(frames), 0, 255).astype(np.uint8).reshape(len(seq), h, w)


def _scene(h: int = 6, w: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel columns from 4.3 to about 150 over the image, 150 grey levels of light."""
    y, x = np.mgrid[0:h, 0:w]
    return (4.3 + 0.487 * x + 0.013 * y).astype(np.float64), np.full((h, w), 150.0)


def _decode(codec: LineSweepCodec, frames: np.ndarray, order=None):
    dec = codec.decoder(PROJ, frames.shape[1:3])
    for i in (range(len(frames)) if order is None else order):
        dec.feed(int(i), frames[i])
    return dec.result()


@pytest.mark.parametrize("params", [{}, {"mode": "full"}, {"band_width": 16}])
def test_sub_pixel_columns_from_blurred_lines(params):
    """Noise free, a Gaussian line profile is fitted exactly; with 2 grey levels of
    noise the columns stay within a few hundredths of a pixel."""
    codec = LineSweepCodec(**params)
    u, amp = _scene()
    exact = _decode(codec, _render(codec, u, amp))
    assert exact.valid.all()
    err = np.abs(exact.u - u)
    print(f"{params}: noise-free max error {err.max():.4f} px")
    assert err.max() < 0.03  # rounding to grey levels only
    noisy = _decode(codec, _render(codec, u, amp, noise=2.0))
    e = noisy.u[noisy.valid] - u[noisy.valid]
    print(f"{params}: noise 2 DN, rms {np.sqrt(np.mean(e**2)):.4f} px, max {np.abs(e).max():.4f}")
    assert noisy.valid.mean() > 0.99
    assert np.sqrt(np.mean(e**2)) < 0.05 and np.abs(e).max() < 0.3


def test_rows_swept_too_give_v():
    codec = LineSweepCodec(rows=True)
    u, amp = _scene()
    v = 10.2 + 7.1 * np.arange(6, dtype=np.float64)[:, None] + 0.03 * np.arange(300)[None, :]
    out = _decode(codec, _render(codec, u, amp, v=v))
    assert out.valid.all()
    assert np.abs(out.u - u).max() < 0.03 and np.abs(out.v - v).max() < 0.03


def test_frames_in_any_order_and_any_format_decode_alike():
    codec = LineSweepCodec()
    u, amp = _scene()
    frames = _render(codec, u, amp, noise=2.0)
    ref = _decode(codec, frames)
    order = np.random.default_rng(0).permutation(len(frames))
    shuffled = _decode(codec, frames, order)
    np.testing.assert_array_equal(shuffled.u, ref.u)
    rgb = _decode(codec, np.repeat(frames[..., None], 3, axis=-1))
    np.testing.assert_array_equal(rgb.u, ref.u)
    assert rgb.texture.shape == (6, 300, 3) and rgb.texture.dtype == np.uint8
    deep = _decode(codec, frames.astype(np.uint16) * 257)
    np.testing.assert_allclose(deep.u, ref.u, atol=1e-4)
    assert deep.texture.dtype == np.uint16 and deep.ambient.dtype == np.uint16
    np.testing.assert_array_equal(ref.texture, frames[0])
    np.testing.assert_array_equal(ref.ambient, frames[1])


def test_shadow_faint_lines_and_double_peaks_are_invalid():
    codec = LineSweepCodec(contrast_threshold=20)
    u, amp = _scene()
    amp[:, :50] = 10.0  # shadow: white - black below shadow_threshold
    amp[:, 50:100] = 30.0  # lit, but the line's peak (at most 14) is under contrast_threshold
    echo = np.zeros_like(u, bool)
    echo[:, 200:250] = True
    strong = _decode(codec, _render(codec, u, amp, echo=(echo, 0.8), noise=1.0))
    assert not strong.valid[:, :100].any()
    assert np.isnan(strong.u[:, :100]).all() and (strong.confidence[:, :100] == 0).all()
    assert not strong.valid[:, 200:250].any()  # two lines of like strength: no clear peak
    assert strong.valid[:, 100:200].all() and strong.valid[:, 250:].all()
    weak = _decode(codec, _render(codec, u, amp, echo=(echo, 0.2), noise=1.0))
    assert weak.valid[:, 200:250].all()  # a faint second view does not reject the pixel
    assert np.abs(weak.u - u)[:, 200:250].max() < 0.1


def test_decoder_refuses_missing_repeated_and_misshapen_frames():
    codec = LineSweepCodec()
    dec = codec.decoder(PROJ, (4, 5))
    frame = np.zeros((4, 5), np.uint8)
    dec.feed(0, frame)
    with pytest.raises(ValueError, match="fed twice"):
        dec.feed(0, frame)
    with pytest.raises(ValueError, match="expected 5x4"):
        dec.feed(1, np.zeros((5, 4), np.uint8))
    with pytest.raises(ValueError, match="patterns"):
        dec.feed(99, frame)
    with pytest.raises(ValueError, match="missing frames: black, col-band-bit00"):
        dec.result()


# ------------------------------------------------------------------ configuration
def test_config_checks_and_registry():
    codec = make_codec({"kind": "linesweep", "band_width": 12})
    assert isinstance(codec, LineSweepCodec) and codec.config.band_width == 12
    assert make_codec(codec.params()) == codec
    with pytest.raises(ValueError, match="multiple"):
        LineSweepConfig(band_width=7)
    with pytest.raises(ValueError, match="ray-plane"):
        LineSweepConfig().check_triangulation("ray-ray")
    LineSweepConfig(rows=True).check_triangulation("ray-ray")
    data = yaml.safe_load((CONFIGS / "sim-rig-sweep.yaml").read_text())
    data["scan"]["triangulation"]["method"] = "ray-ray"
    with pytest.raises(ConfigError, match="rig.yaml: scan.*ray-ray needs scan.codec.rows"):
        parse_rig(data, CONFIGS / "rig.yaml")


# ------------------------------------------------------------------ the sim rig, end to end


@pytest.fixture(scope="module")
def sweep_capture() -> SimCapture:
    """The default sim rig scanned with configs/sim-rig-sweep.yaml (coarse-to-fine)."""
    cfg = load_rig(CONFIGS / "sim-rig-sweep.yaml")
    return capture_sim(cfg, make_codec(cfg.scan.codec))


@pytest.fixture(scope="module")
def sweep_decoded(sweep_capture):
    return sweep_capture.codec.decode(sweep_capture.stack, sweep_capture.projector_size)


@pytest.mark.slow
def test_coarse_to_fine_decodes_sub_pixel_columns(sweep_capture, sweep_decoded):
    gt, corr = sweep_capture.truth, sweep_decoded
    assert len(sweep_capture.stack.pattern_names) == 28
    lit = gt.seen & (gt.lit_fraction == 1) & gt.pure
    shadow = gt.seen & (gt.lit_fraction == 0)
    good = lit & corr.valid
    err = (corr.u - gt.u)[good]
    inliers = np.abs(err) < 1
    rms = float(np.sqrt(np.mean(err[inliers] ** 2)))
    print(f"coverage {corr.valid[lit].mean():.4f} error rms {rms:.4f} px, p99 "
          f"{np.percentile(np.abs(err), 99):.4f} px, off by a band {1 - inliers.mean():.2e}, "
          f"shadow {corr.valid[shadow].mean():.5f}")
    assert corr.v is None and corr.subpixel
    assert corr.valid[lit].mean() >= 0.99
    assert rms <= 0.07  # measured 0.048 (Gray code: whole pixels, 0.29 RMS)
    assert np.percentile(np.abs(err), 99) <= 0.25
    assert 1 - inliers.mean() <= 2e-4  # pixels over a sphere's edge see two surfaces
    assert corr.valid[shadow].mean() < 0.001


@pytest.mark.slow
def test_coarse_to_fine_meets_the_3d_targets(sweep_capture, sweep_decoded):
    """Issue 10's targets, true calibration, ray-plane: plane RMS <= 0.1 mm, radius
    within 0.03 mm, spacing within 0.08 mm, sphere form RMS <= 0.1 mm."""
    tri = sweep_capture.config.scan.triangulation
    cloud = Triangulator(sweep_capture.calibration, tri.method, tri.max_gap_mm)(sweep_decoded)
    spheres, spacing, plane, angle, rms = check_3d(
        sweep_capture, cloud, radius_tol=0.03, spacing_tol=0.08, plane_rms=0.1, normal_deg=0.02,
        surface_rms_frac=0.1 / 600)
    print(f"radii {spheres[0].radius:.4f} {spheres[1].radius:.4f} form {spheres[0].rms:.4f} "
          f"{spheres[1].rms:.4f} spacing {spacing:.4f} plane rms {plane.rms:.4f} normal "
          f"{angle:.4f} deg surface rms {rms:.4f} ({len(cloud)} points)")
    assert len(cloud) > 950_000
    assert max(s.rms for s in spheres) <= 0.1


def _small_rig_data(codec: dict | None = None) -> dict:
    """configs/sim-rig-sweep.yaml at an eighth of the resolution (projector 160x100,
    camera 160x128), same geometry and scene; ``codec`` replaces its codec section."""
    data = yaml.safe_load((CONFIGS / "sim-rig-sweep.yaml").read_text())
    for lens in (data["camera"]["lens"], data["projector"]["lens"]):
        lens["size_wh"] = [n // 8 for n in lens["size_wh"]]
        for k in ("fx", "fy"):
            lens[k] /= 8
        for k in ("cx", "cy"):
            lens[k] = (lens[k] + 0.5) / 8 - 0.5
    if codec is not None:
        data["scan"]["codec"] = codec
    data["scene"] = str(CONFIGS / data["scene"])
    return data


def _small_rig(codec: dict):
    return parse_rig(_small_rig_data(codec), CONFIGS / "sim-rig-sweep.yaml")


@pytest.mark.slow
def test_full_sweep_on_a_small_rig_agrees_with_coarse_to_fine():
    """One frame per projector column (160 + 2) on a small rig: sub-pixel columns against
    the truth, and the same columns as the coarse-to-fine sweep of the same rig."""
    full_cfg = _small_rig({"kind": "linesweep", "mode": "full"})
    full = capture_sim(full_cfg, make_codec(full_cfg.scan.codec))
    assert len(full.stack.pattern_names) == 162
    c2f_cfg = _small_rig({"kind": "linesweep"})
    c2f = capture_sim(c2f_cfg, make_codec(c2f_cfg.scan.codec))
    gt = full.truth
    lit = gt.seen & (gt.lit_fraction == 1) & gt.pure & (gt.u > 1) & (gt.u < 158)
    a = full.codec.decode(full.stack, full.projector_size)
    b = c2f.codec.decode(c2f.stack, c2f.projector_size)
    both = lit & a.valid & b.valid
    err_full = (a.u - gt.u)[lit & a.valid]
    diff = (a.u - b.u)[both]
    print(f"full sweep: coverage {a.valid[lit].mean():.4f}, error rms "
          f"{np.sqrt(np.mean(err_full**2)):.4f} px; full - coarse-to-fine rms "
          f"{np.sqrt(np.mean(diff**2)):.4f} px")
    assert a.valid[lit].mean() >= 0.97 and b.valid[lit].mean() >= 0.97
    assert np.sqrt(np.mean(err_full**2)) <= 0.1 and np.percentile(np.abs(err_full), 99.9) < 0.4
    assert np.sqrt(np.mean(diff**2)) <= 0.1  # the same line profiles, other noise
    # 3D: against the true points, and against whole-pixel columns (what Gray code gives)
    tri = Triangulator(full.calibration, "ray-plane", 1.5)
    keep = lit & a.valid
    truth = gt.points.reshape(-1, 3)
    rms = {}
    for name, u in (("sweep", a.u), ("whole pixels", np.rint(gt.u).astype(np.float32))):
        cloud = tri(replace(a, u=np.where(keep, u, np.nan).astype(np.float32), valid=keep))
        rms[name] = float(np.sqrt(np.mean(np.sum((cloud.points - truth[cloud.pixels]) ** 2, axis=1))))
    print(f"3D error rms: sweep {rms['sweep']:.3f} mm, whole-pixel columns {rms['whole pixels']:.3f} mm")
    assert rms["sweep"] < rms["whole pixels"] / 3


@pytest.mark.slow
def test_capture_command_scans_with_the_sweep_and_refuses_ray_ray(tmp_path):
    """``scanner capture`` with the shipped sweep settings (on the small rig): a session
    whose codec is the line sweep and a point cloud; ray-ray is one clear error, exit 2."""
    import json
    import subprocess
    import sys

    def run(rig: dict, out: str) -> subprocess.CompletedProcess:
        path = tmp_path / f"{out}.yaml"
        path.write_text(yaml.safe_dump(rig))
        return subprocess.run([sys.executable, "-m", "scanner", "capture", "--rig", str(path),
                               "--out", str(tmp_path / out), "--no-frames", "--quiet"],
                              capture_output=True, text=True, timeout=120)

    ok = run(_small_rig_data(), "good")
    assert ok.returncode == 0, ok.stderr[-2000:]
    session = json.loads((tmp_path / "good" / "session.json").read_text())
    assert session["rig"]["scan"]["codec"]["kind"] == "linesweep"
    ply = (tmp_path / "good" / "scan.ply").read_bytes()
    header = ply[:ply.index(b"end_header")].decode()
    points = int(header.split("element vertex ")[1].split()[0])
    assert points > 10_000
    bad = _small_rig_data()
    bad["scan"]["triangulation"]["method"] = "ray-ray"
    refused = run(bad, "bad")
    lines = refused.stderr.strip().splitlines()
    assert refused.returncode == 2 and len(lines) == 1 and "Traceback" not in refused.stderr
    assert "bad.yaml" in lines[0] and "ray-ray needs scan.codec.rows" in lines[0]


def test_the_projector_step_refuses_a_code_of_columns_only(tmp_path):
    """Calibrating a projector needs rows as well as columns: one line, exit 4."""
    import subprocess
    import sys

    from scanner import build_rig, load_rig

    from .conftest import CONFIGS, ROOT

    with build_rig(load_rig(CONFIGS / "sim-rig.yaml")) as rig:
        rig.calibration().save(tmp_path / "earlier.yaml")
    res = subprocess.run([sys.executable, "-m", "scanner", "calibrate", "--rig", "sim-rig-sweep", "--auto",
                          "--step", "projector", "--from", str(tmp_path / "earlier.yaml"), "--out",
                          str(tmp_path / "cal")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 4 and "Traceback" not in res.stderr
    assert res.stderr.strip() == (
        "scanner: error: projector step: the linesweep codec codes projector columns only; calibrating "
        "a projector needs rows too (set scan.codec.rows: true for this step, e.g. with --rig sim-rig "
        "or a copy of the rig)")
