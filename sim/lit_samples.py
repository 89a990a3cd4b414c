"""The projector lookup of a view's lit sub-samples only.

Most camera sub-samples of a view see no projector light (they miss every body, lie in
shadow or off the pattern), yet a lookup of the emission at every sub-sample costs a
full-size cv2.remap per frame. Per view the lit ones are listed once, in pixel order
(each pixel's s x s sub-samples row by row, pixels row by row), with their projector
coordinates and gains; per frame cv2.remap looks up just those. cv2.remap computes each
output element from its own map entry alone, so these values are bit-identical to the
full lookup's (the tests check it); the compact maps are rows of a width that is a
multiple of every SIMD width, so no element goes through a scalar tail.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

ROW = 1024  # lookups per row of the compact maps (cv2.remap takes fewer than 32767 a side)
UNLIT = np.float32(-1e4)  # the casts' map value of an unlit sample (cv2.remap gives 0 there)


@dataclass(frozen=True)
class LitSamples:
    """The lit sub-samples of a view, in pixel order."""

    map_u: np.ndarray  # (m, ROW) float32 projector x, UNLIT after the last one
    map_v: np.ndarray
    gain: np.ndarray  # (n,) float32 DN per unit projector emission
    row_start: np.ndarray  # (h + 1,) int64: index of each pixel row's first lit sample
    count: int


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
    return LitSamples(mu.reshape(m, ROW), mv.reshape(m, ROW),
                      np.ascontiguousarray(gain.reshape(-1)[index], np.float32), row_start, n)


def lookup(emission: np.ndarray, samples: LitSamples) -> np.ndarray:
    """The emission ((Hp, Wp) or (Hp, Wp, 3) float32) bilinearly at each lit sample, as
    cv2.remap looks it up at the full maps: (n,) or (n, 3) float32."""
    channels = emission.shape[2:]
    if samples.count == 0:
        return np.zeros((0, *channels), np.float32)
    out = cv2.remap(emission, samples.map_u, samples.map_v, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape(-1, *channels)[:samples.count]
