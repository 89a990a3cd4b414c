"""Plain Gray code decoded and triangulated in one pass (``GrayCodeCodec.decode_points``)
gives the cloud of decoding then triangulating: same pixels, points, colours, gaps and
confidences, for both reliability rules and both methods; ``ScanPipeline.decode_view``
takes that pass where it can and the two steps elsewhere."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import kernels, point_buffers
from scanner.codecs import GrayCodeCodec
from scanner.codecs.graycode import GrayCodeDecoder
from scanner.config import TriangulationConfig
from scanner.controller import capture_frames
from scanner.errors import ConfigError
from scanner.pipeline import ScanPipeline
from scanner.point_buffers import OutputPool, PointBuffers
from scanner.rig import build_rig
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack
from scanner.warmup import tiny_rig


@pytest.fixture(scope="module")
def tiny():
    """The default sim rig's 44 frames with a 320x256 camera, and its calibration."""
    config = tiny_rig({"kind": "graycode"})
    codec = GrayCodeCodec()
    with build_rig(config) as rig:
        size = rig.projector.size_wh
        seq = codec.generate(size)
        rig.projector.load(seq)
        stack = capture_frames(rig, seq, config.scan.timeouts)
        calibration = rig.calibration()
    return stack, tuple(size), calibration


def assert_same_cloud(fused, two_step) -> None:
    assert len(fused) == len(two_step) > 0
    np.testing.assert_array_equal(fused.pixels, two_step.pixels)
    np.testing.assert_array_equal(fused.colors, two_step.colors)
    np.testing.assert_array_equal(fused.confidence, two_step.confidence)
    np.testing.assert_allclose(fused.points, two_step.points, rtol=1e-6, atol=0)
    np.testing.assert_allclose(fused.gaps, two_step.gaps, rtol=1e-6, atol=1e-7)


THRESHOLDS = {"shadow_threshold": 40.5, "shadow_threshold_rel": 0.3, "bit_threshold_rel": 0.3}


@pytest.mark.parametrize("method, params", [
    (method, params) for method in ("ray-ray", "ray-plane")
    for params in ({"rule": "robust"}, {"rule": "opencv"}, THRESHOLDS)] + [
    ("ray-plane", {"rows": False})])
def test_one_pass_equals_decode_then_triangulate(tiny, method, params):
    stack, size, calibration = tiny
    codec = GrayCodeCodec(**params)
    frames = stack.frames if codec.config.rows else stack.frames[:len(codec.pattern_names(size))]
    stack = CaptureStack(frames, codec.pattern_names(size))
    tri = Triangulator(calibration, method, 1.5)
    corr = codec.decode(stack, size)
    done = codec.decode_points(stack, size, tri)
    assert done.shape == corr.shape and done.coverage == corr.coverage
    assert_same_cloud(done.cloud, tri(corr))


def test_one_pass_rounds_as_opencv_where_arithmetic_would_not(tiny, monkeypatch):
    """The thresholds' products looked up in OpenCV's own tables (the kernel's fallback
    where its float64 arithmetic would not give them) decode the same."""
    stack, size, calibration = tiny
    codec = GrayCodeCodec(**THRESHOLDS)
    tri = Triangulator(calibration, "ray-ray", 1.5)
    expected = tri(codec.decode(stack, size))
    monkeypatch.setattr(kernels, "_exact_scaling", lambda rel, lut: False)
    assert_same_cloud(codec.decode_points(stack, size, tri).cloud, expected)


def test_one_pass_keeps_the_colour_of_colour_frames(tiny):
    stack, size, calibration = tiny
    rgb = stack.frames[..., None] * np.array([1.0, 0.8, 0.5])  # a tinted scene, RGB 8-bit
    colour = CaptureStack(rgb.astype(np.uint8), stack.pattern_names)
    codec = GrayCodeCodec()
    tri = Triangulator(calibration, "ray-ray", 1.5)
    done = codec.decode_points(colour, size, tri)
    assert_same_cloud(done.cloud, tri(codec.decode(colour, size)))
    assert (done.cloud.colors[:, 2] < done.cloud.colors[:, 0]).mean() > 0.9


