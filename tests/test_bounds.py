"""Bounded lookups and a bounded cache (issue 9): a map decoded for another projector is
refused with one clear error, out-of-range decoded coordinates are dropped (never read
outside a ray table), and equal calibrations share one cached set of ray tables."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

import numpy as np
import pytest
import yaml

from scanner import triangulation
from scanner.cli import main
from scanner.codecs import Codec, GrayCodeCodec
from scanner.codecs.graycode import GrayCodeConfig
from scanner.errors import ConfigError
from scanner.triangulation import RAY_CACHE_SIZE, Triangulator, ray_cache_entries, triangulate
from scanner.types import CaptureStack, CorrespondenceMap
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_triangulation import PINHOLE, DISTORTED, correspondences, synthetic_calibration, synthetic_scene


@pytest.fixture
def fresh_cache(monkeypatch):
    """An empty ray-table cache for the test (the module's own is left as it was)."""
    monkeypatch.setattr(triangulation, "_ray_cache", OrderedDict())


def scene_map(lens=DISTORTED, subpixel=True):
    cal = synthetic_calibration(150.0, lens)
    _, uv, lit = synthetic_scene(cal)
    return cal, correspondences(cal, uv, lit, subpixel)


# ------------------------------------------------------------------ projector size
def test_a_map_decoded_for_another_projector_is_refused_naming_both_sizes():
    cal, corr = scene_map()
    assert cal.projector.size_wh == (300, 200)
    other = replace(corr, projector_size_wh=(1920, 1080))
    for method in ("ray-ray", "ray-plane"):
        with pytest.raises(ConfigError) as err:
            Triangulator(cal, method)(other)
        msg = str(err.value)
        assert "projector is 300x200" in msg and "1920x1080 projector" in msg
    # the same map with the right size (or none given) triangulates
    assert len(Triangulator(cal, "ray-ray", 1e3)(replace(corr, projector_size_wh=(300, 200)))) > 10_000


def test_a_map_of_another_camera_size_is_refused_naming_both_sizes():
    cal, corr = scene_map()
    small = CorrespondenceMap(corr.u[:100], corr.v[:100], corr.valid[:100], corr.confidence[:100],
                              corr.texture[:100], corr.ambient[:100], True, (300, 200))
    with pytest.raises(ConfigError, match=r"camera is 320x240 but the frames are 320x100"):
        triangulate(small, cal)


def test_mismatched_arrays_in_a_map_are_refused_before_the_kernel():
    cal, corr = scene_map()
    with pytest.raises(ValueError, match="u is"):
        Triangulator(cal)(replace(corr, u=corr.u[:, :10]))


def test_gray_code_maps_carry_the_projector_size_batch_and_frame_by_frame():
    codec = GrayCodeCodec()
    seq = codec.generate((40, 24))
    stack = CaptureStack((seq.images.astype(np.float32) * 0.7 + 20).astype(np.uint8), seq.names)
    assert codec.decode(stack, (40, 24)).projector_size_wh == (40, 24)
    dec = codec.decoder((40, 24), stack.shape)
    for i in range(len(seq)):
        dec.feed(i, stack.frames[i])
    assert dec.result().projector_size_wh == (40, 24)


class _SizelessCodec(Codec):
    """A plugin-style codec whose decoder does not set the projector size."""

    Config = GrayCodeConfig

    def pattern_names(self, projector_size_wh):
        return ("white", "black")

    def generate(self, projector_size_wh):
        raise NotImplementedError

    def decoder(self, projector_size_wh, camera_shape):
        class Dec:
            def feed(self, index, image):
                pass

            def result(self):
                z = np.zeros(camera_shape, np.float32)
                return CorrespondenceMap(z, z, z > 0, z, z.astype(np.uint8), z.astype(np.uint8))

        return Dec()


def test_the_base_decode_fills_in_the_projector_size_a_decoder_left_out():
    stack = CaptureStack(np.zeros((2, 4, 6), np.uint8), ("white", "black"))
    assert _SizelessCodec().decode(stack, (300, 200)).projector_size_wh == (300, 200)


def test_capture_with_a_calibration_of_another_projector_exits_2_with_one_line(tmp_path, capsys):
    """End to end: a small sim camera, the rig's projector 1280x800, the calibration's
    640x400: one line naming both, exit status 2, no traceback."""
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    lens = data["camera"]["lens"]
    lens.update(size_wh=[80, 64], fx=lens["fx"] / 16, fy=lens["fy"] / 16, cx=39.7, cy=31.6)
    data["camera"]["supersampling"] = 1
    data["scene"] = str(CONFIGS / data["scene"])
    from scanner.config import parse_rig

    truth = SimWorld(parse_rig(data, CONFIGS / "sim-rig.yaml")).true_calibration()
    wrong = truth.model_copy(update={"projector": truth.projector.model_copy(
        update={"size_wh": (640, 400), "cx": 320.5, "cy": 390.0})})
    data["calibration"] = wrong.model_dump(mode="json")
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump(data))
    code = main(["capture", "--rig", str(rig), "--out", str(tmp_path / "scans")])
    err = capsys.readouterr().err
    print(err)
    errors = [line for line in err.splitlines() if "error" in line]
    assert code == 2 and "Traceback" not in err
    assert len(errors) == 1 and errors[0].startswith("scanner: error: calibration: ")
    assert "projector is 640x400" in errors[0] and "1280x800 projector" in errors[0]


