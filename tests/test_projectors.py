"""The moderngl projectors: a fullscreen (and a windowed) window on Xvfb read back from
the X server pixel for pixel, the off-screen EGL renderer the same way, gamma
pre-compensation in the shader checked numerically, monitor selection, and Esc
stopping a scan with the views already captured kept."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from scanner import build_rig, load_rig
from scanner.calibration import Calibration
from scanner.calibration.response import precompensation_lut
from scanner.codecs import GrayCodeCodec
from scanner.config import OffscreenProjectorConfig, ModernGLProjectorConfig
from scanner.controller import ScanController
from scanner.errors import ConfigError, DeviceError, ScanAborted
from scanner.ply import read_ply
from scanner.protocols import ResponseCompensation
from scanner.rig import Rig
from scanner.types import PatternSequence

from .conftest import CONFIGS

SIZE = (1280, 800)  # the Xvfb screen of the xvfb fixture


def gray_sequence() -> PatternSequence:
    return GrayCodeCodec().generate(SIZE)


def ramp() -> PatternSequence:
    """Every grey level in columns, and their mirror image in rows (orientation shows)."""
    w, h = SIZE
    img = np.tile((np.arange(w) % 256).astype(np.uint8), (h, 1))
    img[: h // 2] = img[: h // 2, ::-1]
    return PatternSequence(img[None].copy(), ("ramp",))


def screen(display_name: str, x: int = 0, y: int = 0, size=SIZE) -> np.ndarray:
    """What the X server shows in a rectangle of the root window: (H, W, 3) RGB."""
    from Xlib import X, display

    d = display.Display(display_name)
    try:
        img = d.screen().root.get_image(x, y, size[0], size[1], X.ZPixmap, 0xFFFFFFFF)
        bgrx = np.frombuffer(img.data, np.uint8).reshape(size[1], size[0], 4)
        return bgrx[..., 2::-1].copy()
    finally:
        d.close()


def press_escape(display_name: str) -> None:
    from Xlib import XK, X, display
    from Xlib.ext import xtest

    d = display.Display(display_name)
    try:
        code = d.keysym_to_keycode(XK.string_to_keysym("Escape"))
        xtest.fake_input(d, X.KeyPress, code)
        xtest.fake_input(d, X.KeyRelease, code)
        d.sync()
    finally:
        d.close()
    time.sleep(0.2)  # the window system delivers it to the projector window


def window(**kw):
    from drivers.window_projector import ModernGLProjector

    return ModernGLProjector(ModernGLProjectorConfig(kind="moderngl", **{"monitor": 0, "size_wh": SIZE, **kw}))


def offscreen(**kw):
    from drivers.offscreen_projector import OffscreenProjector

    return OffscreenProjector(OffscreenProjectorConfig(kind="offscreen", size_wh=SIZE, **kw))


def assert_grey_equal(rgb: np.ndarray, expected: np.ndarray) -> None:
    for c in range(3):
        np.testing.assert_array_equal(rgb[..., c], expected)


# ------------------------------------------------------------------ window on Xvfb
def test_fullscreen_window_shows_every_pattern_pixel_for_pixel(xvfb):
    seq = gray_sequence()
    proj = window()
    proj.open()
    try:
        proj.load(seq)
        times = []
        for i in range(len(seq)):
            times.append(proj.show(i, timeout_s=2.0))
            assert_grey_equal(screen(xvfb), seq.images[i])
        assert np.all(np.diff(times) > 0)  # each show returns the time of its own swap
    finally:
        proj.close()


def test_windowed_mode_on_a_single_monitor_desk(xvfb):
    seq = gray_sequence()
    small = PatternSequence(np.ascontiguousarray(seq.images[:, :480, :640]), seq.names)
    proj = window(size_wh=(640, 480), fullscreen=False)
    proj.open()
    try:
        proj.load(small)
        for i in (0, 1, 2, 7, 30):
            proj.show(i, timeout_s=2.0)
            assert_grey_equal(screen(xvfb, size=(640, 480)), small.images[i])
    finally:
        proj.close()


def test_window_applies_gamma_precompensation_in_the_shader(xvfb):
    seq = ramp()
    proj = window()
    proj.open()
    try:
        proj.load(seq)
        proj.show(0, timeout_s=2.0)
        assert_grey_equal(screen(xvfb), seq.images[0])  # no calibrated gamma: sent as is
        proj.set_gamma(2.2)
        proj.show(0, timeout_s=2.0)
        shown = screen(xvfb)[..., 0]
    finally:
        proj.close()
    np.testing.assert_array_equal(shown, precompensation_lut(2.2)[seq.images[0]])
    light = (shown.astype(np.float64) / 255) ** 2.2  # what a gamma-2.2 projector emits
    err = np.abs(light - seq.images[0] / 255.0)
    print(f"gamma 2.2 pre-compensated: emitted light off linear by max {err.max():.4f}, mean {err.mean():.4f}")
    assert err.max() < 0.011  # linear in the level
    assert err.mean() < 0.002


def test_monitor_by_name_and_clear_errors(xvfb):
    proj = window(monitor="screen")  # Xvfb's one RandR output
    proj.open()
    proj.close()
    for kw, match in (({"monitor": 1}, r"no monitor 1 \(monitors: 0 'screen'"),
                      ({"monitor": "HDMI-2"}, "no monitor is named 'HDMI-2'"),
                      ({"size_wh": (1024, 768)}, "runs at 1280x800, not 1024x768")):
        with pytest.raises(ConfigError, match=match):
            window(**kw).open()


def test_devices_lists_the_monitor(xvfb):
    from drivers.discovery import monitors

    found, why = monitors()
    assert why == ""
    assert [(f.path, f.name) for f in found] == [("0", "screen 1280x800")]
    assert found[0].snippet() == "projector: {kind: moderngl, monitor: 0}"


def test_no_display_is_one_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DeviceError, match="no display .*kind: offscreen"):
        window().open()


# ------------------------------------------------------------------ off-screen (EGL)
def test_offscreen_shows_every_pattern_pixel_for_pixel():
    seq = gray_sequence()
    proj = offscreen()
    proj.open()
    try:
        proj.load(seq)
        for i in range(len(seq)):
            proj.show(i, timeout_s=2.0)
            np.testing.assert_array_equal(proj.last_image, seq.images[i])
        assert [i for i, _ in proj.shown] == list(range(len(seq)))
    finally:
        proj.close()


def test_offscreen_rgb_patterns_round_trip_with_the_lut_per_channel():
    """RGB patterns upload as three-channel textures and read back channel for channel;
    gamma pre-compensation maps each primary through the same look-up table; a grey
    sequence loaded afterwards reads back grey again."""
    rng = np.random.default_rng(3)
    w, h = SIZE
    images = rng.integers(0, 256, (2, h, w, 3), dtype=np.uint8)
    images[1, : h // 2] = (255, 0, 0)  # pure primaries: orientation and channel order show
    images[1, h // 2:] = (0, 64, 200)
    seq = PatternSequence(images, ("noise", "primaries"))
    proj = offscreen()
    proj.open()
    try:
        proj.load(seq)
        for i in range(len(seq)):
            proj.show(i, timeout_s=2.0)
            assert proj.last_image.shape == (h, w, 3)
            np.testing.assert_array_equal(proj.last_image, seq.images[i])
        proj.set_gamma(2.2)
        proj.show(0, timeout_s=2.0)
        np.testing.assert_array_equal(proj.last_image, precompensation_lut(2.2)[seq.images[0]])
        grey = gray_sequence()
        proj.load(grey)
        proj.show(3, timeout_s=2.0)
        np.testing.assert_array_equal(proj.last_image, precompensation_lut(2.2)[grey.images[3]])
    finally:
        proj.close()


def test_offscreen_takes_gamma_from_the_rig_calibration():
    cfg = load_rig(CONFIGS / "sim-rig.yaml")
    cal = Calibration.model_validate({**_some_calibration(cfg), "projector_gamma": 1.8})
    rig_cfg = cfg.model_copy(update={"calibration": cal})
    from drivers.offscreen_projector import OffscreenProjector

    seq = ramp()
    for compensate, lut in ((True, precompensation_lut(1.8)), (False, np.arange(256, dtype=np.uint8))):
        proj = OffscreenProjector(OffscreenProjectorConfig(kind="offscreen", size_wh=SIZE,
                                                           gamma_compensation=compensate), rig_cfg)
        assert isinstance(proj, ResponseCompensation)  # the response step turns it off
        proj.open()
        try:
            proj.load(seq)
            proj.show(0, timeout_s=2.0)
            np.testing.assert_array_equal(proj.last_image, lut[seq.images[0]])
        finally:
            proj.close()


def _some_calibration(cfg) -> dict:
    """The sim rig's true calibration as a plain mapping."""
    with build_rig(cfg) as rig:
        return rig.calibration().model_dump()


