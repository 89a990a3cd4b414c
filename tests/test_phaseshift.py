"""Phase shifting (issue 10): round trips, the complementary Gray code at period edges,
heterodyne unwrapping, the modulation mask, projector gamma by number of steps, frame
formats and order, config errors; and on the default sim scene (slow) zero pixels off
by a period and the 3D targets against the sim's ground truth."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from scanner import build_rig, load_rig
from scanner.codecs.base import make_codec
from scanner.codecs import phase_kernels
from scanner.codecs.graycode import gray_to_binary
from scanner.codecs.phaseshift import (PhaseShiftCodec, beat_pyramid, complementary_unwrap,
                                       heterodyne_unwrap)
from scanner.controller import capture_frames
from scanner.errors import ConfigError
from scanner.fitting import fit_plane, fit_sphere
from scanner.sync import capture_sequence
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack
from sim.world import SimWorld

from .conftest import CONFIGS, ROOT


def ideal_frames(codec: PhaseShiftCodec, size_wh) -> tuple[np.ndarray, tuple[str, ...]]:
    """A camera that sees the projector image pixel for pixel: 0.7 x pattern + 20."""
    seq = codec.generate(size_wh)
    return (seq.images.astype(np.float32) * 0.7 + 20).astype(np.uint8), seq.names


def decode(codec: PhaseShiftCodec, frames: np.ndarray, names, size_wh):
    return codec.decode(CaptureStack(frames, tuple(names)), size_wh)


@pytest.mark.parametrize("size, params", [
    ((640, 400), {}),
    ((1280, 64), {"unwrap": "multifrequency", "steps": 5}),
    ((100, 37), {"period_px": 13.3, "steps": 3}),
    ((500, 64), {"unwrap": "multifrequency", "periods_px": [12.5, 10, 11], "rows": False}),
    ((7, 5), {}),  # narrower than one period
])
def test_round_trip_to_a_hundredth_of_a_pixel(size, params):
    codec = PhaseShiftCodec(**params)
    frames, names = ideal_frames(codec, size)
    corr = decode(codec, frames, names, size)
    w, h = size
    assert corr.valid.all() and corr.subpixel
    assert corr.u.dtype == np.float32
    assert np.abs(corr.u - np.arange(w)[None, :]).max() < 0.02
    if codec.config.rows:
        assert np.abs(corr.v - np.arange(h)[:, None]).max() < 0.02
    else:
        assert corr.v is None
    assert np.abs(corr.confidence - 0.7 * 127.5 / (0.7 * 127.5 + 20)).max() < 0.01  # B / A


def test_patterns_names_and_references():
    codec = PhaseShiftCodec()
    seq = codec.generate((1280, 800))
    # 16 steps + 9 Gray code frames (8 of the period, 1 of half periods) per axis for
    # 160 and 100 periods, plus white and black
    assert len(seq) == 2 + (16 + 9) + (16 + 8) == 51
    assert seq.names[:4] == ("white", "black", "col-p0-step00", "col-p0-step01")
    assert seq.names[26] == "col-gray-half" and seq.names[-1] == "row-gray-half"
    assert codec.reference_index("white", (1280, 800)) == 0
    assert codec.reference_index("black", (1280, 800)) == 1
    assert (seq.images[0] == 255).all() and (seq.images[1] == 0).all()
    # a fringe: one period of 8 columns, 16 steps shift it by half a column each
    row = seq.images[2, 0].astype(int)
    np.testing.assert_array_equal(row[:8], row[8:16])
    assert row[:8].tolist() == [245, 176, 79, 10, 10, 79, 176, 245]  # sampled at x + 0.5
    mf = PhaseShiftCodec(unwrap="multifrequency", steps=8)
    assert len(mf.pattern_names((1280, 800))) == 2 + 2 * 3 * 8
    assert beat_pyramid((16, 17.3, 18.6))[-1][0] > 1280  # the default periods span 1280


def test_gamma_needs_five_steps_uncompensated():
    """Projector gamma 2.2, uncompensated (the sim's default), 16-bit camera without noise:
    3 steps err by 4.6 % of a period and 4 by 0.19 %; from 5 steps on the error is no more
    than with a linear projector (the 8-bit patterns' own rounding), under 0.05 %."""
    size = (256, 1)
    errors = {}
    for gamma in (1.0, 2.2):
        for n in range(3, 17):
            codec = PhaseShiftCodec(steps=n, rows=False, period_px=16)
            seq = codec.generate(size)
            light = 0.02 + 0.98 * (seq.images / 255.0) ** gamma
            frames = np.rint(light * 230 * 257).astype(np.uint16)
            corr = decode(codec, frames, seq.names, size)
            assert corr.valid.all()
            errors[gamma, n] = float(np.abs(corr.u[0] - np.arange(256)).max()) / 16
    print({n: round(errors[2.2, n], 5) for n in range(3, 17)})
    assert errors[2.2, 3] > 0.04 and errors[2.2, 4] > 0.0015
    for n in range(5, 17):
        assert errors[2.2, n] < 0.0006, n
        assert errors[1.0, n] < 0.0006
    assert errors[1.0, 3] < 0.001 and errors[1.0, 4] < 0.001  # the error is gamma's


def test_complementary_code_never_jumps_at_period_edges():
    """Blur puts the period code's edge a column off: the first column of each period
    reads the code of the one before and the last column that of the next. The half-period
    code decides there, so no pixel is off by a period; the plain period code would be."""
    period, size = 8, (128, 4)
    codec = PhaseShiftCodec(rows=False, period_px=period, steps=4)
    frames, names = ideal_frames(codec, size)
    gray = [i for i, n in enumerate(names) if "gray" in n]
    x = np.arange(size[0])
    swapped = frames.copy()
    for k in range(1, size[0] // period):
        a, b = k * period - 1, k * period
        swapped[np.ix_(gray, range(size[1]), [a, b])] = frames[np.ix_(gray, range(size[1]), [b, a])]
    corr = decode(codec, swapped, names, size)
    assert corr.valid.all()
    assert np.abs(corr.u - x).max() < 0.02
    # the same by the function: the period code alone (k1) is a period off at those columns
    phi = (2 * np.pi * (x + 0.5) / period % (2 * np.pi)).astype(np.float32)
    bits = (swapped[gray, 0, :] > 100).astype(np.uint16)
    code = np.zeros(size[0], np.uint16)
    for bit in bits:
        code = (code << 1) | bit
    u, ok = complementary_unwrap(phi, code, period)
    assert ok.all() and np.abs(u - x).max() < 1e-3
    uk, okk = phase_kernels.complementary(phi[None], code[None], period)  # the compiled pass
    np.testing.assert_array_equal(uk[0], u)
    np.testing.assert_array_equal(okk[0], ok)
    k1 = gray_to_binary(code).astype(int) >> 1
    assert (k1 != x // period).sum() == 2 * (size[0] // period - 1)


def test_inconsistent_or_isolated_codes_are_dropped():
    period, size = 8, (64, 9)
    codec = PhaseShiftCodec(rows=False, period_px=period, steps=4)
    frames, names = ideal_frames(codec, size)
    half = names.index("col-gray-half")
    bad = frames.copy()
    bad[half, 4, 26] = 198 if frames[half, 4, 26] < 100 else 20  # mid-period: k2 is not k1
    gray = [i for i, n in enumerate(names) if "gray" in n]
    bad[gray, 6, 42] = frames[gray, 6, 42 + period]  # a whole code of the next period
    corr = decode(codec, bad, names, size)
    assert not corr.valid[4, 26]  # k1 and k2 disagree where both are sure
    assert not corr.valid[6, 42]  # its neighbours are a period away (edge test)
    assert corr.valid.sum() >= size[0] * size[1] - 1 - 9
    assert np.nanmax(np.abs(corr.u - np.arange(size[0]))) < 0.02


def test_heterodyne_unwraps_noisy_phases_and_flags_misses():
    periods, extent = (16.0, 17.3, 18.6), 1280
    x = np.linspace(0, extent - 1, 50001, dtype=np.float64)

    def run(noise, tolerance=0.35, seed=3):
        rng = np.random.default_rng(seed)
        phases = [((2 * np.pi * (x + 0.5) / p + rng.normal(0, noise, x.size)) % (2 * np.pi))
                  .astype(np.float32) for p in periods]
        u, ok = heterodyne_unwrap(phases, periods, extent, tolerance)
        return np.abs(u - x), ok

    err, ok = run(0.025)  # rad: the sim plane's noise at 8 steps of 16 pixels
    assert ok.all() and err.max() < 0.25  # no period lost
    single = 0.025 * 16 / (2 * np.pi)  # one period's noise in pixels
    assert np.sqrt(np.mean(err**2)) < 0.7 * single  # the weighted mean of three periods
    err, ok = run(0.05)  # twice as noisy: a few pixels lose a period, each one flagged
    lost = err >= 8
    assert 0 < lost.sum() < 0.01 * x.size and not ok[lost].any() and ok.mean() > 0.97
    rng = np.random.default_rng(4)  # the compiled pass gives the same, 2D, any period order
    phases = [((2 * np.pi * (x + 0.5) / p + rng.normal(0, 0.05, x.size)) % (2 * np.pi))
              .astype(np.float32).reshape(1, -1) for p in periods]
    u_ref, ok_ref = heterodyne_unwrap(phases[::-1], periods[::-1], extent, 0.35)
    u_k, ok_k = phase_kernels.heterodyne(phases[::-1], periods[::-1], beat_pyramid(periods),
                                         extent, 0.35)
    assert (ok_k == ok_ref).mean() > 0.9999
    assert np.abs(u_k - u_ref)[ok_k & ok_ref].max() < 1e-3
    # one period's phase half a fringe off: the level it unwraps misses by half a period
    phases = [((2 * np.pi * (x + 0.5) / p) % (2 * np.pi)).astype(np.float32) for p in periods]
    phases[1] = (phases[1] + np.float32(np.pi)) % np.float32(2 * np.pi)
    _, ok = heterodyne_unwrap(phases, periods, extent, 0.35)
    assert ok.mean() < 0.01


def test_modulation_and_shadow_mask():
    codec = PhaseShiftCodec(rows=False, period_px=8)
    frames, names = ideal_frames(codec, (64, 16))
    frames[:, 4:8, 10:20] = 12  # no projector light: no fringe
    frames[2:, 10:12, 30:40] = np.clip(frames[2:, 10:12, 30:40] // 8 + 100, 0, 255)  # weak fringe
    corr = decode(codec, frames, names, (64, 16))
    assert not corr.valid[4:8, 10:20].any() and np.isnan(corr.u[4:8, 10:20]).all()
    assert corr.confidence[4:8, 10:20].max() < 0.05
    assert not corr.valid[10:12, 30:40].any()  # modulation about 0.1 < min_modulation 0.25
    assert 0.05 < corr.confidence[10:12, 32:38].mean() < 0.2
    loose = PhaseShiftCodec(rows=False, period_px=8, min_modulation=0.05, shadow_threshold=2,
                            shadow_threshold_rel=0)
    assert decode(loose, frames, names, (64, 16)).valid[10:12, 31:39].all()


def test_frame_by_frame_any_order_any_format():
    """Frames fed in any order (Gray code before white and black), RGB 16-bit: the same
    map as the 8-bit grey batch decode, with the colour texture kept."""
    size = (96, 40)
    codec = PhaseShiftCodec(steps=5)
    grey, names = ideal_frames(codec, size)
    batch = decode(codec, grey, names, size)
    tint = np.array([1.0, 0.9, 0.8], np.float32)
    rgb16 = (grey[..., None] * tint * 257).astype(np.uint16)
    dec = codec.decoder(size, (size[1], size[0]))
    order = np.random.default_rng(5).permutation(len(names))
    order = [i for i in order if i > 1] + [1, 0]
    for i in order[:-1]:
        dec.feed(int(i), rgb16[i])
    with pytest.raises(ValueError, match="missing frames: white"):
        dec.result()
    with pytest.raises(ValueError, match="fed twice"):
        dec.feed(1, rgb16[1])
    dec.feed(0, rgb16[0])
    out = dec.result()
    np.testing.assert_array_equal(out.valid, batch.valid)
    assert np.nanmax(np.abs(out.u - batch.u)) < 0.02 and np.nanmax(np.abs(out.v - batch.v)) < 0.02
    assert out.texture.shape == (size[1], size[0], 3) and out.texture.dtype == np.uint16
    with pytest.raises(ValueError, match="expected 96x40"):
        codec.decoder(size, (size[1], size[0])).feed(0, grey[0][:10])


def reference_decode(codec: PhaseShiftCodec, frames: np.ndarray, names, size_wh):
    """The decoder in plain numpy, float64 sums and libm's atan2 (what the compiled
    pass replaced): (u, v, valid, confidence) of a grey stack."""
    c = codec.config
    f = frames.astype(np.float64)
    delta = 2 * np.pi * np.arange(c.steps) / c.steps
    pad = np.pad  # 3x3 neighbourhoods; outside the image does not count

    def nbr(img, fill, op):
        p = pad(img, 1, constant_values=fill)
        h, w = img.shape
        return op(np.stack([p[i:i + h, j:j + w] for i in range(3) for j in range(3)]), axis=0)

    thr = (f[0] + f[1]) / 2
    lit = np.ones(frames.shape[1:], bool)
    valid = lit.copy()
    conf = np.full(frames.shape[1:], np.inf)
    uv = []
    for axis, extent in codec.axes(size_wh):
        phases = []
        for j in range(len(codec.periods())):
            g = f[[names.index(f"{axis}-p{j}-step{n:02d}") for n in range(c.steps)]]
            s, co = np.tensordot(np.sin(delta), g, 1), np.tensordot(np.cos(delta), g, 1)
            amp = 2 / c.steps * np.hypot(s, co)
            mod = amp / np.maximum(g.mean(axis=0), 1e-6)
            lit &= (mod >= c.min_modulation) & (2 * amp >= c.shadow_threshold)
            valid &= amp >= nbr(amp, 0, np.max) * c.shadow_threshold_rel
            conf = np.minimum(conf, mod)
            phases.append((np.arctan2(s, co) % (2 * np.pi)).astype(np.float32))
        if c.unwrap == "graycode":
            gray = [n for n in names if n.startswith(f"{axis}-gray")]  # the half-period bit last
            code = np.zeros(frames.shape[1:], np.uint16)
            for n in gray:
                code = (code << 1) | (f[names.index(n)] > thr)
            u, ok = complementary_unwrap(phases[0], code, c.period_px)
        else:
            u, ok = heterodyne_unwrap(phases, codec.periods(), extent, c.unwrap_tolerance)
        lit &= (u >= -0.5) & (u <= extent - 0.5)
        valid &= ok
        uv.append(u)
    valid &= lit
    for u in uv:
        spread = nbr(np.where(lit, u, -np.inf), -np.inf, np.max) - nbr(np.where(lit, u, np.inf), np.inf, np.min)
        valid &= spread <= c.edge_px
    for u in uv:
        u[~valid] = np.nan
    return uv[0], uv[1], valid, np.clip(conf, 0, 1)


@pytest.mark.parametrize("params", [{}, {"unwrap": "multifrequency", "steps": 8}, {"steps": 6},
                                    {"unwrap": "multifrequency", "steps": 5}])
def test_compiled_pass_matches_a_numpy_reference(params):
    """Batch and frame-by-frame decoding against ``reference_decode`` on a noisy stack with
    a shadow, its penumbra (a fringe too dim beside its neighbours), a weak fringe and a
    region shifted 13 projector pixels (depth edges): the same pixels valid (a rare one
    on a threshold may differ) and positions within float rounding."""
    size = (96, 64)
    codec = PhaseShiftCodec(**params)
    ideal, names = ideal_frames(codec, size)
    rng = np.random.default_rng(7)
    frames = ideal.astype(np.float64)
    frames[:, 40:52, 50:70] = ideal[:, 40:52, 63:83]  # another surface
    frames[:, 8:18, 4:16] = 12  # shadow
    frames[:, 8:18, 16] = 0.3 * (ideal[:, 8:18, 16] - 20.0) + 20  # penumbra: a dim fringe
    frames[2:, 24:30, 30:44] = frames[2:, 24:30, 30:44] / 8 + 100  # weak fringe
    frames = np.clip(frames + rng.normal(0, 1.5, frames.shape), 0, 255).astype(np.uint8)
    u, v, valid, conf = reference_decode(codec, frames, names, size)
    assert 0.85 < valid.mean() < 0.95
    assert not valid[8:18, 4:17].any() and not valid[24:30, 30:44].any()  # shadow, penumbra, weak
    assert not valid[40:52, 49:51].any() and not valid[40:52, 69:71].any()  # both sides of edges
    batch = decode(codec, frames, names, size)
    live = codec.decoder(size, (size[1], size[0]))
    for i in np.random.default_rng(8).permutation(len(names)):
        live.feed(int(i), frames[i])
    for corr in (batch, live.result()):
        assert (corr.valid != valid).sum() <= 2
        both = corr.valid & valid
        assert np.abs(corr.u - u)[both].max() < 2e-3 and np.abs(corr.v - v)[both].max() < 2e-3
        assert np.isnan(corr.u[~corr.valid]).all() and np.isnan(corr.v[~corr.valid]).all()
        assert np.abs(corr.confidence - conf).max() < 1e-5


def test_config_errors():
    with pytest.raises(ValueError, match="steps"):
        make_codec({"kind": "phaseshift", "steps": 2})
    with pytest.raises(ValueError, match="differ"):
        make_codec({"kind": "phaseshift", "unwrap": "multifrequency", "periods_px": [16, 16, 18]})
    with pytest.raises(ValueError, match="at least 3"):
        make_codec({"kind": "phaseshift", "unwrap": "multifrequency", "periods_px": [16, 17]})
    short = make_codec({"kind": "phaseshift", "unwrap": "multifrequency", "periods_px": [8, 16, 32]})
    with pytest.raises(ConfigError, match=r"scan.codec.periods_px: .* spans 32 projector pixels"):
        short.pattern_names((1280, 800))
    with pytest.raises(ConfigError, match="ray-ray needs scan.codec.rows: true"):
        load_rig_with(rows=False)
    assert load_rig_with(unwrap="multifrequency").scan.codec.periods_px == (16.0, 17.3, 18.6)


def load_rig_with(**codec):
    from scanner.config import parse_rig

    data = yaml.safe_load((CONFIGS / "sim-rig-phase.yaml").read_text())
    data["scan"]["codec"].update(codec)
    return parse_rig(data, CONFIGS / "sim-rig-phase.yaml")


def test_cli_names_a_bad_period_set_in_one_line(tmp_path):
    data = yaml.safe_load((CONFIGS / "sim-rig-phase.yaml").read_text())
    data["scene"] = str(CONFIGS / data["scene"])
    data["scan"]["codec"].update(unwrap="multifrequency", periods_px=[8, 16, 32])
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump(data))
    res = subprocess.run([sys.executable, "-m", "scanner", "capture", "--rig", str(rig), "--out",
                          str(tmp_path / "scan")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "scan.codec.periods_px" in lines[0] and "1280 columns" in lines[0]
    assert not (tmp_path / "scan").exists()


# ---------------------------------------------------------------- the sim scene (slow)

class PhaseCapture:
    """The default scene through configs/sim-rig-phase.yaml (as a scan captures it), and
    the multi-frequency variant's frames of the same view."""

    def __init__(self) -> None:
        cfg = load_rig(CONFIGS / "sim-rig-phase.yaml")
        self.codec = make_codec(cfg.scan.codec)
        self.mf = PhaseShiftCodec(unwrap="multifrequency", steps=8)
        with build_rig(cfg) as rig:
            self.size = rig.projector.size_wh
            seq = self.codec.generate(self.size)
            rig.projector.load(capture_sequence(seq))
            self.stack = capture_frames(rig, seq, cfg.scan.timeouts)
            world = rig.backend(SimWorld)
            self.truth = world.ground_truth()
            self.calibration = rig.calibration()
            mf_seq = self.mf.generate(self.size)
            rng = np.random.default_rng(11)
            frames = []
            for image in mf_seq.images:
                world.set_pattern(image)
                frames.append(world.render(rng))
            self.mf_stack = CaptureStack(np.stack(frames), mf_seq.names)
            self.world = world


@pytest.fixture(scope="module")
def phase_capture() -> PhaseCapture:
    return PhaseCapture()


def period_errors(cap: PhaseCapture, corr, period: float) -> dict:
    """Decoded u, v against the sim's truth on fully lit pixels."""
    gt = cap.truth
    lit = gt.seen & (gt.lit_fraction == 1)
    shadow = gt.seen & (gt.lit_fraction == 0)
    good = lit & corr.valid
    eu, ev = (corr.u - gt.u)[good], (corr.v - gt.v)[good]
    return {"coverage": float(corr.valid[lit].mean()), "shadow": float(corr.valid[shadow].mean()),
            "off_period": int((np.abs(eu) >= period / 2).sum() + (np.abs(ev) >= period / 2).sum()),
            "max_err": float(max(np.abs(eu).max(), np.abs(ev).max())),
            "u_rms": float(np.sqrt(np.mean(eu**2))), "v_rms": float(np.sqrt(np.mean(ev**2)))}


def figures_3d(cap: PhaseCapture, corr, method: str) -> dict:
    """VDI/VDE 2634-style figures as tests/test_sim_accuracy.py measures them (ground-truth
    segmentation; spheres trimmed at 4 sigma)."""
    cloud = Triangulator(cap.calibration, method, 1.5)(corr)
    names = [b.name for b in cap.world.bodies]
    ids = cap.truth.object_id.ravel()[cloud.pixels]
    pure = cap.truth.pure.ravel()[cloud.pixels]

    def part(name):
        return cloud.points[(ids == names.index(name)) & pure]

    spheres = [fit_sphere(part(n), trim_sigma=4.0) for n in ("sphere-left", "sphere-right")]
    plane = fit_plane(part("plane"))
    return {"points": len(cloud), "radius_err": [s.radius - 25.0 for s in spheres],
            "form": [s.rms for s in spheres], "plane_rms": plane.rms,
            "spacing_err": float(np.linalg.norm(spheres[0].center - spheres[1].center)) - 180.0}


def show(name: str, fig: dict) -> None:
    print(name, {k: np.round(v, 4).tolist() if isinstance(v, (list, float)) else v for k, v in fig.items()})


@pytest.mark.slow
def test_sim_no_pixel_off_by_a_period(phase_capture):
    cap = phase_capture
    corr = cap.codec.decode(cap.stack, cap.size)
    err = period_errors(cap, corr, cap.codec.config.period_px)
    show("graycode", err)
    assert err["off_period"] == 0 and err["max_err"] < 1.5
    assert err["coverage"] >= 0.99 and err["shadow"] < 0.001
    assert err["u_rms"] < 0.05 and err["v_rms"] < 0.05  # projector pixels
    assert corr.texture is cap.stack.frames[0] or np.array_equal(corr.texture, cap.stack.frames[0])


@pytest.mark.slow
def test_sim_meets_the_3d_targets(phase_capture):
    """Issue 10's targets with the rig's ray-ray triangulation: plane RMS <= 0.05 mm,
    radii within 0.02 mm, spacing within 0.05 mm, sphere form <= 0.05 mm (Gray code: plane
    0.39 mm). Ray-plane is printed (0.049 mm plane RMS when measured)."""
    cap = phase_capture
    corr = cap.codec.decode(cap.stack, cap.size)
    fig = figures_3d(cap, corr, "ray-ray")
    show("graycode ray-ray", fig)
    show("graycode ray-plane", figures_3d(cap, corr, "ray-plane"))
    assert fig["points"] > 900_000
    assert fig["plane_rms"] <= 0.05
    assert max(abs(e) for e in fig["radius_err"]) <= 0.02
    assert abs(fig["spacing_err"]) <= 0.05
    assert max(fig["form"]) <= 0.05


@pytest.mark.slow
def test_sim_multifrequency_variant(phase_capture):
    """Heterodyne unwrapping of 16, 17.3 and 18.6 pixel fringes, 8 steps each (50 frames):
    no pixel off by a period. At 8 steps its plane RMS is about 0.057 mm, above the 0.05
    target that the default (16 steps of 8 pixels) meets: noise, not unwrapping."""
    cap = phase_capture
    corr = cap.mf.decode(cap.mf_stack, cap.size)
    err = period_errors(cap, corr, 16.0)
    fig = figures_3d(cap, corr, "ray-ray")
    show("multifrequency", err)
    show("multifrequency ray-ray", fig)
    assert err["off_period"] == 0 and err["max_err"] < 1.5
    assert err["coverage"] >= 0.98 and err["shadow"] < 0.001
    assert max(abs(e) for e in fig["radius_err"]) <= 0.02
    assert abs(fig["spacing_err"]) <= 0.05
    assert max(fig["form"]) <= 0.05
    assert fig["plane_rms"] <= 0.065  # the known shortfall at 8 steps, see the docstring
