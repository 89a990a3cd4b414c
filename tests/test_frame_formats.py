"""Frames of any depth and channels: (H, W) or (H, W, 3), uint8 or uint16, carried from
capture to the session's frames.npy (or the PNGs of earlier sessions) to decode. Gray code decodes the luminance; the texture keeps the
camera's colour and depth. Built here from the default sim view's grey frames."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanner.errors import SessionError
from scanner.frame_writer import FrameWriter
from scanner.frames import FrameFormat, check_image, color_rows, to_grey8
from scanner.session import SavedSession, SessionWriter, frame_store
from scanner.triangulation import triangulate
from scanner.types import CaptureStack


def _as_rgb(frames: np.ndarray, tint=(1.0, 1.0, 1.0)) -> np.ndarray:
    return np.clip(np.round(frames[..., None] * np.array(tint)), 0, 255).astype(np.uint8)


def test_grey_8bit_passes_through_without_a_copy(sim_capture):
    stack = sim_capture.stack
    white = stack.frames[0]
    assert stack.grey8() is stack and to_grey8(white) is white
    rows = color_rows(white)
    assert rows.shape == (white.size, 3) and np.shares_memory(rows, white)  # a view


def test_colour_and_16bit_stacks_decode_as_their_luminance(sim_capture):
    stack, codec, size = sim_capture.stack, sim_capture.codec, sim_capture.projector_size
    grey = codec.decode(stack, size)
    for frames in (_as_rgb(stack.frames), stack.frames.astype(np.uint16) * 257):
        other = codec.decode(CaptureStack(frames, stack.pattern_names), size)
        np.testing.assert_array_equal(other.valid, grey.valid)
        np.testing.assert_array_equal(other.u[grey.valid], grey.u[grey.valid])
        np.testing.assert_array_equal(other.v[grey.valid], grey.v[grey.valid])
        assert other.texture.shape == frames.shape[1:] and other.texture.dtype == frames.dtype


def test_frame_by_frame_decoder_takes_colour_and_keeps_it(sim_capture):
    stack, codec, size = sim_capture.stack, sim_capture.codec, sim_capture.projector_size
    rgb = _as_rgb(stack.frames, (1.0, 0.8, 0.55))
    dec = codec.decoder(size, stack.shape)
    for i in reversed(range(len(rgb))):  # any order
        dec.feed(i, rgb[i])
    corr = dec.result()
    grey = codec.decode(stack, size)
    assert corr.texture.shape == rgb.shape[1:]
    # a tinted image is darker, so a few more pixels fall under the shadow threshold
    assert abs(corr.coverage - grey.coverage) < 0.01
    cloud = triangulate(corr, sim_capture.calibration)
    c = cloud.colors.astype(int)
    lit = c[:, 0] > 60
    assert np.all(c[lit, 0] >= c[lit, 1]) and np.all(c[lit, 1] >= c[lit, 2])  # the tint survives
    assert np.mean(c[lit, 2] / c[lit, 0]) == pytest.approx(0.55, abs=0.02)


def _write_view(root, fmt, frames, names, layout: str, hand_over=None) -> SessionWriter:
    """A session with view 0's frames written through the frame writer, as a scan does
    (``layout`` npy: one frames.npy; png: one PNG a frame, the layout of earlier
    sessions); ``hand_over``: only that many frames, and the view left unfinished."""
    h, w = frames.shape[1:3]
    manifest = {"rig": {}, "calibration": {}, "codec": {}, "pattern_names": list(names),
                "camera_size_wh": [w, h], "projector_size_wh": [1280, 800],
                "frame_format": fmt.as_dict()}
    if layout == "npy":
        manifest["frame_store"] = frame_store(fmt, (h, w))
    writer = SessionWriter(root, manifest)
    out = FrameWriter(writer)
    out.begin(0, CaptureStack(frames, tuple(names)))
    for i in range(len(names) if hand_over is None else hand_over):
        out.frame(0, i)
    if hand_over is None:
        out.end(0)
        out.wait(0)
    out.close()
    writer.manifest["views"] = [{"index": 0, "angle_deg": 0.0}]
    writer.save()
    return writer


@pytest.mark.parametrize("layout", ["npy", "png"])
@pytest.mark.parametrize("fmt", [FrameFormat(3, "uint8"), FrameFormat(1, "uint16"), FrameFormat(3, "uint16")])
def test_session_frames_keep_their_depth_and_channels(sim_capture, tmp_path, fmt, layout):
    """Frames written to a session come back bit for bit, colour channels in order."""
    stack = sim_capture.stack
    names = stack.pattern_names[:3]
    frames = stack.frames[:3, :96, :128]
    if fmt.channels == 3:
        frames = _as_rgb(frames, (1.0, 0.7, 0.3))
    if fmt.dtype == "uint16":
        frames = frames.astype(np.uint16) * 257 + 100
    frames = np.ascontiguousarray(frames)
    _write_view(tmp_path / "s", fmt, frames, names, layout)
    if layout == "npy":  # a plain NumPy file, exactly one header and the frames long
        path = tmp_path / "s" / "view-000" / "frames.npy"
        np.testing.assert_array_equal(np.load(path), frames)
        assert path.stat().st_size == 128 + frames.nbytes
        assert json.loads((tmp_path / "s" / "session.json").read_text())["frame_store"]["written"] == {"0": 3}
    else:
        assert sorted(p.name for p in (tmp_path / "s" / "view-000" / "frames").iterdir()) == [
            f"{i:03d}-{n}.png" for i, n in enumerate(names)]
    back = SavedSession.open(tmp_path / "s").load_frames(0, (96, 128))
    assert back.frames.dtype == frames.dtype and back.format == fmt
    np.testing.assert_array_equal(back.frames, frames)
    # a session that says grey 8-bit names the mismatch instead of reading it wrongly
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    m["frame_format"] = {"channels": 1, "dtype": "uint8"}
    (tmp_path / "s" / "session.json").write_text(json.dumps(m))
    with pytest.raises(Exception, match="expected 128x96 8-bit grey"):
        SavedSession.open(tmp_path / "s").load_frames(0, (96, 128))


def test_a_view_left_unfinished_keeps_its_frames_and_is_not_processed(sim_capture, tmp_path):
    """Frames handed over before a scan stopped are sealed, readable; the view is named
    as short of frames; a frames.npy cut short is named at the frame it cuts."""
    stack = sim_capture.stack
    frames = np.ascontiguousarray(stack.frames[:4, :64, :80])
    names = stack.pattern_names[:4]
    _write_view(tmp_path / "s", FrameFormat(), frames, names, "npy", hand_over=2)
    path = tmp_path / "s" / "view-000" / "frames.npy"
    np.testing.assert_array_equal(np.load(path), frames[:2])
    assert not list(path.parent.glob("*.part"))
    session = SavedSession.open(tmp_path / "s")
    assert session.manifest["frame_store"]["written"] == {"0": 2}
    assert session.check_frames(0, (64, 80), partial=True).count == 2
    with pytest.raises(SessionError, match=rf"view 000, frame 002 \({names[2]}\): missing .*holds 2 of 4"):
        session.load_frames(0, (64, 80))
    with open(path, "r+b") as f:
        f.truncate(128 + 80 * 64 + 100)
    with pytest.raises(SessionError, match=rf"view 000, frame 001 \({names[1]}\): truncated .* 100 bytes into it"):
        session.check_frames(0, (64, 80), partial=True)


def test_bad_frames_are_refused():
    with pytest.raises(ValueError, match=r"\(H, W\) or \(H, W, 3\) uint8 or uint16"):
        check_image(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match="uint8 or uint16"):
        CaptureStack(np.zeros((2, 4, 4, 4), np.uint8), ("a", "b"))
