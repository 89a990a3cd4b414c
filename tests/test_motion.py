"""Moving scenes (issue 11): the Salvi 1998 single shot against Gray code on a sphere
moving 100 mm/s at 600 mm (configs/scenes/vdi2634-moving.yaml), and Gray code's
still-scene test (scanner.codecs.motion): silent on every still sim configuration and on
the real captures, loud on the moving sphere, and a view that moved refused through the
CLI with its frames kept."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from scanner import build_rig
from scanner.codecs import GrayCodeCodec
from scanner.codecs.base import make_codec
from scanner.codecs.motion import TOLERANCE_DN, TOLERANCE_REL, pair_test
from scanner.codecs.motion_kernels import CONSISTENT, INCONSISTENT, UNTESTED
from scanner.config import TriangulationConfig, parse_rig
from scanner.controller import ScanController, capture_frames
from scanner.errors import SceneMotionError
from scanner.pipeline import ScanPipeline
from scanner.sync import capture_sequence
from scanner.triangulation import Triangulator
from scanner.types import CaptureStack
from sim.capture import capture_view
from sim.world import SimWorld

from .conftest import CONFIGS, ROOT, require_shared

MOVING = "scenes/vdi2634-moving.yaml"
SPEED = np.array([-100.0, 0.0, 0.0])  # mm/s, the right sphere's (the scene file's)
START = np.array([90.0, 0.0, 600.0])  # its centre at sim time 0
MOVER = 1  # its body index (the truth's object id)
RADIUS = 25.0
WORKING_MM = 600.0
PROJ = (1280, 800)


def rig_with(name: str, scene: str | None = None, camera_wh: tuple[int, int] | None = None,
             **codec) -> object:
    """A shipped rig, optionally with another scene, a smaller camera (same field of
    view) or codec settings."""
    data = yaml.safe_load((CONFIGS / name).read_text())
    if scene is not None:
        data["scene"] = scene
    if camera_wh is not None:
        lens = data["camera"]["lens"]
        s = camera_wh[0] / lens["size_wh"][0]
        lens.update(size_wh=list(camera_wh), fx=lens["fx"] * s, fy=lens["fy"] * s,
                    cx=lens["cx"] * s, cy=lens["cy"] * s)
    data["scan"]["codec"].update(codec)
    return data


def capture_timed(cfg):
    """One view through the sim devices with each frame's sim time (its exposure's start)."""
    codec = make_codec(cfg.scan.codec)
    view = capture_view(cfg, codec)
    return codec, view.stack, view.times, view.world, view.calibration


def sphere_error(points: np.ndarray, t: float) -> np.ndarray:
    """Distance of points to the moving sphere at sim time ``t`` (mm)."""
    return np.abs(np.linalg.norm(points - (START + SPEED * t), axis=1) - RADIUS)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# ---------------------------------------------------------------- the test itself
def test_pair_test_flags_exactly_the_pixels_whose_sums_stray():
    """A synthetic stack: white 150, black 10; each pair lights a pixel in one frame of
    the two. Pixels whose pair sums stray beyond the tolerance are flagged, the others
    not; shadowed and clipped pixels are not tested."""
    rng = np.random.default_rng(0)
    h, w, pairs = 40, 60, 5
    white, black = np.full((h, w), 150, np.int16), np.full((h, w), 10, np.int16)
    white[:, :4] = 20  # contrast 10: in shadow
    white[:, 4:8] = 252  # clipped
    frames = [white, black]
    for _ in range(pairs):
        on = rng.random((h, w)) < 0.5
        frames += [np.where(on, white, black), np.where(on, black, white)]
    frames = np.stack(frames)
    frames[2:] += rng.integers(-3, 4, frames[2:].shape).astype(np.int16)  # noise
    lit = np.zeros((h, w), bool)
    lit[:, 8:] = True
    tol = max(TOLERANCE_DN, TOLERANCE_REL * 140)  # 56 grey levels; the noise adds at most 6
    frames[7, 10:20, 10:20] += int(tol) + 24  # the third pair's inverse: its sum strays: flagged
    frames[4, 30:35, 30:35] += int(tol) - 16  # the second pair's pattern: within the tolerance
    frames = np.clip(frames, 0, 255).astype(np.uint8)
    report = pair_test(frames, 0, 1, [(i, i + 1) for i in range(2, 2 + 2 * pairs, 2)], 15.0,
                       0.005, step=1)
    expected = np.zeros((h, w), bool)
    expected[10:20, 10:20] = True
    assert report.tested == lit.sum() and report.inconsistent == 100
    np.testing.assert_array_equal(report.mask, expected)
    np.testing.assert_array_equal(report.state == UNTESTED, ~lit)
    assert report.moved and report.fraction == pytest.approx(100 / lit.sum())
    half = pair_test(frames, 0, 1, [(i, i + 1) for i in range(2, 12, 2)], 15.0, 0.005, step=2)
    assert half.tested == lit[::2].sum() and half.inconsistent == 50  # even rows only
    assert (half.state[1::2] == UNTESTED).all()
    assert set(np.unique(half.state[::2])) == {UNTESTED, CONSISTENT, INCONSISTENT}


def test_real_captures_are_still():
    """The five real Gray code captures of ../shared/data (a still board): no pixel at all
    inconsistent."""
    import cv2

    root = require_shared("procam-kamino410") / "sample_data"
    codec = GrayCodeCodec()
    for n in range(5):
        d = root / f"capture_{n}"
        imgs = [cv2.imread(str(d / f"graycode_{i:02d}.png"), cv2.IMREAD_GRAYSCALE) for i in range(42)]
        stack = CaptureStack(np.stack([imgs[i] for i in [40, 41] + list(range(40))]),
                             codec.pattern_names((1024, 768)))
        report = codec.stillness(stack, (1024, 768))
        print(f"real capture {n}: {report.inconsistent} of {report.tested} lit pixels inconsistent")
        assert report.tested > 400_000 and report.inconsistent == 0


def test_default_still_scene_never_triggers(sim_capture):
    """The default sim rig's validation scene (the session's shared capture)."""
    c = sim_capture
    report = c.codec.stillness(c.stack, c.projector_size)
    print(f"default still scene: {report.inconsistent} of {report.tested} lit pixels inconsistent")
    assert report.tested > 450_000 and report.inconsistent == 0 and not report.moved


@pytest.mark.slow
def test_other_still_configurations_never_trigger():
    """HDR (the glossy sphere clipped in one exposure, and fused from three), camera and
    projector defocus with stripe edges, the turntable's views: not one inconsistent
    pixel, so a limit of 0.5 % is far from any still scene. Half-size cameras (same
    field of view): the test is per pixel, and 640x512 still tests over 100,000 (the
    turntable's blob over 8,000)."""
    half = (640, 512)
    defocus = rig_with("sim-rig-edges.yaml", camera_wh=half)
    defocus["camera"]["defocus"] = {"focus_mm": 650, "aperture_mm": 8}
    defocus["projector"]["defocus"] = {"focus_mm": 600, "aperture_mm": 10}
    fused = rig_with("sim-rig-hdr.yaml", camera_wh=half)
    fused["scan"]["hdr"] = {"exposures_us": [4000.0, 16667.0, 100000.0]}
    cases = {"sim-rig-hdr, one exposure": rig_with("sim-rig-hdr.yaml", camera_wh=half),
             "sim-rig-hdr, fused 4/16.7/100 ms": fused, "sim-rig-edges + defocus": defocus}
    found = {}
    for name, data in cases.items():
        cfg = parse_rig(data, CONFIGS / "sim-rig.yaml")
        if cfg.scan.hdr is None:
            codec, stack, _, _, _ = capture_timed(cfg)
        else:
            with build_rig(cfg) as rig:
                controller = ScanController(rig)
                rig.projector.load(capture_sequence(controller.sequence))
                codec, stack = controller.codec, controller._capture_hdr().stack
        found[name] = codec.stillness(stack, PROJ)
    data = rig_with("sim-turntable.yaml", camera_wh=half)  # its scene is inline
    cfg = parse_rig(data, CONFIGS / "sim-turntable.yaml")
    codec = make_codec(cfg.scan.codec)
    with build_rig(cfg) as rig:
        seq = codec.generate(rig.projector.size_wh)
        rig.projector.load(capture_sequence(seq))
        for angle in (0, 135, 270):
            rig.turntable.move_to(np.radians(angle), 10.0)
            stack = capture_frames(rig, seq, cfg.scan.timeouts)
            found[f"sim-turntable at {angle} deg"] = codec.stillness(stack, PROJ)
    for name, report in found.items():
        print(f"{name}: {report.inconsistent} of {report.tested} lit pixels inconsistent")
        least = 8_000 if name.startswith("sim-turntable") else 100_000  # the blob is small
        assert report.tested > least and report.inconsistent == 0, name


# ---------------------------------------------------------------- the moving sphere
@pytest.fixture(scope="module")
def moving_gray():
    """Gray code's 44 frames of the moving scene at the rig's frame rate (one 16.7 ms
    exposure a frame), the still-scene test off so the view decodes; a 640x512 camera
    (same field of view), which still puts thousands of points on the sphere's path."""
    cfg = parse_rig(rig_with("sim-rig.yaml", MOVING, camera_wh=(640, 512), motion_limit=1),
                    CONFIGS / "sim-rig.yaml")
    return capture_timed(cfg)


@pytest.mark.slow
def test_gray_code_on_the_moving_sphere_is_detected_and_wrong(moving_gray):
    codec, stack, times, world, cal = moving_gray
    span = times[-1] - times[0]
    print(f"Gray code: 44 frames from {times[0]:.3f} s to {times[-1]:.3f} s: the sphere moves "
          f"{np.linalg.norm(SPEED) * span:.1f} mm")
    assert span == pytest.approx(43 / 60, rel=0.01)  # 60 Hz: one exposure a frame
    # where the moving sphere or its shadow on the plane is at any frame's time
    first_id, first_lit = world.centre_labels(times[0])
    path = first_id == MOVER
    for t in times[2::2]:
        ids, lit = world.centre_labels(t)
        path |= (ids == MOVER) | (lit != first_lit)
    checked = make_codec({**codec.params(), "motion_limit": 0.005})
    report = checked.stillness(stack, PROJ)
    import cv2

    near = cv2.dilate(path.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)  # 7 px
    on = (report.mask & near).sum() / report.inconsistent
    print(f"still-scene test: {report.inconsistent} of {report.tested} lit pixels inconsistent "
          f"({100 * report.fraction:.2f} %), {100 * on:.1f} % of them on or beside the path of the sphere or its shadow")
    assert report.moved and report.fraction > 10 * report.limit and on > 0.99
    # the cloud Gray code makes when the check is off
    pipeline = ScanPipeline.for_scan(cal, TriangulationConfig(method="ray-ray", max_gap_mm=1.5))
    cloud = pipeline.decode_view(0, 0.0, codec, stack, PROJ).cloud
    affected = near.ravel()[cloud.pixels]
    pts = cloud.points[affected].astype(np.float64)
    still_bodies = np.min([b.distance(pts) for k, b in enumerate(world.bodies) if k != MOVER], axis=0)
    sphere_any = np.min([sphere_error(pts, t) for t in times], axis=0)
    kindest = np.minimum(still_bodies, sphere_any)  # on some surface at some frame's time
    rest = world.distance_to_surface(cloud.points[~affected])  # the rest of the scene is still
    print(f"Gray code cloud: {len(pts)} points on or beside the path, RMS distance to the nearest "
          f"true surface at any frame's time {rms(kindest):.2f} mm ({100 * rms(kindest) / WORKING_MM:.2f} "
          f"% of 600 mm), {100 * np.mean(kindest > 1.0):.1f} % of them over 1 mm off; the "
          f"{len(rest)} points elsewhere: RMS {rms(rest):.3f} mm (Gray code's own, integer codes)")
    assert len(pts) > 5000 and rms(rest) < 0.45
    assert rms(kindest) > 0.001 * WORKING_MM
    mid = float(times[len(times) // 2])
    truth = world.ground_truth(mid)
    on = (truth.object_id.ravel()[cloud.pixels] == MOVER) & truth.pure.ravel()[cloud.pixels]
    dist = world.distance_to_surface(cloud.points[on])  # the bodies at mid-stack
    to_sphere = sphere_error(cloud.points[on].astype(np.float64), mid)
    print(f"at mid-stack ({mid:.3f} s): {on.sum()} points on the moving sphere's pixels, "
          f"RMS to the true surface {rms(dist):.2f} mm ({100 * rms(dist) / WORKING_MM:.2f} "
          f"%), to the sphere {rms(to_sphere):.1f} mm; the whole cloud {rms(world.distance_to_surface(cloud.points)):.3f} mm")
    assert on.sum() < 1000 and rms(dist) > 3 * 0.001 * WORKING_MM
    with pytest.raises(SceneMotionError, match=r"^view 3: the scene moved during the graycode stack \("):
        ScanPipeline.for_scan(cal, TriangulationConfig()).decode_view(3, 0.0, checked, stack, PROJ)


@pytest.mark.slow
def test_salvi1998_single_shot_on_the_moving_sphere():
    """Four single frames of the moving scene a quarter of a second apart (the sphere
    travels 74 mm): each frame's cloud within 0.1 % of the working distance (RMS distance
    to the true surface at that frame's time, the measure of the static target), and so
    are its points on the moving sphere."""
    cfg = parse_rig(rig_with("sim-rig-salvi1998.yaml", MOVING), CONFIGS / "sim-rig-salvi1998.yaml")
    codec = make_codec(cfg.scan.codec)
    on_sphere, off_sphere = [], []
    with build_rig(cfg) as rig:
        seq = codec.generate(rig.projector.size_wh)
        rig.projector.load(capture_sequence(seq))
        world = rig.backend(SimWorld)
        tri = Triangulator(rig.calibration(), "ray-plane", 1.5)
        for k in range(4):
            stack = capture_frames(rig, seq, cfg.scan.timeouts)
            assert codec.stillness(stack, PROJ) is None  # one frame: nothing to compare
            t = world.time  # the frame's (its exposure's start)
            truth = world.ground_truth(t)
            cloud = tri(codec.decode(stack, PROJ))
            dist = world.distance_to_surface(cloud.points)  # the bodies at time t
            mover = truth.object_id.ravel()[cloud.pixels] == MOVER
            to_sphere = sphere_error(cloud.points[mover].astype(np.float64), t)
            print(f"Salvi 1998 frame at {t:.3f} s (sphere at x = {(START + SPEED * t)[0]:.1f} mm): "
                  f"{len(cloud)} points, RMS to the true surface {rms(dist):.4f} mm "
                  f"({100 * rms(dist) / WORKING_MM:.4f} %); {mover.sum()} on the moving sphere's "
                  f"pixels, RMS {rms(dist[mover]) if mover.any() else float('nan'):.4f} mm "
                  f"({(to_sphere > 2).sum()} of them over 2 mm from the sphere)")
            assert len(cloud) > 14_000 and rms(dist) <= 0.001 * WORKING_MM
            on_sphere.append(dist[mover])
            off_sphere.append(to_sphere)
            world.clock.sleep(0.23)
    on, far = np.concatenate(on_sphere), np.concatenate(off_sphere)
    near = far[far <= 2]
    print(f"moving sphere over the four frames: {len(on)} points, RMS to the true surface "
          f"{rms(on):.4f} mm ({100 * rms(on) / WORKING_MM:.4f} %); to the sphere itself "
          f"{rms(near):.4f} mm without the {len(far) - len(near)} limb points over 2 mm off")
    assert len(on) > 500 and rms(on) <= 0.001 * WORKING_MM and rms(near) <= 0.001 * WORKING_MM


# ---------------------------------------------------------------- through the CLI
def run_cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scanner", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def one_line_error(res: subprocess.CompletedProcess, code: int) -> str:
    assert res.returncode == code, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scanner: error: "), res.stderr
    return lines[0]


def small_moving_rig(tmp_path, **codec) -> object:
    """The default rig with a 320x256 camera (same field of view) on the moving scene."""
    data = rig_with("sim-rig.yaml", str(CONFIGS / MOVING), camera_wh=(320, 256), **codec)
    path = tmp_path / f"rig-{len(codec)}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_view_that_moved_is_refused_through_the_cli_with_its_frames_kept(tmp_path):
    """capture: exit 5, one line naming the view and where its frames are, no cloud; the
    frames all on disk. process: a session captured with the check off is refused with
    the check on (nothing overwritten) and decoded with it off."""
    out = tmp_path / "moved"
    line = one_line_error(run_cli("capture", "--rig", small_moving_rig(tmp_path), "--out", out,
                                  "--quiet"), 5)
    print(line)
    assert "view 0: the scene moved during the graycode stack (" in line
    assert "of lit pixels inconsistent with a still scene; limit 0.50 %" in line
    assert line.endswith(f"frames kept in {out / 'view-000'}; 'scanner capture --resume' scans "
                         "the view again")
    pct = float(line.split("stack (")[1].split(" %")[0])
    assert pct > 2.0
    m = json.loads((out / "session.json").read_text())
    assert m["status"].startswith("failed: view 0: the scene moved") and m["views"] == []
    frames = np.load(out / "view-000" / "frames.npy")
    assert frames.shape == (44, 256, 320) and m["frame_store"]["written"] == {"0": 44}
    assert not (out / "view-000" / "cloud.ply").exists() and not (out / "scan.ply").exists()
    # the same frames pass through process only with the check off
    kept = tmp_path / "kept"
    res = run_cli("capture", "--rig", small_moving_rig(tmp_path, motion_limit=1), "--out", kept,
                  "--quiet")
    assert res.returncode == 0, res.stderr
    np.testing.assert_array_equal(np.load(kept / "view-000" / "frames.npy"), frames)
    before = (kept / "view-000" / "cloud.ply").read_bytes()
    line = one_line_error(run_cli("process", kept, "--set", "motion_limit=0.005"), 5)
    assert line.startswith(f"scanner: error: view 0: the scene moved during the graycode stack ({pct:.1f} %")
    assert (kept / "view-000" / "cloud.ply").read_bytes() == before
    assert json.loads((kept / "session.json").read_text())["codec"]["motion_limit"] == 1
    res = run_cli("process", kept)
    assert res.returncode == 0, res.stderr