def test_one_pass_refuses_another_projector_calibration(tiny):
    stack, size, calibration = tiny
    other = calibration.model_copy(update={"projector": calibration.projector.model_copy(
        update={"size_wh": (size[0] // 2, size[1] // 2)})})
    with pytest.raises(ConfigError, match="projector"):
        GrayCodeCodec().decode_points(stack, size, Triangulator(other, "ray-ray", 1.5))


def test_one_pass_refuses_tables_it_would_misread(tiny, monkeypatch):
    """The pass reads the projector tables' float32 pairs as float64 and its codes in
    16-bit lanes: float64 tables and codes beyond 2**15 are refused, not misread."""
    stack, size, calibration = tiny
    seen = []
    real = kernels.gray_points
    monkeypatch.setattr(kernels, "gray_points", lambda *a: seen.append(a) or real(*a))
    GrayCodeCodec().decode_points(stack, size, Triangulator(calibration, "ray-ray", 1.5))
    args = list(seen[0])
    for k, value, words in ((9, args[9].astype(np.float64), "do not fit"),
                            (10, args[10].astype(np.float64), "do not fit"),
                            (4, np.array([2**15 + 1, 8]), "code sizes")):
        bad = list(args)
        bad[k] = value
        with pytest.raises(ValueError, match=words):
            real(*bad)


@pytest.mark.parametrize("method", ["ray-ray", "ray-plane"])
def test_decode_view_takes_the_one_pass_and_gives_the_two_step_view(tiny, method):
    stack, size, calibration = tiny
    pipeline = ScanPipeline.for_scan(calibration, TriangulationConfig(method=method))
    codec = GrayCodeCodec()
    fused = pipeline.decode_view(3, 0.5, codec, stack, size, {"capture_s": 1.0, "fused_s": 9.0})
    two_step = pipeline.view(3, 0.5, codec.decode(stack, size))
    assert fused.timings["fused_s"] == fused.timings["decode_s"] > 0
    assert fused.timings["triangulate_s"] == 0.0 and fused.timings["capture_s"] == 1.0
    assert "normals_s" in fused.timings and "fused_s" not in two_step.timings
    assert fused.coverage == two_step.coverage and fused.camera_shape == stack.shape
    assert_same_cloud(fused.cloud, two_step.cloud)
    np.testing.assert_allclose(fused.cloud.normals, two_step.cloud.normals, atol=1e-5)
    edges = pipeline.decode_view(3, 0.5, GrayCodeCodec(edges=True), stack, size,
                                 {"fused_s": 9.0})  # no one-pass decode: the two steps
    assert "fused_s" not in edges.timings and edges.timings["triangulate_s"] > 0


def test_one_pass_writes_broken_runs_as_the_two_steps(tiny):
    """Pixels kept in short runs (salt noise in a bit pair breaks the surfaces up) are
    written point by point, long runs by whole slices: both give the two steps' cloud."""
    stack, size, calibration = tiny
    frames = stack.frames.copy()
    rng = np.random.default_rng(3)
    salt = rng.random(frames.shape[1:]) < 0.04
    frames[10][salt], frames[11][salt] = 128, 128  # no contrast there: unreliable, not kept
    noisy = CaptureStack(frames, stack.pattern_names)
    codec = GrayCodeCodec()
    tri = Triangulator(calibration, "ray-ray", 1.5)
    done = codec.decode_points(noisy, size, tri)
    assert_same_cloud(done.cloud, tri(codec.decode(noisy, size)))
    kept = np.zeros(stack.shape, np.int8)
    kept.ravel()[done.cloud.pixels] = 1
    edges = np.diff(np.pad(kept, ((0, 0), (1, 1))), axis=1)
    lengths = np.flatnonzero(edges.ravel() == -1) - np.flatnonzero(edges.ravel() == 1)
    assert (lengths < kernels.RUN).sum() > 5000 and (lengths >= kernels.RUN).sum() > 300


def test_one_pass_fills_prepared_outputs_as_fresh_ones(tiny):
    """Outputs mapped ahead (``point_buffers``) hold the fresh pass's cloud bit for bit,
    trimmed in place to it; outputs of another size are refused."""
    stack, size, calibration = tiny
    codec = GrayCodeCodec()
    tri = Triangulator(calibration, "ray-ray", 1.5)
    n = stack.shape[0] * stack.shape[1]
    decoder = GrayCodeDecoder(codec, size, stack.shape)
    fresh = decoder.decode_points(stack.frames, stack.frames[0], tri, PointBuffers.empty(n)).cloud
    buffers = PointBuffers.mapped(n)
    done = GrayCodeDecoder(codec, size, stack.shape).decode_points(stack.frames, stack.frames[0],
                                                                   tri, buffers)
    cloud = done.cloud
    assert cloud.points is buffers.points and cloud.confidence is buffers.confidence
    assert buffers.size == len(cloud) == len(fresh) > n // 4  # trimmed to the points
    for name in ("points", "colors", "pixels", "gaps", "confidence"):
        np.testing.assert_array_equal(getattr(cloud, name), getattr(fresh, name))
    assert_same_cloud(cloud, tri(codec.decode(stack, size)))
    with pytest.raises(ValueError, match="outputs for"):
        GrayCodeDecoder(codec, size, stack.shape).decode_points(
            stack.frames, stack.frames[0], tri, PointBuffers.empty(n - 1))


def test_output_pool_hands_each_prepared_set_over_once():
    pool = OutputPool()
    assert pool.take(1000) is None
    pool.prepare(1000)
    first = pool._thread
    pool.prepare(1000)  # one is on its way, or ready: no second
    assert pool._thread in (first, None)
    got = pool.take(1000)
    assert got is not None and got.size == 1000 and got.points.shape == (1000, 3)
    assert pool.take(1000) is None  # given once
    pool.prepare(1000)
    assert pool.take(999) is None and pool.take(1000) is None  # another size: dropped
    pool.prepare(1000)
    pool.release()
    assert pool.take(1000) is None
    pool.prepare(500)
    pool.prepare(1000)  # another size asked while one is under way: that one replaces it
    assert pool.take(1000).size == 1000


def test_output_pool_survives_a_failed_mapping_and_buffers_are_checked(monkeypatch):
    """A set that cannot be mapped (no memory) leaves nothing prepared, no traceback, and
    the pool prepares again afterwards; arrays that do not fit the pass are refused."""
    pool = OutputPool()

    def no_memory(size):
        raise MemoryError

    monkeypatch.setattr(PointBuffers, "mapped", staticmethod(no_memory))
    pool.prepare(100)
    assert pool.take(100) is None
    monkeypatch.undo()
    pool.prepare(100)
    assert pool.take(100).size == 100
    ok = PointBuffers.empty(10)
    with pytest.raises(ValueError, match="PointBuffers"):
        PointBuffers(ok.points[:9].copy(), ok.colors, ok.pixels, ok.gaps, ok.confidence)
    with pytest.raises(ValueError, match="owning"):
        PointBuffers(np.empty((20, 3), np.float32)[:10], ok.colors, ok.pixels, ok.gaps, ok.confidence)


class RecordingPool(OutputPool):
    def __init__(self) -> None:
        super().__init__()
        self.given: list = []

    def take(self, size):
        out = super().take(size)
        self.given.append(out)
        return out


def test_decode_view_maps_the_next_views_outputs_ahead(tiny, monkeypatch):
    """decode_view prepares the next view's outputs after a one-pass view; the next view
    is written into them, its cloud bit for bit the first one's; merge drops the set."""
    stack, size, calibration = tiny
    pool = RecordingPool()
    monkeypatch.setattr(point_buffers, "POOL", pool)
    pipeline = ScanPipeline.for_scan(calibration, TriangulationConfig())
    codec = GrayCodeCodec()
    first = pipeline.decode_view(0, 0.0, codec, stack, size)
    second = pipeline.decode_view(1, 0.0, codec, stack, size)
    assert pool.given[0] is None and pool.given[1] is not None
    assert second.cloud.points is pool.given[1].points
    assert second.cloud.pixels is pool.given[1].pixels
    for name in ("points", "colors", "pixels", "gaps", "confidence", "normals"):
        np.testing.assert_array_equal(getattr(second.cloud, name), getattr(first.cloud, name))
    assert_same_cloud(second.cloud, pipeline.view(1, 0.0, codec.decode(stack, size)).cloud)
    pipeline.merge([first, second])
    assert pool.take(stack.shape[0] * stack.shape[1]) is None
    pipeline.decode_view(2, 0.0, codec, stack, size, more_views=False)  # a scan's last view
    pool.wait()
    assert pool._ready is None and pool._thread is None  # nothing mapped for no next view