def test_offscreen_refuses_patterns_of_another_size():
    proj = offscreen()
    proj.open()
    try:
        with pytest.raises(DeviceError, match="patterns are 640x480 but the projector is 1280x800"):
            proj.load(PatternSequence(np.zeros((1, 480, 640), np.uint8), ("black",)))
        with pytest.raises(DeviceError, match="pattern 0 is not loaded"):
            proj.show(0, timeout_s=1.0)
    finally:
        proj.close()


# ------------------------------------------------------------------ Esc during a scan
class WindowBesideSim:
    """The sim projector (which lights the sim world) with the real window showing the
    same patterns; Esc is pressed in the window when the second view starts."""

    def __init__(self, sim, win, display_name: str, escape_at_show: int) -> None:
        self.sim, self.win = sim, win
        self.size_wh = sim.size_wh
        self.display_name = display_name
        self.escape_at = escape_at_show
        self.shows = 0

    def open(self) -> None:
        self.sim.open()
        self.win.open()

    def close(self) -> None:
        try:
            self.win.close()
        finally:
            self.sim.close()

    def load(self, sequence: PatternSequence) -> None:
        self.sim.load(sequence)
        self.win.load(sequence)

    def show(self, index: int, timeout_s: float) -> float:
        self.shows += 1
        if self.shows == self.escape_at:
            press_escape(self.display_name)
        self.win.show(index, timeout_s)
        return self.sim.show(index, timeout_s)


