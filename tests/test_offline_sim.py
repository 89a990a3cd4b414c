"""`scanner calibrate --images` on board images rendered by the sim (half-size camera),
and `scanner process --captures` on sim-rendered Gray-code frames, against the sim's
truth; through the command line."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import yaml

from scanner import load_calibration, load_rig
from scanner.calibration.boards import load_board
from scanner.calibration.calibration_files import export_calibration
from scanner.codecs import GrayCodeCodec
from scanner.ply import read_ply
from sim.board_mover import BOARD_BODY, planned_board_poses, rig_with_board
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_config_errors import run_cli

BOARD = CONFIGS / "boards" / "sim-checker-9x7-30mm.yaml"


def half_rig(tmp_path):
    """The default sim rig with its camera at half the resolution (same field of view)."""
    data = yaml.safe_load((CONFIGS / "sim-rig.yaml").read_text())
    lens = data["camera"]["lens"]
    lens["size_wh"] = [640, 512]
    for k in ("fx", "fy", "cx", "cy"):
        lens[k] = lens[k] / 2
    data["camera"]["supersampling"] = 1
    data["scene"] = str(CONFIGS / data["scene"])
    path = tmp_path / "half.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_rig(path)


@pytest.fixture(scope="module")
def board_images(tmp_path_factory):
    """The board mover's poses seen under white light, saved as grey PNG, 16-bit TIFF
    and colour JPEG / BMP, and one image without the board."""
    tmp = tmp_path_factory.mktemp("images")
    rig = half_rig(tmp)
    board = load_board(BOARD)
    world = SimWorld(rig_with_board(rig, board))
    world.set_pattern(np.full((800, 1280), 255, np.uint8))
    rng = np.random.default_rng(3)
    folder = tmp / "board"
    folder.mkdir()
    for i, pose in enumerate(planned_board_poses(rig, board)):
        world.set_body_pose(BOARD_BODY, pose)
        img = world.render(rng)
        if i % 4 == 1:
            cv2.imwrite(str(folder / f"img{i}.tif"), img.astype(np.uint16) * 257)
        elif i % 4 == 2:
            cv2.imwrite(str(folder / f"img{i}.jpg"), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR),
                        [cv2.IMWRITE_JPEG_QUALITY, 97])
        elif i % 4 == 3:
            cv2.imwrite(str(folder / f"img{i}.bmp"), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        else:
            cv2.imwrite(str(folder / f"img{i}.png"), img)
    cv2.imwrite(str(folder / "img10-empty.png"), np.full((512, 640), 20, np.uint8))
    return folder, SimWorld(rig).true_calibration()


def test_calibrate_images_recovers_the_true_camera(board_images, tmp_path):
    folder, truth = board_images
    res = run_cli("calibrate", "--images", str(folder), "--board", str(BOARD), "--out", str(tmp_path / "cal"))
    assert res.returncode == 0, res.stderr
    print(res.stdout)
    cal = load_calibration(tmp_path / "cal" / "calibration.yaml")
    assert cal.projector is None and cal.proj_from_cam is None  # camera only
    errs = {k: abs(getattr(cal.camera, k) / getattr(truth.camera, k) - 1) for k in ("fx", "fy", "cx", "cy")}
    print("relative errors " + " ".join(f"{k} {v:.5f}" for k, v in errs.items()),
          f"k1 {cal.camera.dist[0]:.4f} (true {truth.camera.dist[0]:.4f}); rms {cal.errors['camera_rms_px']:.3f}")
    assert max(errs.values()) <= 0.003
    assert abs(cal.camera.dist[0] - truth.camera.dist[0]) <= 0.01
    assert cal.errors["camera_rms_px"] <= 0.3 and cal.steps["camera"].images == 10
    assert "img10-empty.png" in res.stdout and "no board" in res.stdout  # the per-image report
    assert "img10-empty.png" in res.stdout.split("img9.")[1]  # natural order: img9 before img10
    for name in ("opencv.yaml", "coverage.png", "residuals.png", "residual-vectors.png"):
        assert (tmp_path / "cal" / name).is_file()


@pytest.fixture(scope="module")
def sim_frames(tmp_path_factory):
    """One view of the default scene (half-size camera), its 44 Gray-code frames saved in
    our order (view 0) and in procam-calibration's (view 1), and the true calibration
    as JSON."""
    tmp = tmp_path_factory.mktemp("frames")
    rig = half_rig(tmp)
    world = SimWorld(rig)
    codec = GrayCodeCodec(rig.scan.codec)
    seq = codec.generate((1280, 800))
    rng = np.random.default_rng(5)
    frames = {}
    for image, name in zip(seq.images, seq.names):
        world.set_pattern(image)
        frames[name] = world.render(rng)
    ours, procam = tmp / "caps" / "view-a", tmp / "caps" / "view-b"
    ours.mkdir(parents=True)
    procam.mkdir()
    for i, name in enumerate(seq.names):
        cv2.imwrite(str(ours / f"{i:03d}-{name}.png"), frames[name])
    order = [n for n in seq.names if n.startswith("col")] + [n for n in seq.names if n.startswith("row")]
    for i, name in enumerate(order + ["white", "black"]):
        cv2.imwrite(str(procam / f"graycode_{i:02d}.png"), frames[name])
    export_calibration(world.true_calibration(), tmp / "truth.json")
    return tmp, world


def test_process_captures_matches_the_sim_truth(sim_frames):
    tmp, world = sim_frames
    # view-a is in our order; the same frames in procam order decode to nothing alike
    res = run_cli("process", "--captures", str(tmp / "caps" / "view-a"), "--calibration",
                  str(tmp / "truth.json"), "--out", str(tmp / "a.ply"))
    assert res.returncode == 0, res.stderr
    assert "read as one camera" in res.stdout and "camera_matrix" in res.stdout
    res = run_cli("process", "--captures", str(tmp / "caps" / "view-b"), "--calibration",
                  str(tmp / "truth.json"), "--order", "procam-calibration", "--out", str(tmp / "b.ply"))
    assert res.returncode == 0, res.stderr
    a, b = read_ply(tmp / "a.ply"), read_ply(tmp / "b.ply")
    d = world.distance_to_surface(a.points)
    print(f"{len(a)} points; distance to the true surface median {np.median(d):.3f} mm, "
          f"99 % {np.percentile(d, 99):.3f} mm; procam order {len(b)} points")
    assert len(a) > 150_000 and len(b) == len(a)
    np.testing.assert_allclose(b.points, a.points)
    # integer codes at half the camera's resolution: a projector pixel is 0.43 mm at 650 mm
    assert np.median(d) <= 0.35 and np.percentile(d, 99) <= 1.2


def test_process_captures_into_a_folder_writes_each_views_images(sim_frames):
    """--out FOLDER: view-000/ gets the cloud and its depth, coverage and confidence PNGs
    (scanner.view_maps), depth against the sim's true z."""
    from scanner.view_maps import read_depth_mm

    tmp, world = sim_frames
    out = tmp / "folder"
    res = run_cli("process", "--captures", str(tmp / "caps" / "view-a"), "--calibration",
                  str(tmp / "truth.json"), "--out", str(out))
    assert res.returncode == 0, res.stderr
    view = out / "view-000"
    assert f"wrote {view}/: cloud.ply, depth.png, coverage.png, confidence.png" in res.stdout
    cloud = read_ply(view / "cloud.ply")
    cov = cv2.imread(str(view / "coverage.png"), cv2.IMREAD_UNCHANGED)
    assert np.count_nonzero(cov) == len(cloud) > 150_000
    m = json.loads((out / "process.json").read_text())
    depth = read_depth_mm(view / "depth.png", m["view_maps"]["depth"]["unit_mm"])
    np.testing.assert_array_equal(np.isfinite(depth), cov > 0)
    err = np.abs(depth - world.ground_truth().points[..., 2])[cov > 0]
    print(f"--captures depth.png - true z: median {np.median(err):.3f} mm, p99 {np.percentile(err, 99):.3f} mm")
    assert np.median(err) < 0.35 and np.percentile(err, 99) < 1.5


def test_process_captures_wrong_order_finds_little(sim_frames):
    """Frames read in the wrong order decode to few and scattered points: the order matters."""
    tmp, world = sim_frames
    res = run_cli("process", "--captures", str(tmp / "caps" / "view-b"), "--calibration",
                  str(tmp / "truth.json"), "--out", str(tmp / "wrong.ply"), "--allow-empty")
    assert res.returncode == 0, res.stderr
    right = read_ply(tmp / "a.ply") if (tmp / "a.ply").is_file() else None
    wrong = read_ply(tmp / "wrong.ply")
    good = np.mean(world.distance_to_surface(wrong.points) < 1.0) if len(wrong) else 0.0
    print(f"wrong order: {len(wrong)} points, {100 * good:.1f} % within 1 mm of the surface")
    assert right is None or len(wrong) < 0.2 * len(right)
