"""The sim's fused render path (the lit samples' lookup, sim.sensor.lit_signal, the
emission cache) gives the same frames, bit for bit, as the full planes' numpy/cv2 path it
replaces, on grey, colour, Bayer, 12-bit and one-sample cameras, odd and even widths."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from scanner import load_rig
from scanner.codecs.base import make_codec
from scanner.config import RigConfig
from sim import emission_cache, sensor
from sim import lit_samples as lit_samples_module
from sim.lit_samples import lit_samples, lookup
from sim.world import SimWorld

from .conftest import CONFIGS


def small_rig(name: str, width: int, **camera) -> RigConfig:
    """A shipped rig with its camera scaled to ``width`` pixels (same field of view), an
    odd height, and camera settings changed."""
    data = load_rig(CONFIGS / name).model_dump(mode="json")
    cam = data["cameras"]["camera"]
    lens = cam["lens"]
    k = width / lens["size_wh"][0]
    lens.update(size_wh=[width, int(lens["size_wh"][1] * k) | 1], fx=lens["fx"] * k,
                fy=lens["fy"] * k, cx=lens["cx"] * k, cy=lens["cy"] * k)
    cam.update(camera)
    return RigConfig.model_validate(data)


CASES = [  # rig, camera width, camera settings, table angle (rad), exposure scale
    ("sim-rig.yaml", 203, {}, 0.0, 1.0),
    ("sim-rig.yaml", 200, {}, 0.0, 0.37),
    ("sim-turntable.yaml", 317, {}, 0.8, 1.0),
    ("sim-turntable-glossy.yaml", 160, {}, 2.0, 1.0),
    ("sim-rig.yaml", 205, {"supersampling": 1}, 0.0, 1.0),
    ("sim-rig.yaml", 211, {"bit_depth": 12}, 0.0, 1.3),
    ("sim-rig-colorgray.yaml", 203, {}, 0.0, 1.0),
    ("sim-rig-salvi1998.yaml", 161, {}, 0.0, 0.8),
    ("sim-rig-colorgray.yaml", 150, {"bayer": "RGGB"}, 0.0, 1.0),
    ("sim-rig-colorgray.yaml", 130, {"bit_depth": 12}, 0.0, 1.0),
    ("sim-rig-bcsl.yaml", 141, {}, 0.0, 1.0),
]


@pytest.mark.parametrize("name,width,camera,angle,scale", CASES)
def test_fused_frames_are_bit_identical(name, width, camera, angle, scale, monkeypatch):
    cfg = small_rig(name, width, **camera)
    world = SimWorld(cfg)
    world.set_turntable_angle(angle)
    world.exposure_scale = scale
    eye = world.eye()
    seq = make_codec(cfg.scan.codec.model_dump(mode="json")).generate(world.projector_lens.size_wh)
    picks = list(seq.images[np.linspace(0, len(seq.images) - 1, 4).astype(int)])
    shape = picks[0].shape
    picks += [np.full(shape, 255, np.uint8), np.zeros(shape, np.uint8),
              np.full(shape[:2], 200, np.uint8)]  # grey light (a colour camera: one plane or three)
    lit = None
    for pattern in picks:
        world.set_pattern(pattern)
        cast = world._view(eye)
        assert cast.lit_samples is not None and cast.lit_samples.count == int(cast.lit.sum())
        lit = cast.lit.mean()
        tints = world._tints(eye) if eye.cfg.color else None
        fresh = world._emission_of(pattern)
        assert np.array_equal(world._emission, fresh)  # the cached emission
        signal = world._rgb_signal if fresh.ndim == 3 else world._grey_signal
        old = signal(cast, fresh, eye, False)
        for sparse in (0.0, 1.1):  # every pixel computed; only those with a lit sample
            monkeypatch.setattr(lit_samples_module, "SPARSE", sparse)
            new = signal(cast, world._emission, eye, True)
            assert old.shape == new.shape and np.array_equal(old, new)
        a = world._expose(cast, fresh, np.random.default_rng(7), tints, eye, fused=False)
        b = world.render(np.random.default_rng(7))
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert 0.01 < lit < 0.99  # both lit and unlit samples were rendered
    world.exposure_scale = scale * 0.6  # another exposure: another unlit plane
    a = world._expose(cast, fresh, np.random.default_rng(8), tints, eye, fused=False)
    assert np.array_equal(a, world.render(np.random.default_rng(8)))


def test_lookup_matches_full_remap_at_borders():
    """The lit samples' lookup is cv2.remap's value at each lit sample, grey and RGB,
    also where the bilinear footprint leaves the emission."""
    rng = np.random.default_rng(3)
    hs, ws = 34, 50
    mu = rng.uniform(-2, 42, (hs, ws)).astype(np.float32)
    mv = rng.uniform(-2, 32, (hs, ws)).astype(np.float32)
    lit = rng.random((hs, ws)) < 0.6
    mu[~lit] = mv[~lit] = -1e4
    gain = rng.random((hs, ws), dtype=np.float32)
    samples = lit_samples(lit, mu, mv, gain, 2)
    order = np.arange(hs * ws).reshape(17, 2, 25, 2).transpose(0, 2, 1, 3).reshape(-1)
    order = order[lit.reshape(-1)[order]]  # the lit samples in pixel order
    assert np.array_equal(samples.gain, gain.reshape(-1)[order])
    assert samples.row_start[-1] == samples.count == lit.sum()
    for emission in (rng.random((30, 40), dtype=np.float32), rng.random((30, 40, 3), dtype=np.float32)):
        full = cv2.remap(emission, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        got = lookup(emission, samples)
        assert np.array_equal(got, full.reshape(-1, *emission.shape[2:])[order])
        assert np.count_nonzero(full.reshape(hs * ws, -1)[~lit.reshape(-1)]) == 0  # unlit: 0
        # maps of more rows than one cv2.remap call takes (32767 a side): several calls, same values
        ls = lit_samples_module
        small = dataclasses.replace(samples, map_u=samples.map_u.reshape(-1, 4), map_v=samples.map_v.reshape(-1, 4))
        keep = ls.BLOCK_ROWS
        try:
            ls.BLOCK_ROWS = 3
            assert small.map_u.shape[0] > 3 * ls.BLOCK_ROWS
            assert np.array_equal(lookup(emission, small), got)
        finally:
            ls.BLOCK_ROWS = keep


@pytest.mark.parametrize("s,width", [(2, 1), (2, 3), (2, 6), (2, 9), (2, 64), (1, 7)])
def test_lit_signal_matches_signal_and_area_resize(s, width):
    """lit_signal is sensor.signal then cv2.resize INTER_AREA, bit for bit: the 4-lane
    part and the scalar tail of cv2's sums, and the colour variant."""
    rng = np.random.default_rng(width)
    h = 5
    lit = rng.random((h * s, width * s)) < 0.5
    light = np.where(lit, rng.random(lit.shape, dtype=np.float32) * 3, 0).astype(np.float32)
    gain = np.where(lit, rng.random(lit.shape, dtype=np.float32) * 200, 0).astype(np.float32)
    ambient = (rng.random(lit.shape, dtype=np.float32) * 7).astype(np.float32)
    mu = np.where(lit, 1.0, -1e4).astype(np.float32)
    samples = lit_samples(lit, mu, mu, gain, s)
    order = np.arange(lit.size).reshape(h, s, width, s).transpose(0, 2, 1, 3).reshape(-1)
    order = order[lit.reshape(-1)[order]]
    want = sensor.signal(light, gain, ambient, 0.9)
    if s == 2:
        want = cv2.resize(want, (width, h), interpolation=cv2.INTER_AREA)
    got = sensor.lit_signal(lit, light.reshape(-1)[order], samples.gain, ambient, samples.row_start, 0.9, s)
    assert np.array_equal(got, want)
    rgb = np.where(lit[..., None], rng.random((*lit.shape, 3), dtype=np.float32), 0).astype(np.float32)
    tint = np.array([0.9, 0.7, 0.4], np.float32)
    want = sensor.signal_rgb(rgb, gain, ambient, tint, 1.1)
    if s == 2:
        want = cv2.resize(want, (width, h), interpolation=cv2.INTER_AREA)
    got = sensor.lit_signal_rgb(lit, rgb.reshape(-1, 3)[order], samples.gain, ambient, tint,
                                samples.row_start, 1.1, s)
    assert np.array_equal(got, want)