@pytest.mark.slow
def test_escape_in_the_window_stops_the_scan_and_keeps_the_views(xvfb, tmp_path):
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    plan = cfg.scan.model_copy(update={"angles_deg": [0.0, 90.0]})
    rig = build_rig(cfg)
    shows_per_view = 1 + len(GrayCodeCodec().pattern_names(tuple(rig.projector.size_wh)))  # priming + patterns
    tee = WindowBesideSim(rig.projector, window(), xvfb, escape_at_show=shows_per_view + 1)
    rig = Rig(rig.config, rig.camera, tee, rig.turntable, rig.backends)
    out = tmp_path / "aborted"
    with pytest.raises(ScanAborted, match="Esc"), rig:
        ScanController(rig, plan=plan, out_dir=out).run()
    m = json.loads((out / "session.json").read_text())
    assert m["status"] == "aborted by user"
    assert [v["index"] for v in m["views"]] == [0]
    assert len(read_ply(out / "view-000" / "cloud.ply")) == m["views"][0]["points"] > 10_000
    assert tee.win._window is None and not tee.sim.is_open  # both closed in finally


def test_preview_window_beside_the_projector_window(xvfb):
    """Both windows share one glfw session: closing the preview leaves the projector
    working (a second glfw.terminate would destroy its window)."""
    from drivers.preview_window import PreviewWindow

    seq = gray_sequence()
    proj = window()
    proj.open()
    try:
        proj.load(seq)
        preview = PreviewWindow()
        image = np.zeros((200, 300, 3), np.uint8)
        image[:, :, 2] = 255  # red, in BGR
        preview.show(image)
        shot = screen(xvfb, size=(300, 200))
        assert (shot == (255, 0, 0)).all()
        preview.close()
        proj.show(4, timeout_s=2.0)
        assert_grey_equal(screen(xvfb), seq.images[4])
    finally:
        proj.close()


def test_calibrate_preview_window_choice_and_fallback(monkeypatch):
    """By default only an interactive run with a display opens the preview window; one
    that cannot open says so once and leaves the previews to the files."""
    import argparse

    from scanner.cli import PosePreview, _want_preview_window

    monkeypatch.setenv("DISPLAY", ":99")
    assert _want_preview_window(argparse.Namespace(preview_window=None, auto=False))
    assert not _want_preview_window(argparse.Namespace(preview_window=None, auto=True))
    assert _want_preview_window(argparse.Namespace(preview_window=True, auto=True))
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not _want_preview_window(argparse.Namespace(preview_window=None, auto=False))
    said = []
    preview = PosePreview(said.append)
    for _ in range(3):
        preview(np.zeros((10, 10, 3), np.uint8))
    preview.close()
    assert said == ["no preview window (preview window: no display (DISPLAY is not set)); "
                    "the previews are in poses/*-preview.png"]
