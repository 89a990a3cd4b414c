"""The five real captures of ../shared/data/procam-kamino410 against OpenCV's decode."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from scanner.codecs import GrayCodeCodec
from scanner.types import CaptureStack

from .conftest import require_shared

PROJECTOR = (1024, 768)


def load_capture(root, n: int, codec: GrayCodeCodec) -> CaptureStack:
    """Frames 00-19 column pairs, 20-39 row pairs, 40 white, 41 black (README.txt)."""
    d = root / "sample_data" / f"capture_{n}"
    imgs = [cv2.imread(str(d / f"graycode_{i:02d}.png"), cv2.IMREAD_GRAYSCALE) for i in range(42)]
    order = [40, 41] + list(range(40))
    return CaptureStack(np.stack([imgs[i] for i in order]), codec.pattern_names(PROJECTOR))


@pytest.fixture(scope="module")
def data():
    root = require_shared("procam-kamino410")
    return root, np.load(root / "derived" / "opencv_getProjPixel_projcoords.npz")


def test_our_patterns_are_the_projected_ones(data):
    root, _ = data
    seq = GrayCodeCodec().generate(PROJECTOR)
    for i in range(40):
        img = cv2.imread(str(root / "sample_data" / "graycode_pattern" / f"pattern_{i:02d}.png"),
                         cv2.IMREAD_GRAYSCALE)
        np.testing.assert_array_equal(img, seq.images[2 + i], err_msg=f"pattern {i}")


@pytest.mark.parametrize("n", range(5))
def test_opencv_rule_matches_opencv_maps(data, n):
    root, ref = data
    codec = GrayCodeCodec(rule="opencv", shadow_threshold=40, bit_threshold=5)
    corr = codec.decode(load_capture(root, n, codec), PROJECTOR)
    rx, ry = ref[f"capture_{n}_proj_x"], ref[f"capture_{n}_proj_y"]
    ref_valid = rx >= 0
    u = np.where(corr.valid, corr.u, -1)
    v = np.where(corr.valid, corr.v, -1)
    agree = (ref_valid == corr.valid) & (~ref_valid | ((u == rx) & (v == ry)))
    print(f"capture {n}: valid {corr.valid.sum()} (OpenCV {ref_valid.sum()}), agree {agree.mean():.6f}")
    assert agree.mean() >= 0.999


def test_robust_rule_keeps_more_real_pixels(data):
    root, ref = data
    codec = GrayCodeCodec()
    corr = codec.decode(load_capture(root, 0, codec), PROJECTOR)
    rx, ry = ref["capture_0_proj_x"], ref["capture_0_proj_y"]
    both = corr.valid & (rx >= 0)
    assert corr.valid.sum() > 1.15 * (rx >= 0).sum()
    # where both decode, they agree (OpenCV's pixels have no ambiguous bit)
    assert (corr.u[both] == rx[both]).mean() > 0.999 and (corr.v[both] == ry[both]).mean() > 0.999