def test_emission_cache_hits_keys_and_bounds(monkeypatch):
    world = SimWorld(small_rig("sim-rig.yaml", 64))
    p = (np.arange(world.projector_lens.size_wh[0], dtype=np.uint8)[None]
         * np.ones((world.projector_lens.size_wh[1], 1), np.uint8))
    emission_cache.clear()
    first = world.emission(p)
    assert not first.flags.writeable and world.emission(p.copy()) is first  # by content
    assert np.array_equal(first, world._emission_of(p))
    other = p.copy()
    other[0, 0] ^= 1
    assert world.emission(other) is not first
    world.proj_cfg = world.proj_cfg.model_copy(update={"gamma": 1.8})  # other settings: not the same light
    brighter = world.emission(p)
    assert brighter is not first and brighter[1, 100] > first[1, 100]
    monkeypatch.setattr(emission_cache, "BUDGET_BYTES", 2 * first.nbytes)  # room for two
    world.emission(p ^ 2)  # a fourth: the least recently used two go
    assert world.emission(p) is brighter
    assert len(emission_cache._entries) == 2 and emission_cache._bytes == 2 * first.nbytes
    emission_cache.clear()


def renderer_work(cfg: RigConfig) -> int:
    """Bytes rendering a view of ``cfg`` takes beyond its frames: tracemalloc's peak, the
    emission cache emptied first (a fresh process's case)."""
    import tracemalloc

    seq = make_codec(cfg.scan.codec.model_dump(mode="json")).generate(cfg.projector.lens.size_wh)
    emission_cache.clear()
    rng = np.random.default_rng(0)
    tracemalloc.start()
    try:
        world = SimWorld(cfg)
        frames = []
        for img in seq.images:
            world.set_pattern(img)
            frames.append(world.render(rng))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
        emission_cache.clear()
    return peak - sum(f.nbytes for f in frames)


