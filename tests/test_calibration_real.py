"""Camera and projector calibration from the five real captures (procam-kamino410),
against the figures of upstream's own method re-run on the same images (README.txt)."""

from __future__ import annotations

import numpy as np
import pytest

from scanner.calibration.boards import load_board
from scanner.calibration.detection import detect_board
from scanner.calibration.solve import calibrate_lens, calibrate_stereo, projector_samples
from scanner.codecs import GrayCodeCodec

from .conftest import CONFIGS, require_shared
from .test_real_data import PROJECTOR, load_capture

CAMERA = (1280, 1024)


@pytest.fixture(scope="module")
def captures():
    """The five captures' board detections (under the white pattern) and decoded maps."""
    root = require_shared("procam-kamino410")
    board = load_board(CONFIGS / "boards" / "checker-9x7-75mm.yaml")
    codec = GrayCodeCodec(rule="opencv", shadow_threshold=40, bit_threshold=5)
    stacks = [load_capture(root, n, codec) for n in range(5)]
    detections = [detect_board(s.frames[0], board) for s in stacks]
    return board, detections, [codec.decode(s, PROJECTOR) for s in stacks]


@pytest.fixture(scope="module")
def calibration(captures):
    _, detections, corrs = captures
    cam = calibrate_lens([d.object_points for d in detections],
                         [d.image_points for d in detections], CAMERA)
    samples = [projector_samples(c, d, cam.lens, cam.rvecs[i], cam.tvecs[i], PROJECTOR)
               for i, (c, d) in enumerate(zip(corrs, detections))]
    proj = calibrate_lens([s.board_points for s in samples], [s.projector_pixels for s in samples],
                          PROJECTOR, fix_k3=True)
    stereo = calibrate_stereo(samples, cam.lens, proj.lens)
    return cam, proj, stereo


def test_camera_intrinsics_from_real_chessboard(calibration):
    cam, _, _ = calibration
    print(f"camera fx {cam.lens.fx:.1f} fy {cam.lens.fy:.1f} cx {cam.lens.cx:.1f} "
          f"cy {cam.lens.cy:.1f} rms {cam.rms_px:.3f} px")
    assert cam.used_views == [0, 1, 2, 3, 4]
    assert abs(cam.lens.fx / 3452.4 - 1) <= 0.01
    assert cam.rms_px <= 0.5


def test_projector_as_inverse_camera_from_real_captures(calibration):
    _, proj, stereo = calibration
    print(f"projector fx {proj.lens.fx:.1f} fy {proj.lens.fy:.1f} cx {proj.lens.cx:.1f} "
          f"cy {proj.lens.cy:.1f} rms {proj.rms_px:.3f} px; stereo rms {stereo.rms_px:.3f} px, "
          f"T {np.round(stereo.proj_from_cam.translation_mm, 1)}")
    assert abs(proj.lens.fx / 1896.0 - 1) <= 0.03
    assert proj.lens.cy > 768  # the lens shift upstream found too
    assert proj.rms_px <= 0.5 and stereo.rms_px <= 0.5
    # camera -> projector translation near upstream's re-run (94.2, -626.0, -238.2) mm
    np.testing.assert_allclose(stereo.proj_from_cam.translation_mm, [94.2, -626.0, -238.2], atol=10.0)
    assert abs(stereo.projector.fx / 1896.0 - 1) <= 0.03


def test_opencv_filestorage_round_trip_and_upstream_import(calibration, tmp_path):
    from scanner.calibration import Calibration
    from scanner.calibration.opencv_io import export_opencv, import_opencv

    cam, proj, stereo = calibration
    ours = Calibration(camera=stereo.camera, projector=stereo.projector,
                       proj_from_cam=stereo.proj_from_cam, source="test")
    for ext in ("yaml", "xml"):
        export_opencv(ours, tmp_path / f"cal.{ext}")
        back = import_opencv(tmp_path / f"cal.{ext}")
        assert back.camera.size_wh == (1280, 1024) and back.projector.size_wh == (1024, 768)
        np.testing.assert_allclose(back.camera.lens().K, ours.camera.lens().K, rtol=1e-12)
        np.testing.assert_allclose(back.projector.dist, ours.projector.dist, rtol=1e-12)
        np.testing.assert_allclose(back.proj_from_cam.matrix(), ours.proj_from_cam.matrix(), atol=1e-9)
    # upstream's re-run result, in its own names (it stores no image sizes)
    root = require_shared("procam-kamino410")
    up = import_opencv(root / "derived" / "rerun_calibration_result_768x1024.xml", CAMERA, PROJECTOR)
    assert up.camera.fx == pytest.approx(3452.39, abs=0.01)
    assert up.projector.cy == pytest.approx(849.84, abs=0.01)
    np.testing.assert_allclose(up.proj_from_cam.translation_mm, [94.17, -625.99, -238.24], atol=0.01)
    # and ours agrees with it
    assert abs(stereo.projector.fx / up.projector.fx - 1) < 0.03


def test_the_wizard_prints_the_intrinsics_it_saves(captures, tmp_path):
    """The wizard's camera and projector solve on the real captures: the intrinsics it
    prints are the ones it saves (after the joint refinement), and it says which the
    refinement moved by more than their uncertainty."""
    from scanner import load_calibration, load_rig
    from scanner.calibration.station import InteractiveStation
    from scanner.calibration.wizard import CalibrationWizard, moved_beyond_uncertainty

    board, detections, corrs = captures
    rig = load_rig(CONFIGS / "rig.example.yaml")  # a 1280 x 1024 camera, as the captures'
    said = []
    wiz = CalibrationWizard(rig, board, InteractiveStation(rig), tmp_path, say=said.append)
    wiz._solve_camera(detections, then_projector=True)
    wiz._solve_projector(detections, corrs, PROJECTOR)
    wiz.result()
    saved = load_calibration(tmp_path / "calibration.yaml")
    print("\n".join(said))
    for who, lens in (("camera", saved.camera), ("projector", saved.projector)):
        line = next(m for m in said if m.startswith(f"{who}: fx"))
        assert f"fx {lens.fx:.1f} fy {lens.fy:.1f} cx {lens.cx:.1f} cy {lens.cy:.1f}" in line, line
    assert not any(m.startswith("camera: fx") and "saved" not in m for m in said)  # no pre-refinement line
    moved = moved_beyond_uncertainty(wiz._camera_result, saved.camera)
    print(f"saved camera cx {saved.camera.cx:.1f} (camera alone {wiz._camera_result.lens.cx:.1f} "
          f"+- {wiz._camera_result.std['cx']:.1f}, upstream 587.2); moved beyond 1 sigma: {moved}")
    assert any("the joint refinement moved" in m for m in said) == bool(
        moved or moved_beyond_uncertainty(wiz._projector_result, saved.projector))
