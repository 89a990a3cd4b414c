"""Two-camera stereo on the sim (issue 13): the default validation scene seen by the
default camera and a second one placed symmetrically about the projector
(configs/sim-rig-stereo.yaml, here at half resolution), matched through Gray codes and
triangulated camera to camera with no projector calibration; the wizard's stereo step
against the sim's true extrinsics; capture and process through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from scanner import build_rig, load_rig
from scanner.calibration import load_board
from scanner.calibration.wizard import CalibrationWizard
from scanner.codecs import GrayCodeCodec
from scanner.controller import capture_frames
from scanner.errors import CalibrationError
from scanner.fitting import fit_plane, fit_sphere
from scanner.geometry import rotation_angle_deg
from scanner.stereo import StereoPair, triangulate_stereo
from scanner.sync import capture_sequence
from scanner.types import CaptureStack
from sim.board_mover import SimStation
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_config_errors import run_cli

pytestmark = pytest.mark.slow
HALF = (640, 512)


def half_rig_data() -> dict:
    """configs/sim-rig-stereo.yaml with both cameras at half resolution (same optics)."""
    data = yaml.safe_load((CONFIGS / "sim-rig-stereo.yaml").read_text())
    for cam in data["cameras"].values():
        lens = cam["lens"]
        lens["size_wh"] = list(HALF)
        lens["fx"] /= 2
        lens["fy"] /= 2
        lens["cx"] = (lens["cx"] + 0.5) / 2 - 0.5
        lens["cy"] = (lens["cy"] + 0.5) / 2 - 0.5
    data["scene"] = str(CONFIGS / data["scene"])
    return data


def without_projector(cal):
    """The calibration with no projector entry (stereo needs none)."""
    cams = {n: c.model_copy(update={"proj_from_cam": None}) for n, c in cal.cameras.items()}
    return cal.model_copy(update={"projector": None, "cameras": cams, "source": "test: no projector"})


@pytest.fixture(scope="module")
def stereo_capture(tmp_path_factory):
    path = tmp_path_factory.mktemp("stereo") / "rig.yaml"
    path.write_text(yaml.safe_dump(half_rig_data()))
    cfg = load_rig(path)
    codec = GrayCodeCodec(cfg.scan.codec)
    with build_rig(cfg) as rig:
        seq = codec.generate(rig.projector.size_wh)
        rig.projector.load(capture_sequence(seq))
        right = np.empty((len(seq), HALF[1], HALF[0]), np.uint8)
        left = capture_frames(rig, seq, cfg.scan.timeouts, others={"right": right})
        world = rig.backend(SimWorld)
        truth = world.ground_truth()
        cal = rig.calibration()
    return cfg, left, CaptureStack(right, seq.names), world, truth, cal


def check_bounds(world, truth, cloud):
    """The single-camera Gray code scan's bounds (tests/test_sim_accuracy.check_3d):
    radii within 0.15 mm, spacing within 0.2 mm, plane 0.6 mm RMS and 0.05 degrees,
    0.1 % of the working distance from the true surface, RMS."""
    names = [b.name for b in world.bodies]
    ids, pure = truth.object_id.ravel()[cloud.pixels], truth.pure.ravel()[cloud.pixels]
    spheres = [fit_sphere(cloud.points[(ids == names.index(n)) & pure], trim_sigma=4.0)
               for n in ("sphere-left", "sphere-right")]
    spacing = float(np.linalg.norm(spheres[0].center - spheres[1].center))
    plane = fit_plane(cloud.points[(ids == names.index("plane")) & pure])
    true_n = world.bodies[names.index("plane")].pose[:3, 2]
    angle = np.degrees(np.arccos(min(1.0, abs(float(plane.normal @ true_n)))))
    surface = float(np.sqrt(np.mean(world.distance_to_surface(cloud.points) ** 2)))
    print(f"{len(cloud)} points: radii {spheres[0].radius:.3f} {spheres[1].radius:.3f} spacing "
          f"{spacing:.3f} plane rms {plane.rms:.3f} normal {angle:.4f} deg surface rms {surface:.3f}")
    for s in spheres:
        assert abs(s.radius - 25.0) <= 0.15
    assert abs(spacing - 180.0) <= 0.2
    assert plane.rms <= 0.6 and angle <= 0.05
    assert surface <= 0.001 * 600.0


@pytest.mark.parametrize("edges", [False, True], ids=["integer-codes", "edge-subpixel"])
def test_stereo_gray_code_meets_the_single_camera_bounds_without_a_projector(stereo_capture, edges):
    cfg, left, right, world, truth, cal = stereo_capture
    cal = without_projector(cal)
    assert cal.projector is None and cal.cameras["right"].cam_from_reference is not None
    codec = GrayCodeCodec(cfg.scan.codec.model_copy(update={"edges": edges}))
    psize = tuple(cfg.projector.lens.size_wh)
    corr_l, corr_r = codec.decode(left, psize), codec.decode(right, psize)
    cloud = triangulate_stereo(corr_l, corr_r, StereoPair.of(cal), 1.5)
    # centroids: one point per projector pixel both cameras decoded; sub-pixel: one per A pixel
    assert len(cloud) > (200_000 if edges else 60_000)
    assert np.all(cloud.gaps <= 1.5) and len(np.unique(cloud.pixels)) == len(cloud)
    check_bounds(world, truth, cloud)


def test_stereo_needs_the_second_cameras_pose(stereo_capture):
    cal = without_projector(stereo_capture[5])
    cams = dict(cal.cameras)
    cams["right"] = cams["right"].model_copy(update={"cam_from_reference": None})
    with pytest.raises(CalibrationError, match="camera 'right' has no pose from camera 'left'"):
        StereoPair.of(cal.model_copy(update={"cameras": cams}))
    with pytest.raises(CalibrationError, match="holds 1 camera"):
        StereoPair.of(cal.for_camera("left"))


def test_wizard_calibrates_the_stereo_pair_against_the_true_extrinsics(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(half_rig_data()))
    cfg = load_rig(path)
    board = load_board(CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml")
    said = []
    cal = CalibrationWizard(cfg, board, SimStation(cfg, board), tmp_path / "cal",
                            say=said.append).run(["camera", "stereo"])
    truth = SimWorld(cfg).true_calibration()
    got = cal.cameras["right"].cam_from_reference.matrix()
    want = truth.cameras["right"].cam_from_reference.matrix()
    rot = rotation_angle_deg(got[:3, :3] @ want[:3, :3].T)
    shift = float(np.linalg.norm(got[:3, 3] - want[:3, 3]))
    lens, true_lens = cal.cameras["right"].lens, truth.cameras["right"].lens
    print(f"stereo pose error: rotation {rot:.3f} deg, translation {shift:.2f} mm of "
          f"{np.linalg.norm(want[:3, 3]):.1f}; right fx {lens.fx:.2f} (true {true_lens.fx})")
    assert rot < 0.15 and shift < 1.5  # measured 0.065 deg, 0.58 mm
    assert abs(lens.fx / true_lens.fx - 1) < 0.002 and abs(lens.cx - true_lens.cx) < 3.0
    assert cal.projector is None and list(cal.cameras) == ["left", "right"]
    assert any(m.startswith("stereo: camera right RMS") for m in said)
    saved = yaml.safe_load((tmp_path / "cal" / "calibration.yaml").read_text())
    assert saved["projector"] is None and saved["cameras"]["right"]["cam_from_reference"]


def test_capture_and_process_a_stereo_rig_through_the_cli(tmp_path, stereo_capture):
    cal = without_projector(stereo_capture[5])
    cal.save(tmp_path / "cal.yaml")
    data = half_rig_data()
    data["calibration"] = "cal.yaml"
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(data))
    proc = run_cli("capture", "--rig", str(tmp_path / "rig.yaml"), "--out", str(tmp_path / "s"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    assert m["cameras"] == ["left", "right"] and m["frame_store"]["written_by_camera"] == {"right": {"0": 44}}
    assert (tmp_path / "s" / "view-000" / "frames-right.npy").is_file()
    first = m["views"][0]["points"]
    assert first > 60_000
    proc = run_cli("process", str(tmp_path / "s"), "--set", "edges=true")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "s" / "session.json").read_text())["views"][0]["points"] > 200_000
    # a calibration whose second camera has no pose: one line, exit 4, nothing scanned
    cams = dict(cal.cameras)
    cams["right"] = cams["right"].model_copy(update={"cam_from_reference": None})
    cal.model_copy(update={"cameras": cams}).save(tmp_path / "cal.yaml")
    proc = run_cli("capture", "--rig", str(tmp_path / "rig.yaml"), "--out", str(tmp_path / "t"), "--quiet")
    assert proc.returncode == 4 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "camera 'right' has no pose" in lines[0], proc.stderr
