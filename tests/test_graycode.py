"""Gray code: generate/decode round trips, the robust boundary rule, incremental decode."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanner.codecs import GrayCodeCodec, gray_bits, gray_to_binary
from scanner.types import CaptureStack


def ideal_stack(codec: GrayCodeCodec, size_wh) -> CaptureStack:
    """A camera that sees the projector image pixel for pixel, with good contrast."""
    seq = codec.generate(size_wh)
    frames = (seq.images.astype(np.float32) * 0.7 + 20).astype(np.uint8)
    return CaptureStack(frames, seq.names)


@settings(max_examples=25, deadline=None)
@given(w=st.integers(2, 1500), h=st.integers(2, 300))
def test_round_trip_any_projector_size(w, h):
    codec = GrayCodeCodec()
    corr = codec.decode(ideal_stack(codec, (w, h)), (w, h))
    assert corr.valid.all()
    np.testing.assert_array_equal(corr.u, np.broadcast_to(np.arange(w), (h, w)))
    np.testing.assert_array_equal(corr.v, np.broadcast_to(np.arange(h)[:, None], (h, w)))


def test_pattern_count_and_codes():
    codec = GrayCodeCodec()
    seq = codec.generate((1280, 800))
    assert len(seq) == 2 + 2 * (11 + 10) == 44
    assert gray_bits(1280) == 11 and gray_bits(1024) == 10 and gray_bits(768) == 10
    n = np.arange(4096, dtype=np.uint16)
    np.testing.assert_array_equal(gray_to_binary(n ^ (n >> 1)), n)
    # adjacent columns differ in exactly one pattern bit (the Gray property)
    cols = seq.images[2:24:2, 0, :].astype(bool)
    flips = (cols[:, 1:] != cols[:, :-1]).sum(axis=0)
    assert (flips == 1).all()


def _one_ambiguous_bit(col_code_bit: int):
    """Frames of a 64x1 projector seen 1:1 where one pair of frames is made ambiguous."""
    codec = GrayCodeCodec(rows=False)
    stack = ideal_stack(codec, (64, 1))
    frames = stack.frames.copy()
    return codec, stack, frames


def test_robust_rule_keeps_boundary_pixels_and_opencv_rule_drops_them():
    codec, stack, frames = _one_ambiguous_bit(0)
    # column 5 -> 6: gray(5)=0b111, gray(6)=0b101 differ in bit 1 (pattern index k = nbits-1-1)
    nbits = gray_bits(64)
    k = nbits - 1 - 1
    pat, inv = 2 + 2 * k, 3 + 2 * k
    frames[[pat, inv], 0, 5] = 100  # pixel 5 straddles columns 5 and 6: no contrast in bit 1
    amb = CaptureStack(frames, stack.pattern_names)
    robust = codec.decode(amb, (64, 1))
    assert robust.valid[0, 5] and abs(robust.u[0, 5] - 5.5) <= 0.5
    strict = GrayCodeCodec(rows=False, rule="opencv").decode(amb, (64, 1))
    assert not strict.valid[0, 5]
    # the same ambiguity at column 20 is no stripe boundary of that bit: rejected
    frames2 = stack.frames.copy()
    frames2[[pat, inv], 0, 20] = 100
    far = codec.decode(CaptureStack(frames2, stack.pattern_names), (64, 1))
    assert not far.valid[0, 20]
    assert far.valid[0, 19] and far.u[0, 19] == 19


def test_shadow_threshold_rejects_unlit_pixels():
    codec = GrayCodeCodec()
    stack = ideal_stack(codec, (32, 16))
    frames = stack.frames.copy()
    frames[:, 4:8, 4:8] = 12  # no projector light reaches these pixels
    corr = codec.decode(CaptureStack(frames, stack.pattern_names), (32, 16))
    assert not corr.valid[4:8, 4:8].any()
    assert corr.valid.sum() == 32 * 16 - 16


def test_incremental_decode_in_any_order_equals_batch():
    codec = GrayCodeCodec()
    rng = np.random.default_rng(4)
    stack = ideal_stack(codec, (200, 120))
    noisy = np.clip(stack.frames + rng.normal(0, 6, stack.frames.shape), 0, 255).astype(np.uint8)
    stack = CaptureStack(noisy, stack.pattern_names)
    batch = codec.decode(stack, (200, 120))
    dec = codec.decoder((200, 120), stack.shape)
    for i in rng.permutation(len(stack.pattern_names)):
        dec.feed(int(i), stack.frames[i])
    inc = dec.result()
    np.testing.assert_array_equal(inc.valid, batch.valid)
    np.testing.assert_array_equal(inc.u[inc.valid], batch.u[batch.valid])
    np.testing.assert_array_equal(inc.v[inc.valid], batch.v[batch.valid])


def test_codec_parameters_have_one_source():
    """The rig file's codec section, the Python API and session.json share one model."""
    from scanner.codecs import GrayCodeConfig, make_codec
    from scanner.config import ScanPlan

    assert GrayCodeCodec.Config is GrayCodeConfig
    assert make_codec(GrayCodeConfig().model_dump()) == GrayCodeCodec()
    assert ScanPlan().codec == GrayCodeCodec().config  # the plan's default is the codec's
    codec = GrayCodeCodec(rule="opencv", bit_threshold=7)
    assert make_codec(codec.params()) == codec and codec.params()["kind"] == "graycode"
    with pytest.raises(ValueError, match="bit_threshold"):
        GrayCodeCodec(bit_threshold=-1)