# ------------------------------------------------------------------ out-of-range codes
BAD_U = [-0.51, -1.0, -7.0, 300.0 - 0.49, 300.0, 1e9, -1e9, np.inf, -np.inf, np.nan]
BAD_V = [-0.51, 200.0 - 0.49, 200.0, 5e8, np.inf, np.nan]


@pytest.mark.parametrize("subpixel", [True, False], ids=["subpixel", "integer"])
@pytest.mark.parametrize("method", ["ray-ray", "ray-plane"])
def test_out_of_range_coordinates_are_dropped_and_the_rest_unchanged(method, subpixel):
    """Valid pixels given coordinates off the projector image (NaN and +-inf included)
    yield no point; every other point is bit-identical to the clean map's; coordinates
    on the image's edge (-0.5 and size - 0.5) still triangulate. Ray-plane reads u only,
    so a bad v alone does not drop its pixel there."""
    cal, corr = scene_map(PINHOLE, subpixel)
    tri = Triangulator(cal, method, 1e3)
    clean = tri(corr)
    u, v = corr.u.copy().ravel(), corr.v.copy().ravel()
    lit = np.flatnonzero(corr.valid)
    # the pixels decoded nearest the image's edges (those the scene reaches, within a tenth
    # of a pixel), moved onto the edges themselves
    true_u, true_v = synthetic_scene(cal)[1].T
    moves = [(coord, lit[pick(true[lit])], value)
             for coord, true, pick, value in ((u, true_u, np.argmin, -0.5), (u, true_u, np.argmax, 299.5),
                                              (v, true_v, np.argmin, -0.5), (v, true_v, np.argmax, 199.5))]
    moves = [(coord, i, value) for coord, i, value in moves
             if abs((true_u if coord is u else true_v)[i] - value) < 0.1]
    assert len(moves) >= 2
    edge = np.array([i for _, i, _ in moves])
    rng = np.random.default_rng(3)
    rest = np.setdiff1d(lit, edge)
    picks = rng.choice(rest, len(BAD_U) + len(BAD_V), replace=False)
    bad_u, bad_v = picks[:len(BAD_U)], picks[len(BAD_U):]
    u[bad_u] = BAD_U
    v[bad_v] = BAD_V
    for coord, i, value in moves:
        coord[i] = value
    out = tri(replace(corr, u=u.reshape(corr.shape), v=v.reshape(corr.shape)))
    kept = set(out.pixels.tolist())
    dropped = set(bad_u) | (set(bad_v) if method == "ray-ray" else set())
    changed = list(set(bad_u) | set(bad_v) | set(edge))
    assert not dropped & kept
    assert set(edge.tolist()) <= kept
    if method == "ray-plane":
        assert set(bad_v.tolist()) <= kept
    same = ~np.isin(out.pixels, changed)
    ref = ~np.isin(clean.pixels, changed)
    np.testing.assert_array_equal(out.pixels[same], clean.pixels[ref])
    np.testing.assert_array_equal(out.points[same], clean.points[ref])
    assert np.isfinite(out.points).all()
    assert len(out) == len(clean) - len(dropped & set(clean.pixels.tolist()))