def test_memory_budget_covers_the_renderers_peak():
    """``scanner.memory_budget``'s sim terms cover what rendering a view takes, and each
    term's rate covers how that grows with the camera's supersamples and the projector's
    pixels (the terms were a fifth of it before: 32 bytes a supersample and 8 a
    projector pixel)."""
    from scanner.memory_budget import SIM_BYTES_PER_PROJECTOR_PIXEL, SIM_BYTES_PER_SAMPLE, SIM_FIXED_BYTES

    def with_projector(cfg: RigConfig, width: int) -> RigConfig:
        data = cfg.model_dump(mode="json")
        lens = data["projector"]["lens"]
        k = width / lens["size_wh"][0]
        lens.update(size_wh=[width, int(lens["size_wh"][1] * k)], fx=lens["fx"] * k,
                    fy=lens["fy"] * k, cx=lens["cx"] * k, cy=lens["cy"] * k)
        return RigConfig.model_validate(data)

    cases = [small_rig("sim-rig.yaml", 160), small_rig("sim-rig.yaml", 480),
             with_projector(small_rig("sim-rig.yaml", 160), 2560), small_rig("sim-rig-bcsl.yaml", 320)]
    renderer_work(cases[0])  # what a process allocates once (not a view's) out of the figures
    found = []
    for cfg in cases:
        (w, h), (pw, ph) = cfg.camera.lens.size_wh, cfg.projector.lens.size_wh
        samples, proj = w * h * cfg.camera.supersampling ** 2, pw * ph
        work = renderer_work(cfg)
        budget = SIM_BYTES_PER_SAMPLE * samples + SIM_BYTES_PER_PROJECTOR_PIXEL * proj + SIM_FIXED_BYTES
        print(f"{w}x{h} camera, {pw}x{ph} projector: renderer work {work / 1e6:.0f} MB, budget {budget / 1e6:.0f} MB")
        assert 0 < work <= budget
        found.append((samples, proj, work))
    (s0, p0, w0), (s1, _, w1), (_, p2, w2) = found[:3]
    assert w1 - w0 <= SIM_BYTES_PER_SAMPLE * (s1 - s0)  # measured 53 bytes a supersample
    assert w2 - w0 <= SIM_BYTES_PER_PROJECTOR_PIXEL * (p2 - p0)  # measured 40 a projector pixel
