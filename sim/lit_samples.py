"""The projector lookup of a view's lit sub-samples only.

Most camera sub-samples of a view see no projector light (they miss every body, lie in
shadow or off the pattern), yet a lookup of the emission at every sub-sample costs a
full-size cv2.remap per frame. Per view the lit ones are listed once, in pixel order
(each pixel's s x s sub-samples row by row, pixels row by row), with their projector
coordinates and gains; per frame cv2.remap looks up just those. cv2.remap computes each
output element from its own map entry alone, so these values are bit-identical to the
full lookup's (the tests check it); the compact maps are rows of a width that is a
multiple of every SIMD width, so no element goes through a scalar tail.
The signal of a view's pixels comes from sim.sensor's fused kernels; where few pixels
have a lit sample, the pixels without one are the same in every frame of an exposure:
that plane is kept per view and exposure, and per frame only the lit pixels are computed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from . import sensor

ROW = 1024  # lookups per row of the compact maps (cv2.remap takes fewer than 32767 a side)
BLOCK_ROWS = 32_000  # rows of the compact maps per cv2.remap call (the same limit)
UNLIT = np.float32(-1e4)  # the casts' map value of an unlit sample (cv2.remap gives 0 there)
SPARSE = 0.5  # below this fraction of pixels with a lit sample, only those are computed per frame
BASES = 8  # unlit planes kept per view (one per exposure scale and ambient colour)


@dataclass(frozen=True)
class LitSamples:
    """The lit sub-samples of a view, in pixel order."""

    map_u: np.ndarray  # (m, ROW) float32 projector x, UNLIT after the last one
    map_v: np.ndarray
    gain: np.ndarray  # (n,) float32 DN per unit projector emission
    row_start: np.ndarray  # (h + 1,) int64: index of each pixel row's first lit sample
    count: int
    pixels: np.ndarray  # (p,) int64 flat index of each pixel with a lit sample
    starts: np.ndarray  # (p,) int64 index of its first lit sample
    bases: dict = field(default_factory=dict, compare=False, repr=False)  # the unlit planes


def lit_samples(lit: np.ndarray, map_u: np.ndarray, map_v: np.ndarray, gain: np.ndarray,
                s: int) -> LitSamples:
    """The lit samples of a cast's (h*s, w*s) planes (``lit`` bool, maps and gain
    float32), listed in pixel order."""
    hs, ws = lit.shape
    h, w = hs // s, ws // s
    pos = np.flatnonzero(lit.reshape(h, s, w, s).transpose(0, 2, 1, 3))  # pixel-order positions
    j = pos % s
    i = (pos // s) % s
    x = (pos // (s * s)) % w
    y = pos // (s * s * w)
    index = (y * s + i) * ws + x * s + j  # the sample's position in the planes
    n = int(index.size)
    m = max(1, -(-n // ROW))
    mu = np.full(m * ROW, UNLIT, np.float32)
    mv = np.full(m * ROW, UNLIT, np.float32)
    mu[:n] = map_u.reshape(-1)[index]
    mv[:n] = map_v.reshape(-1)[index]
    row_start = np.zeros(h + 1, np.int64)
    np.cumsum(lit.reshape(h, s * ws).sum(axis=1), out=row_start[1:])
    per_pixel = lit.reshape(h, s, w, s).sum(axis=(1, 3)).reshape(-1)
    pixels = np.flatnonzero(per_pixel)
    starts = (np.cumsum(per_pixel) - per_pixel)[pixels]
    return LitSamples(mu.reshape(m, ROW), mv.reshape(m, ROW),
                      np.ascontiguousarray(gain.reshape(-1)[index], np.float32), row_start, n,
                      pixels.astype(np.int64), starts.astype(np.int64))


def lookup(emission: np.ndarray, samples: LitSamples) -> np.ndarray:
    """The emission ((Hp, Wp) or (Hp, Wp, 3) float32) bilinearly at each lit sample, as
    cv2.remap looks it up at the full maps: (n,) or (n, 3) float32."""
    channels = emission.shape[2:]
    if samples.count == 0:
        return np.zeros((0, *channels), np.float32)
    blocks = [cv2.remap(emission, samples.map_u[r:r + BLOCK_ROWS], samples.map_v[r:r + BLOCK_ROWS],
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
              for r in range(0, samples.map_u.shape[0], BLOCK_ROWS)]  # large cameras: several calls
    out = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
    return out.reshape(-1, *channels)[:samples.count]


def _base(samples: LitSamples, key: tuple, make) -> np.ndarray:
    """The view's plane of every pixel as if unlit (right where no sample is lit), per key."""
    plane = samples.bases.get(key)
    if plane is None:
        if len(samples.bases) >= BASES:
            samples.bases.clear()
        plane = samples.bases[key] = make()
    return plane