def test_a_map_of_only_garbage_codes_gives_an_empty_cloud():
    cal, corr = scene_map()
    h, w = corr.shape
    rng = np.random.default_rng(0)
    junk = rng.uniform(-1e6, 1e6, (h, w)).astype(np.float32)
    junk[junk.shape[0] // 2] = np.nan
    bad = replace(corr, u=junk + 1e5 * np.sign(junk), v=junk, valid=np.ones((h, w), bool))
    for method in ("ray-ray", "ray-plane"):
        for subpixel in (True, False):
            assert len(Triangulator(cal, method, 1e3)(replace(bad, subpixel=subpixel))) == 0


# ------------------------------------------------------------------ the ray-table cache
def test_calibrations_equal_but_for_their_creation_time_share_one_cache_entry(fresh_cache):
    cal, corr = scene_map()
    later = cal.model_copy(update={"created": "2031-01-01T00:00:00+00:00", "source": "again"})
    assert later.created != cal.created and later != cal
    a = triangulate(corr, cal)
    b = triangulate(corr, later, "ray-plane")
    assert ray_cache_entries() == 1
    assert Triangulator(later).tables is Triangulator(cal).tables
    assert len(a) > 10_000 and len(b) > 10_000


def test_the_cache_stays_bounded_and_keeps_the_most_recent(fresh_cache):
    cal, corr = scene_map()
    cals = [cal.model_copy(update={"projector": cal.projector.model_copy(update={"fx": 380.0 + i})})
            for i in range(5)]
    sizes = []
    for c in cals:
        triangulate(corr, c)
        sizes.append(ray_cache_entries())
    assert sizes == [1, 2] + [RAY_CACHE_SIZE] * 3 and RAY_CACHE_SIZE == 2
    t3, t4 = Triangulator(cals[3]).tables, Triangulator(cals[4]).tables  # both hits
    assert Triangulator(cals[4]).tables is t4 and ray_cache_entries() == 2
    t0 = Triangulator(cals[0]).tables  # evicted long ago: rebuilt, and 3 goes
    assert ray_cache_entries() == RAY_CACHE_SIZE
    assert Triangulator(cals[4]).tables is t4 and Triangulator(cals[0]).tables is t0
    assert Triangulator(cals[3]).tables is not t3
    # tables differ where the numbers differ
    assert not np.array_equal(Triangulator(cals[1]).tables.proj, Triangulator(cals[2]).tables.proj)


def test_the_capture_plan_cache_keeps_the_two_latest_sequences(monkeypatch):
    """Each plan holds its sequence (45 MB for Gray code at 1280x800): a process scanning
    again and again must not keep nine of them (the soak bench grew 43 MB a view)."""
    from scanner import sync

    monkeypatch.setattr(sync, "_plans", {})
    seqs = [GrayCodeCodec().generate((16 + i, 8)) for i in range(5)]
    plans = [sync.capture_plan(s) for s in seqs]
    assert sync.PLAN_CACHE_SIZE == 2 and set(sync._plans) == {id(s) for s in seqs[-2:]}
    assert sync.capture_plan(seqs[-1]) is plans[-1] and sync.capture_plan(seqs[-2]) is plans[-2]
    assert sync.capture_plan(seqs[0]) is not plans[0]  # rebuilt, and seqs[-2] goes
    assert set(sync._plans) == {id(seqs[-1]), id(seqs[0])}
