"""Projector response (gamma) and turntable axis on the sim rigs, against the truth."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import build_rig, load_rig
from scanner.calibration import detect_board, load_board
from scanner.calibration.response import fit_response, grey_patterns
from scanner.calibration.turntable_axis import fit_axis
from scanner.config import TimeoutConfig
from scanner.controller import capture_frames
from scanner.sync import SYNC_EVERY, capture_plan, capture_sequence
from scanner.types import PatternSequence
from sim.board_mover import rig_with_board_on_table
from sim.world import SimWorld

from .conftest import CONFIGS

pytestmark = pytest.mark.slow
LEVELS = (0, 32, 64, 96, 128, 160, 192, 224, 255)


def grey_sequence(size_wh, levels) -> PatternSequence:
    return PatternSequence(grey_patterns(size_wh, levels), tuple(f"grey-{g}" for g in levels))


def test_projector_gamma_from_grey_frames(default_rig):
    with build_rig(default_rig) as rig:
        seq = grey_sequence(rig.projector.size_wh, LEVELS)
        rig.projector.load(capture_sequence(seq))
        stack = capture_frames(rig, seq, TimeoutConfig())
    resp = fit_response(stack.frames, LEVELS)
    print(f"gamma {resp.gamma:.4f} (true {default_rig.projector.gamma}), fit rms {resp.rms:.5f}")
    assert abs(resp.gamma - default_rig.projector.gamma) <= 0.05
    # pre-compensated patterns come out linear
    ramp = np.arange(256, dtype=np.uint8)[None, :]
    light = (resp.precompensate(ramp) / 255.0) ** default_rig.projector.gamma
    assert np.max(np.abs(light - ramp / 255.0)) < 0.01


def test_turntable_axis_from_board_on_the_table():
    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    cfg = rig_with_board_on_table(load_rig(CONFIGS / "sim-turntable.yaml"), board)
    angles = np.radians([-45, -30, -15, 0, 15, 30, 45])
    corners = []
    with build_rig(cfg) as rig:
        truth = rig.calibration()
        white = grey_sequence(rig.projector.size_wh, (255,))
        rig.projector.load(capture_sequence(white))
        for a in angles:
            reached = rig.turntable.move_to(float(a), 10.0)
            stack = capture_frames(rig, white, TimeoutConfig())
            corners.append(detect_board(stack.frames[0], board).image_points)
            assert reached == pytest.approx(a)
    fit = fit_axis(list(angles), [board.object_points()] * len(corners), corners, truth.camera)
    true_dir = np.asarray(truth.turntable.direction) / np.linalg.norm(truth.turntable.direction)
    angle = np.degrees(np.arccos(np.clip(np.asarray(fit.axis.direction) @ true_dir, -1, 1)))
    off = np.asarray(fit.axis.point_mm) - np.asarray(truth.turntable.point_mm)
    dist = np.linalg.norm(off - (off @ true_dir) * true_dir)  # from the true axis line
    print(f"axis direction error {angle:.4f} deg, point {dist:.4f} mm off the axis, rms {fit.rms_px:.3f} px")
    assert angle <= 0.1 and dist <= 0.5


def test_interactive_station_prompts_with_the_hint_until_done():
    from scanner.calibration.station import InteractiveStation, PoseAdvice

    answers = iter(["", "", "d", "", "", ""])
    prompts = []

    def ask(text):
        prompts.append(text)
        return next(answers)

    station = InteractiveStation(load_rig(CONFIGS / "rig.example.yaml"), ask=ask)
    hints = iter([PoseAdvice("move left."), PoseAdvice("tilt it.")])
    poses = list(station.poses("camera", None, lambda: next(hints, PoseAdvice("more."))))
    assert len(poses) == 2 and len(prompts) == 3  # two captures, then d
    assert "Pose 1: move left." in prompts[0] and "Pose 2: tilt it." in prompts[1]
    # the wizard says when coverage and error are good enough, and the station stops
    prompts.clear()
    advice = iter([PoseAdvice("tilt it."), PoseAdvice("good enough.", enough=True)])
    assert len(list(station.poses("camera", None, lambda: next(advice)))) == 1
    assert prompts[-1].startswith("good enough.")
    turns = list(station.poses("turntable", None, lambda: PoseAdvice("")))
    assert np.degrees(turns).round().tolist() == [-45, -30, -15, 0, 15, 30, 45]


def test_exposure_step_brings_a_saturated_camera_into_range(default_rig, tmp_path):
    from scanner.calibration.wizard import CalibrationWizard
    from scanner.calibration.exposure import TARGET_DN
    from sim.board_mover import SimStation, rig_with_board

    bright = default_rig.with_camera(default_rig.camera.model_copy(
        update={"white_level_dn": 700.0}))  # at 10 ms the light squares saturate
    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    truth = SimWorld(default_rig).true_calibration()
    said = []
    wiz = CalibrationWizard(bright, board, SimStation(bright, board), tmp_path, previous=truth,
                            say=said.append)
    cal = wiz.run(["exposure"])
    print(said[-1])
    assert cal.camera_exposure_us < 0.5 * bright.camera.exposure_us
    # at the chosen exposure the lit board is bright but not saturated
    cfg = rig_with_board(bright, board)
    with build_rig(cfg) as rig:
        from sim.board_mover import BOARD_BODY, planned_board_poses

        rig.backend(SimWorld).set_body_pose(BOARD_BODY, planned_board_poses()[0])
        assert rig.camera.set_exposure(cal.camera_exposure_us) == pytest.approx(cal.camera_exposure_us)
        seq = grey_sequence(rig.projector.size_wh, (255, 0))
        rig.projector.load(capture_sequence(seq))
        white, black = capture_frames(rig, seq, TimeoutConfig()).frames
    lit = white.astype(int) - black > 10
    assert abs(np.percentile(white[lit], 99.9) - TARGET_DN) <= 15
    assert np.mean(white[lit] >= 250) <= 0.001


def test_salvi1998_model_on_the_sim_two_plane_object(default_rig, tmp_path):
    from scanner.calibration.wizard import CalibrationWizard
    from sim.board_mover import SimStation

    obj = load_board(CONFIGS / "boards" / "sim-two-plane-6x7-25mm.yaml")
    truth = SimWorld(default_rig).true_calibration().camera
    said = []
    (tmp_path / "poses").mkdir()
    wiz = CalibrationWizard(default_rig, obj, SimStation(default_rig, obj), tmp_path, say=said.append)
    table = wiz.step_salvi1998(obj)
    print("\n".join(said))
    s = table["salvi1998"]
    for key, true in (("fx", truth.fx), ("fy", truth.fy), ("cx", truth.cx), ("cy", truth.cy)):
        assert abs(s[key] / true - 1) <= 0.01, key
    # one radial term against a lens with k1, k2 and tangential terms: close, not equal
    assert abs(s["k1_opencv"] / truth.dist[0] - 1) <= 0.1
    assert 0 < s["image_rms_px"] <= s["image_max_px"] < 0.5
    assert 0 < s["object_rms_mm"] <= s["object_max_mm"] < 0.2
    assert table["points"] == 2 * 6 * 7 and (tmp_path / "salvi1998.json").is_file()
    assert "opencv camera on the same points" in said[-1]
    # the projector, as an inverse camera on the same object
    p, true_p = table["salvi1998_projector"], SimWorld(default_rig).true_calibration().projector
    for key, true in (("fx", true_p.fx), ("fy", true_p.fy), ("cx", true_p.cx), ("cy", true_p.cy)):
        assert abs(p[key] / true - 1) <= 0.01, key
    assert 0 < p["image_rms_px"] <= p["image_max_px"] < 1.0


def test_salvi1998_needs_a_two_plane_board_file(tmp_path):
    from .test_config_errors import run_cli

    res = run_cli("calibrate", "--model", "salvi1998", "--board", str(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml"),
                  "--auto", "--out", str(tmp_path / "c"))
    assert res.returncode == 2 and "needs a two-plane object board file" in res.stderr


def test_latency_step_and_stale_frames(default_rig, tmp_path):
    """A display latency longer than the wait gives stale frames, which are detected; the
    measured wait gives none."""
    from scanner.calibration.wizard import CalibrationWizard
    from scanner.codecs import GrayCodeCodec
    from scanner.errors import DeviceError

    true_latency, period = 0.05, default_rig.projector.frame_period_s
    cfg = default_rig.model_copy(update={"projector": default_rig.projector.model_copy(
        update={"latency_s": true_latency})})
    said = []

    class Here:  # the station: the validation scene as it is
        def config_for(self, step):
            return cfg

        def poses(self, step, rig, hint):
            yield 0.0

    truth = SimWorld(default_rig).true_calibration()
    cal = CalibrationWizard(cfg, None, Here(), tmp_path, previous=truth, say=said.append).run(["latency"])
    measured = cal.steps["latency"].errors["latency_s"]
    print("\n".join(said))
    # on screen at the first refresh after the latency: within one frame period of it
    assert true_latency - 0.004 <= measured <= true_latency + period + 0.004
    assert cal.display_latency_s > measured
    with build_rig(cfg) as rig:
        seq = GrayCodeCodec().generate(rig.projector.size_wh)
        rig.projector.load(capture_sequence(seq))
        with pytest.raises(DeviceError, match="still saw the previous pattern.*--step latency"):
            capture_frames(rig, seq, TimeoutConfig(), latency_s=0.0, retries=0)
        stale = []
        capture_frames(rig, seq, TimeoutConfig(), latency_s=0.0, on_stale=lambda i, w: stale.append(i))
        assert len(stale) > 0  # retried with longer waits, and completed
        stale.clear()
        capture_frames(rig, seq, TimeoutConfig(), latency_s=cal.display_latency_s,
                       on_stale=lambda i, w: stale.append(i))
        assert stale == []
        assert capture_plan(seq).loaded is seq  # Gray code needs no sync flash

        # a codec without pattern/inverse pairs (eight phase shifts of a sinusoid): sync
        # flashes check its frames, so stale ones are caught and taken again
        w, h = rig.projector.size_wh
        x = np.arange(w)
        waves = PatternSequence(np.stack([np.broadcast_to(
            (127.5 + 127.5 * np.cos(2 * np.pi * x / 64 - k * np.pi / 4)).astype(np.uint8), (h, w))
            for k in range(8)]), tuple(f"phase-{k}" for k in range(8)))
        plan = capture_plan(waves)
        runs = "".join("." if c is None else "x" for c in plan.check)
        assert plan.sync_count >= 2 and "." * SYNC_EVERY not in runs, runs
        rig.projector.load(capture_sequence(waves))
        with pytest.raises(DeviceError, match="still saw the previous pattern"):
            capture_frames(rig, waves, TimeoutConfig(), latency_s=0.0, retries=0)
        stale.clear()
        hurried = capture_frames(rig, waves, TimeoutConfig(), latency_s=0.0,
                                 on_stale=lambda i, w: stale.append(i))
        assert stale and stale[0] == 0  # the first pattern is checked against its flash
        settled = capture_frames(rig, waves, TimeoutConfig(), latency_s=0.3)
        lit = settled.frames.max(axis=0) > 60
        for a, b in zip(hurried.frames, settled.frames):  # every frame shows its own pattern
            assert np.corrcoef(a[lit].astype(float), b[lit].astype(float))[0, 1] > 0.95


def test_exposure_warning_for_flicker():
    from scanner.calibration.latency import exposure_warning

    assert "not a whole number" in exposure_warning(0.012, 1 / 60)
    assert exposure_warning(1 / 60, 1 / 60) is None and exposure_warning(2 / 60, 1 / 60) is None
    assert exposure_warning(0.5, 1 / 60) is None  # long exposures average the flicker out


# the 75 mm checker's print is 750 x 600 mm: at 50 dpi (1476 x 1181 px) the corner search
# takes a fraction of the seconds it takes at 150 dpi, and the scale test is the same
@pytest.mark.parametrize("name, corners, dpi", [("charuco-12x9-20mm.yaml", 88, 150),
                                               ("checker-9x7-75mm.yaml", 63, 50)])
def test_scanner_board_writes_a_print_at_scale(tmp_path, name, corners, dpi):
    import struct

    import cv2

    from .test_config_errors import run_cli

    out = tmp_path / "board.png"
    res = run_cli("board", str(CONFIGS / "boards" / name), "--out", str(out), "--dpi", str(dpi))
    assert res.returncode == 0, res.stderr
    data = out.read_bytes()
    i = data.index(b"pHYs")  # the resolution a print dialog uses for "actual size"
    ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert ppm_x == ppm_y == round(dpi / 0.0254) and unit == 1
    board = load_board(CONFIGS / "boards" / name)
    image = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    det = detect_board(image, board)
    assert len(det.image_points) == corners
    # one square is square_mm at that dpi: corner spacing in the image, in mm
    i0, i1 = np.argsort(det.object_points[:, 0] + 1000 * det.object_points[:, 1])[:2]
    mm = np.linalg.norm(det.image_points[i1] - det.image_points[i0]) / dpi * 25.4
    assert mm == pytest.approx(board.square_mm, rel=0.01)


def test_board_file_errors_are_one_line(tmp_path):
    from scanner.errors import ConfigError

    bad = tmp_path / "board.yaml"
    bad.write_text("kind: charuco\nsquares: [10, 8]\nsquare_mm: 20\nmarker_mm: 25\n")
    with pytest.raises(ConfigError, match="marker_mm must be smaller than square_mm"):
        load_board(bad)
    bad.write_text("kind: charuco\nsquares: [30, 20]\nsquare_mm: 20\nmarker_mm: 15\ndictionary: DICT_4X4_50\n")
    with pytest.raises(ConfigError, match="needs 300 markers; DICT_4X4_50 has 50"):
        load_board(bad)
    bad.write_text("kind: circles\n")
    with pytest.raises(ConfigError, match="kind: expected one of checkerboard, charuco, two-plane"):
        load_board(bad)


def test_exposure_step_raises_gain_only_beyond_the_longest_exposure(default_rig, tmp_path):
    """A dim scene that needs more light than the longest exposure gives: the exposure
    stays at its maximum and the gain makes up the rest; scans then use both."""
    from scanner.calibration.wizard import CalibrationWizard
    from scanner.calibration.exposure import TARGET_DN
    from sim.board_mover import BOARD_BODY, SimStation, planned_board_poses, rig_with_board

    dim = default_rig.with_camera(default_rig.camera.model_copy(
        update={"white_level_dn": 40.0, "max_exposure_us": 20000.0}))  # too dim at 20 ms
    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    truth = SimWorld(default_rig).true_calibration()
    said = []
    wiz = CalibrationWizard(dim, board, SimStation(dim, board), tmp_path, previous=truth, say=said.append)
    cal = wiz.run(["exposure"])
    print(said[-1])
    assert cal.camera_exposure_us == pytest.approx(20000.0)
    assert 2.0 < cal.camera_gain < 8.0 and "gain" in said[-1]
    with build_rig(rig_with_board(dim, board)) as rig:
        rig.backend(SimWorld).set_body_pose(BOARD_BODY, planned_board_poses()[0])
        from scanner.controller import apply_exposure

        apply_exposure(rig.camera, cal.camera_exposure_us, cal.camera_gain)
        seq = grey_sequence(rig.projector.size_wh, (255, 0))
        rig.projector.load(capture_sequence(seq))
        white, black = capture_frames(rig, seq, TimeoutConfig()).frames
    lit = white.astype(int) - black > 10
    assert abs(np.percentile(white[lit], 99.9) - TARGET_DN) <= 15


def test_choose_exposure_brings_gain_down_before_exposure():
    from scanner.calibration.exposure import choose_exposure

    scene = np.zeros((100, 100), np.float32)
    scene[20:80, 20:80] = 1.0  # a lit square
    state = {"gain": 1.0}

    def set_gain(g):
        state["gain"] = g
        return g

    def capture(exposure_us, light=50.0):  # grey level per ms at gain 1
        white = np.clip(scene * light * exposure_us / 1000 * state["gain"] + 5, 0, 255)
        return white.astype(np.uint8), np.full_like(white, 5, dtype=np.uint8)

    # a rerun that starts too bright at a high gain: gain comes down first, exposure only then
    seen = []
    res = choose_exposure(lambda e: (seen.append((e, state["gain"])), capture(e))[1], 4000.0,
                          max_exposure_us=5000.0, set_gain=set_gain, max_gain=16.0, start_gain=8.0)
    assert seen[:3] == [(4000.0, 8.0), (4000.0, 4.0), (4000.0, 2.0)]
    assert res.gain == 1.0 and 4000 < res.exposure_us <= 5000 and abs(res.bright_dn - 230) <= 12
    # no gain control: darker than the target at the longest exposure is accepted with its contrast
    res = choose_exposure(lambda e: capture(e, light=10.0), 4000.0, max_exposure_us=5000.0)
    assert res.exposure_us == 5000.0 and res.gain == 1.0 and res.bright_dn == pytest.approx(55, abs=2)