def grey_signal(samples: LitSamples, emission: np.ndarray, lit: np.ndarray, ambient: np.ndarray,
                scale: float, s: int) -> np.ndarray:
    """(h, w) float32 pixel signal of a one-plane emission (sim.sensor.lit_signal): where
    few pixels have a lit sample, the view's unlit plane with just those computed."""
    light = lookup(emission, samples)
    if samples.pixels.size > SPARSE * (lit.size // (s * s)):
        return sensor.lit_signal(lit, light, samples.gain, ambient, samples.row_start, scale, s)
    dark = np.zeros(samples.count, np.float32)
    out = _base(samples, ("grey", float(scale)), lambda: sensor.lit_signal(
        lit, dark, samples.gain, ambient, samples.row_start, scale, s)).copy()
    sensor.lit_signal_pixels(lit, light, samples.gain, ambient, samples.pixels, samples.starts,
                             scale, s, out)
    return out


def rgb_signal(samples: LitSamples, emission: np.ndarray, lit: np.ndarray, ambient: np.ndarray,
               ambient_rgb: np.ndarray, scale: float, s: int) -> np.ndarray:
    """(h, w, 3) float32 pixel signal of a three-plane emission (sim.sensor.lit_signal_rgb),
    as ``grey_signal``."""
    light = lookup(emission, samples)
    if samples.pixels.size > SPARSE * (lit.size // (s * s)):
        return sensor.lit_signal_rgb(lit, light, samples.gain, ambient, ambient_rgb,
                                     samples.row_start, scale, s)
    dark = np.zeros((samples.count, 3), np.float32)
    key = ("rgb", float(scale), np.asarray(ambient_rgb, np.float32).tobytes())
    out = _base(samples, key, lambda: sensor.lit_signal_rgb(
        lit, dark, samples.gain, ambient, ambient_rgb, samples.row_start, scale, s)).copy()
    sensor.lit_signal_rgb_pixels(lit, light, samples.gain, ambient, ambient_rgb, samples.pixels,
                                 samples.starts, scale, s, out)
    return out


def warm() -> None:
    """Compile the fused render kernels for every array layout a render passes them (both
    ways of computing a frame, grey and RGB, one and 2x2 sub-samples, the tints and levels
    of a colour camera of one-plane and three-plane signal): ``scanner.warmup`` calls it,
    so set-up compiles them (a tiny scan's desk view takes only the every-pixel way)."""
    global SPARSE
    rng = np.random.default_rng(0)
    keep = SPARSE
    try:
        for s in (1, 2):
            lit = rng.random((4 * s, 6 * s)) < 0.5
            mu = np.where(lit, 1.5, UNLIT).astype(np.float32)
            samples = lit_samples(lit, mu, mu, np.ones(lit.shape, np.float32), s)
            ambient = np.ones(lit.shape, np.float32)
            for SPARSE in (0.0, 1.1):
                grey_signal(samples, np.ones((3, 3), np.float32), lit, ambient, 1.0, s)
                rgb = rgb_signal(samples, np.ones((3, 3, 3), np.float32), lit, ambient,
                                 np.ones(3, np.float32), 1.0, s)
        z = np.zeros(rgb.shape, np.float32)
        for signal in (rgb, rgb[:, :, 0].copy()):
            sensor.tinted_levels(signal, np.ones(rgb.shape, np.float32), z, 1.0, 1e4, 1.0)
    finally:
        SPARSE = keep
