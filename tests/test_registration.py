"""Registration (issue 12): the sim turntable's angle error and scan sets, pairwise ICP,
Pulli's global step and the pose graph, free-hand coarse alignment, the ``register``
scan stage and ``scanner register``, against the sim's true pose of every view."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from scanner import ScanController, build_rig, load_rig, read_ply
from scanner.config import RigConfig
from scanner.errors import ConfigError, RegistrationError
from scanner.geometry import make_transform, rotation_angle_deg, rotation_from_rotvec
from scanner.pipeline import table_from_camera
from scanner.registration import reg_view, register_views
from scanner.geometry import rigid_fit
from scanner.stage_config import RegistrationConfig
from sim.devices import SimTurntable
from sim.world import SimWorld

from .conftest import CONFIGS, ROOT

SCALE = 0.5  # the sim camera at half size (640 x 512): four times fewer pixels to render
TABLE_CLEARANCE_MM = 8.0  # the sim table top lies within -4..+5 mm of the axis point


def small_rig(name: str, **scan) -> RigConfig:
    """A shipped turntable rig with the camera at half size (same field of view) and the
    scan plan's fields replaced by ``scan``."""
    data = load_rig(CONFIGS / name).model_dump(mode="json")
    cam = data["cameras"]["camera"]
    lens = cam["lens"]
    w, h = lens["size_wh"]
    lens.update(size_wh=[int(w * SCALE), int(h * SCALE)], fx=lens["fx"] * SCALE, fy=lens["fy"] * SCALE,
                cx=(lens["cx"] + 0.5) * SCALE - 0.5, cy=(lens["cy"] + 0.5) * SCALE - 0.5)
    data["scan"].update(scan)
    return RigConfig.model_validate(data)


WINDOW = (300, 296, 720, 400)  # x, y, width, height: every pixel that sees object or table


def window_rig(name: str, **scan) -> RigConfig:
    """A shipped turntable rig with its camera cut to the sensor window ``WINDOW`` (full
    resolution, the same pixels' rays: only the principal point moves) and the scan
    plan's fields replaced by ``scan``: a full-size scan's points for 22 % of its pixels."""
    data = load_rig(CONFIGS / name).model_dump(mode="json")
    lens = data["cameras"]["camera"]["lens"]
    x, y, w, h = WINDOW
    lens.update(size_wh=[w, h], cx=lens["cx"] - x, cy=lens["cy"] - y)
    data["scan"].update(scan)
    return RigConfig.model_validate(data)


class Scan:
    """A sim scan with the truth of every view (the sim turntable's log)."""

    def __init__(self, cfg: RigConfig, out, body: str = "blob") -> None:
        self.body = body  # the scene body whose true poses are the truth
        with build_rig(cfg) as rig:
            self.ctl = ScanController(rig, out_dir=out, save_frames=False)
            self.result = self.ctl.run()
            self.world = rig.backend(SimWorld)
        self.root = out
        self.moves = list(self.world.moves)
        self.calibration = self.ctl.calibration
        self.origin = table_from_camera(self.calibration, 0.0) @ self.moves[0].poses[body]

    def true_pose(self, view: int) -> np.ndarray:
        """True scan_from_view: the object's frame at view 0 (turntable frame) from view's camera."""
        return self.origin @ np.linalg.inv(self.moves[view].poses[self.body])

    def pose_errors(self, poses: dict[int, np.ndarray], anchor: int | None) -> dict[int, tuple[float, float]]:
        """Per view: rotation (deg) and RMS displacement of its points (mm) of its pose
        relative to ``anchor`` against the truth's; ``anchor`` None: of its pose after the
        rigid transform that best fits all the views' points to their true places (the
        scan's frame is free either way)."""
        out = {}
        if anchor is None:
            pts = {v: self.result.view_clouds[v].points[::20].astype(np.float64) for v in poses}
            src = np.concatenate([p @ poses[v][:3, :3].T + poses[v][:3, 3] for v, p in pts.items()])
            t = {v: self.true_pose(v) for v in poses}
            dst = np.concatenate([p @ t[v][:3, :3].T + t[v][:3, 3] for v, p in pts.items()])
            gauge = rigid_fit(src, dst)
        for v, pose in poses.items():
            if anchor is None:
                est, true = gauge @ pose, self.true_pose(v)
            else:
                est = np.linalg.inv(poses[anchor]) @ pose
                true = np.linalg.inv(self.true_pose(anchor)) @ self.true_pose(v)
            e = np.linalg.inv(true) @ est
            pts = self.result.view_clouds[v].points.astype(np.float64)
            d = pts @ e[:3, :3].T + e[:3, 3] - pts
            out[v] = (rotation_angle_deg(e[:3, :3]), float(np.sqrt(np.mean((d**2).sum(axis=1)))))
        return out

    def merged_rms(self, poses: dict[int, np.ndarray], anchor: int, keep=None) -> float:
        """RMS distance (mm) of every view's points, put in the anchor view's camera frame by
        ``poses``, to the true surface at the anchor view."""
        self.world.restore(self.moves[anchor])
        parts = []
        for v, pose in poses.items():
            m = np.linalg.inv(poses[anchor]) @ pose
            pts = self.result.view_clouds[v].points.astype(np.float64)
            if keep is not None:
                pts = pts[keep[v]]
            parts.append(pts @ m[:3, :3].T + m[:3, 3])
        d = self.world.distance_to_surface(np.concatenate(parts))
        return float(np.sqrt(np.mean(d**2)))

    def reg_views(self, priors: dict[int, np.ndarray], clearance: float | None = None):
        views = []
        for v, cloud in self.result.view_clouds.items():
            keep = None
            if clearance is not None:
                p = self.true_pose(v)
                keep = (cloud.points.astype(np.float64) @ p[:3, :3].T + p[:3, 3])[:, 2] > clearance
            views.append(reg_view(v, self.ctl.plan.set_of_view(v), cloud.points, priors[v], keep))
        return views


def perturbed(pose: np.ndarray, rng: np.random.Generator, deg: float = 2.0, mm: float = 2.0) -> np.ndarray:
    """``pose`` turned by ``deg`` about a random axis through the scan frame's origin (on
    the turntable axis, at the object) and shifted ``mm`` in a random direction."""
    axis, shift = rng.normal(size=3), rng.normal(size=3)
    axis, shift = axis / np.linalg.norm(axis), shift / np.linalg.norm(shift)
    return make_transform(rotation_from_rotvec(axis * np.radians(deg)), shift * mm) @ pose


def report(what: str, errors: dict[int, tuple[float, float]]) -> tuple[float, float]:
    deg = max(e[0] for e in errors.values())
    mm = max(e[1] for e in errors.values())
    print(f"{what}: worst view {deg:.4f} deg, {mm:.4f} mm; "
          + ", ".join(f"{v}: {e[0]:.3f}/{e[1]:.3f}" for v, e in sorted(errors.items())))
    return deg, mm


@pytest.fixture(scope="module")
def turntable(tmp_path_factory) -> Scan:
    """One 8-view scan of the sim turntable with backlash and random angle errors, Gray
    code with stripe edges at full resolution (the camera cut to the window that sees the
    scene), registered by the scan plan's register stage (Pulli), shared by the tests here."""
    cfg = window_rig("sim-turntable.yaml", stages=["register"])
    data = cfg.model_dump(mode="json")
    data["turntable"]["angle_error"] = {"backlash_deg": 0.5, "random_deg": 0.1, "seed": 3}
    data["scan"]["codec"]["edges"] = True
    return Scan(RigConfig.model_validate(data), tmp_path_factory.mktemp("reg") / "tt")


# ------------------------------------------------------------------ sim realism
def test_sim_turntable_angle_error_is_backlash_plus_seeded_noise():
    cfg = load_rig(CONFIGS / "sim-turntable.yaml")
    data = cfg.model_dump(mode="json")
    data["turntable"]["angle_error"] = {"backlash_deg": 0.4, "random_deg": 0.05, "seed": 11}
    cfg = RigConfig.model_validate(data)

    def moves(commands):
        world = SimWorld(cfg)
        table = SimTurntable(cfg.turntable, world=world)
        table.open()
        reported = [table.move_to(np.radians(a), 60.0) for a in commands]
        table.close()
        return np.degrees(reported), np.degrees([m.true_rad for m in world.moves])

    up = [0, 45, 90, 135, 180, 225, 270, 315]
    reported, true = moves(up)
    assert reported == pytest.approx(up)  # the table reports what it was told
    err = true - np.array(up)
    assert abs(err[0]) < 0.2  # no travel yet: no backlash, the random error only
    assert np.mean(err[1:]) == pytest.approx(-0.2, abs=0.06)  # lags half the backlash behind
    assert 0.01 < np.std(err[1:]) < 0.12
    _, again = moves(up)
    assert np.array_equal(true, again)  # seeded
    _, down = moves([90, 45])  # the way back: the lag changes side
    assert down[1] - 45 == pytest.approx(0.2, abs=0.2)
    exact = load_rig(CONFIGS / "sim-turntable.yaml")  # no angle_error: exact, as before
    world = SimWorld(exact)
    table = SimTurntable(exact.turntable, world=world)
    table.open()
    table.move_to(np.radians(45), 60.0)
    assert world.moves[0].true_rad == np.radians(45)


def test_scan_sets_fill_the_angles_and_the_sim_places_the_object():
    cfg = load_rig(CONFIGS / "sim-turntable-sets.yaml")
    assert len(cfg.scan.angles_deg) == 16 and cfg.scan.stages == ["register"]
    assert [cfg.scan.set_of_view(v) for v in (0, 7, 8, 15)] == [0, 0, 1, 1]
    assert RigConfig.model_validate(cfg.model_dump(mode="json")).scan == cfg.scan  # session.json round trip
    world = SimWorld(cfg)
    before, table = world.body_poses()["blob"], world.body_poses()["table-top"]
    world.place_set("turned-over")
    after = world.body_poses()["blob"]
    assert rotation_angle_deg(after[:3, :3] @ before[:3, :3].T) == pytest.approx(180.0)
    assert np.allclose(after[:3, 3], before[:3, 3])
    assert np.array_equal(world.body_poses()["table-top"], table)  # the table stays
    world.place_set("upright")
    assert np.allclose(world.body_poses()["blob"], before)
    data = cfg.model_dump(mode="json")
    data["scan"]["angles_deg"] = [0.0, 90.0]
    with pytest.raises(ValueError, match="in sets or in angles_deg"):
        RigConfig.model_validate(data)


def test_set_poses_must_name_a_scene_body(tmp_path):
    text = (CONFIGS / "sim-turntable-sets.yaml").read_text().replace("      blob: {rotvec_deg", "      blobb: {rotvec_deg")
    (tmp_path / "objects").symlink_to(CONFIGS / "objects")
    (tmp_path / "rig.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"set_poses\.turned-over\.blobb.*no scene object"):
        load_rig(tmp_path / "rig.yaml")


# ------------------------------------------------------------------ registration
@pytest.mark.slow
@pytest.mark.parametrize("method", ["pulli", "posegraph"])
def test_registration_from_a_prior_off_by_2_degrees_and_2_mm(turntable, method):
    rng = np.random.default_rng(5)
    priors = {v: perturbed(turntable.true_pose(v), rng) for v in turntable.result.view_clouds}
    before = report(f"{method}: prior", turntable.pose_errors(priors, 0))
    assert before[0] > 1.5
    res = register_views(turntable.reg_views(priors), RegistrationConfig(method=method), use_prior=True)
    deg, mm = report(f"{method}: registered", turntable.pose_errors(res.poses, res.report["anchor"]))
    fit_deg, fit_mm = report(f"{method}: registered, best-fit frame", turntable.pose_errors(res.poses, None))
    loop = res.report["loop_closure"]
    print(f"{method}: loop closure chained {loop['chained']}, registered {loop['registered']}; "
          f"sample RMS {res.report['sample_rms_mm']}; {res.report['timings']}")
    rms = turntable.merged_rms(res.poses, res.report["anchor"])
    print(f"{method}: merged RMS to the true surface {rms:.4f} mm "
          f"(true poses {turntable.merged_rms({v: turntable.true_pose(v) for v in range(8)}, 0):.4f})")
    # the target, relative to the anchor view (the harder frame: the anchor's own
    # error counts in every view's) and after the best rigid fit of the whole scan to the truth
    assert deg <= 0.05 and mm <= 0.1
    assert fit_deg <= 0.05 and fit_mm <= 0.1
    assert rms <= 0.15
    assert loop["registered"]["mm"] < loop["chained"]["mm"]
    assert all(p["overlap"] >= 0.4 for p in res.report["pairs"])
    assert len(res.report["pairs"]) >= 8  # the ring of neighbours at least


def test_free_hand_coarse_alignment_by_features():
    """No prior: two overlapping parts of an object (the sim's blob and a block beside it,
    sampled from their true surfaces), the second turned 70 degrees and moved 30 mm, are
    found by FPFH + RANSAC and ICP."""
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(CONFIGS / "objects" / "blob.ply"))
    block = o3d.geometry.TriangleMesh.create_box(30.0, 20.0, 50.0).translate((45.0, -10.0, -20.0))
    o3d.utility.random.seed(1)
    pts = np.concatenate([np.asarray(mesh.sample_points_uniformly(30000).points),
                          np.asarray(block.sample_points_uniformly(10000).points)]) + [0.0, 0.0, 600.0]
    a, b = pts[pts[:, 0] < 20], pts[pts[:, 0] > -25]
    move = make_transform(rotation_from_rotvec(np.radians([10.0, 70.0, -5.0])), [30.0, -10.0, 5.0])
    b_moved = b @ move[:3, :3].T + move[:3, 3]
    views = [reg_view(0, 0, a, np.eye(4)), reg_view(1, 0, b_moved, np.eye(4))]
    res = register_views(views, RegistrationConfig(prior="none"), use_prior=False)
    rel = np.linalg.inv(res.poses[0]) @ res.poses[1]  # view 1 into view 0: should undo ``move``
    e = rel @ move
    d = b @ e[:3, :3].T + e[:3, 3] - b
    deg, mm = rotation_angle_deg(e[:3, :3]), float(np.sqrt(np.mean((d**2).sum(axis=1))))
    print(f"free-hand (features, no prior): {deg:.4f} deg, {mm:.4f} mm; {res.report['coarse']}")
    assert res.report["prior"] == "none" and len(res.report["coarse"]) == 1
    assert deg < 0.1 and mm < 0.2  # the free-hand target


def test_verification_picks_the_candidate_that_fits_not_the_first():
    """Two views of the sampled blob, 40 deg apart about its centre: handed a wrong
    hypothesis (70 deg off) with more inliers before a rough right one (5 deg, 3 mm off),
    verification scores each by its near fraction after a fine ICP and picks the right
    one; a min_verified no alignment reaches refuses the views in one line."""
    import open3d as o3d

    from scanner.registration.clouds import estimate_normals
    from scanner.registration.verify import levels, verify_alignment

    mesh = o3d.io.read_triangle_mesh(str(CONFIGS / "objects" / "blob.ply"))
    o3d.utility.random.seed(2)
    pts = np.asarray(mesh.sample_points_uniformly(40000).points)
    turn = make_transform(rotation_from_rotvec(np.radians([0.0, 40.0, 0.0])), [0.0, 0.0, 0.0])
    turned = np.asarray(mesh.sample_points_uniformly(40000).points) @ turn[:3, :3].T  # other samples
    a, b = pts[pts[:, 2] < 5], turned[turned[:, 2] < 5]  # the blob, and turned 40 deg, from one side
    cfg = RegistrationConfig(prior="none", coarse_starts=0)
    la, lb = (levels(p, estimate_normals(p), cfg) for p in (a, b))
    true = np.linalg.inv(turn)  # a_from_b
    rough = make_transform(rotation_from_rotvec(np.radians([3.0, -4.0, 0.0])), [2.0, -2.0, 1.0]) @ true
    wrong = make_transform(rotation_from_rotvec(np.radians([0.0, 70.0, 0.0])), [0.0, 0.0, 0.0]) @ true
    res = verify_alignment(lb, la, cfg, 0, [(wrong, 900), (rough, 100)])
    e = np.linalg.inv(true) @ res.transform
    print(f"verified: {res.record()}; {rotation_angle_deg(e[:3, :3]):.4f} deg off")
    assert res.winner == "features" and res.rank == 1  # the second hypothesis, not the first
    assert rotation_angle_deg(e[:3, :3]) < 0.1 and np.linalg.norm(e[:3, 3]) < 0.2
    assert res.score > 0.5 and res.runner_up < 0.5 * res.score  # the right one by far
    again = verify_alignment(lb, la, cfg, 0, [(wrong, 900), (rough, 100)])
    assert np.allclose(again.transform, res.transform, rtol=0, atol=1e-9) and again.score == res.score  # seeded
    views = [reg_view(0, 0, a + [0, 0, 600], np.eye(4)), reg_view(1, 0, b + [0, 0, 600], np.eye(4))]
    with pytest.raises(RegistrationError, match="no verified alignment.*min_verified 0.99"):
        register_views(views, RegistrationConfig(prior="none", min_verified=0.99), use_prior=False)


def test_verification_tries_the_starts_only_while_they_can_matter():
    """The sampled blob's two views 40 deg apart, with a wrong and a rough right feature
    hypothesis: the coarse_starts are refined only while verify_candidates has room after
    the feature candidates, and not once one verifies at verify_accept; skipping them
    keeps the same winner (to Open3D's parallel sums); with them the right alignment still wins."""
    import open3d as o3d

    from scanner.registration.clouds import estimate_normals
    from scanner.registration.verify import levels, verify_alignment

    mesh = o3d.io.read_triangle_mesh(str(CONFIGS / "objects" / "blob.ply"))
    o3d.utility.random.seed(2)
    pts = np.asarray(mesh.sample_points_uniformly(20000).points)
    turn = make_transform(rotation_from_rotvec(np.radians([0.0, 40.0, 0.0])), [0.0, 0.0, 0.0])
    turned = np.asarray(mesh.sample_points_uniformly(20000).points) @ turn[:3, :3].T
    a, b = pts[pts[:, 2] < 5], turned[turned[:, 2] < 5]
    base = RegistrationConfig(prior="none", coarse_starts=0)
    la, lb = (levels(p, estimate_normals(p), base) for p in (a, b))
    true = np.linalg.inv(turn)
    rough = make_transform(rotation_from_rotvec(np.radians([3.0, -4.0, 0.0])), [2.0, -2.0, 1.0]) @ true
    wrong = make_transform(rotation_from_rotvec(np.radians([0.0, 70.0, 0.0])), [0.0, 0.0, 0.0]) @ true
    hyps = [(wrong, 900), (rough, 100)]

    def run(**kw):
        res = verify_alignment(lb, la, base.model_copy(update=kw), 0, hyps)
        e = np.linalg.inv(true) @ res.transform
        return res, rotation_angle_deg(e[:3, :3]), float(np.linalg.norm(e[:3, 3]))

    without, deg0, mm0 = run()
    assert without.candidates == 3 and deg0 < 0.1 and mm0 < 0.2  # two hypotheses and Open3D's RANSAC
    full, _, _ = run(coarse_starts=24, verify_candidates=2)  # the feature candidates fill both places
    assert full.candidates == 3 and full.verified == 2
    assert without.score > 0.3 and without.runner_up < 0.5 * without.score
    accepted, _, _ = run(coarse_starts=24, verify_accept=round(without.score - 0.01, 2))  # reached
    assert accepted.candidates == 3 and np.allclose(accepted.transform, without.transform, rtol=0, atol=1e-9)
    tried, deg, mm = run(coarse_starts=24, verify_accept=0.99)  # none reaches 0.99: the starts too
    print(f"without starts {without.record()}, with {tried.record()}: {deg:.4f} deg, {mm:.4f} mm")
    assert tried.candidates == 27 and tried.verified == 8 and deg < 0.1 and mm < 0.2
    assert tried.score >= without.score


@pytest.mark.slow
def test_free_hand_registration_of_the_turntable_scan(turntable):
    """No prior at all (every view starts at the identity): the scan's 8 views, the
    object's points alone (moved by hand, the object has no table turning with it; the
    table's plane would also verify wrong turns about it), are coarse-aligned by verified
    candidates one view at a time, then registered as from a prior (pairwise ICP, Pulli,
    the final pass); every view's pose against the truth."""
    views = turntable.reg_views({v: np.eye(4) for v in range(8)}, clearance=TABLE_CLEARANCE_MM)
    # turntable_model axis asks for priors this has not: skipped, and the report says so
    res = register_views(views, RegistrationConfig(prior="none", turntable_model="axis"), use_prior=False)
    assert res.report["turntable_model"]["model"] == "free" and "no turntable prior" in \
        res.report["turntable_model"]["skipped"]
    deg, mm = report("free-hand", turntable.pose_errors(res.poses, res.report["anchor"]))
    fit_deg, fit_mm = report("free-hand, best-fit frame", turntable.pose_errors(res.poses, None))
    coarse = res.report["coarse"]
    for c in coarse:
        print(f"  coarse {c}")
    print(f"free-hand: verified {res.report['verified']}; {res.report['timings']}")
    assert res.report["prior"] == "none" and sum(c["placed"] for c in coarse) == 7  # a tree over 8 views
    assert all(c["score"] >= 0.3 for c in coarse if c["placed"])
    assert min(res.report["verified"].values()) >= 0.3
    assert deg <= 0.1 and mm <= 0.2  # the free-hand target, relative to the anchor view
    assert fit_deg <= 0.1 and fit_mm <= 0.2


@pytest.mark.slow
def test_register_stage_in_a_scan(turntable):
    result = turntable.result
    assert result.status == "complete"
    rep = result.stage_reports["register"]
    commanded = {v: table_from_camera(turntable.calibration, np.radians(45 * v)) for v in range(8)}
    before = report("turntable prior (backlash, random)", turntable.pose_errors(commanded, rep["anchor"]))
    manifest = json.loads((turntable.root / "session.json").read_text())
    poses = {r["index"]: np.array(r["scan_from_view"]) for r in manifest["views"]}
    after = report("register stage", turntable.pose_errors(poses, rep["anchor"]))
    assert manifest["register"]["method"] == "pulli"
    assert before[0] > 0.15 and after[0] <= 0.05 and after[1] <= 0.1
    rms_before = turntable.merged_rms(commanded, rep["anchor"])
    rms_after = turntable.merged_rms(poses, rep["anchor"])
    print(f"merged RMS to the true surface: turntable prior {rms_before:.4f} mm, registered {rms_after:.4f} mm "
          f"(true poses {turntable.merged_rms({v: turntable.true_pose(v) for v in range(8)}, 0):.4f})")
    assert rms_after <= 0.15 < rms_before
    scan = read_ply(turntable.root / "scan.ply")
    assert len(scan) == sum(len(c) for c in result.view_clouds.values())


@pytest.mark.slow
def test_registration_is_deterministic(turntable):
    three = [v for v in turntable.reg_views({v: turntable.true_pose(v) for v in range(8)}) if v.index in (0, 1, 2)]
    cfg = RegistrationConfig(seed=4)
    a = register_views(three, cfg, use_prior=True)
    b = register_views(three, cfg, use_prior=True)
    # seeded sampling and coarse alignment; Open3D's parallel sums are not bit-exact
    assert all(np.allclose(a.poses[v], b.poses[v], rtol=0, atol=1e-9) for v in (0, 1, 2))
    assert a.report["pairs"] == b.report["pairs"]


def test_views_that_do_not_overlap_are_refused():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-20, 20, size=(3000, 3)) * [1, 1, 0.05] + [0, 0, 600]
    views = [reg_view(0, 0, pts, np.eye(4)), reg_view(1, 0, pts + [500, 0, 0], np.eye(4))]
    with pytest.raises(RegistrationError, match="001: too little overlap"):
        register_views(views, RegistrationConfig(), use_prior=True)
    with pytest.raises(RegistrationError, match="at least two views"):
        register_views(views[:1], RegistrationConfig(), use_prior=True)


# ------------------------------------------------------------------ the CLI
def scanner(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scanner", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)


@pytest.mark.slow
def test_cli_register_writes_transforms_and_scan(turntable, tmp_path):
    """``scanner register --method posegraph --turntable-model axis`` (one run for both
    options): the transforms and the scan written; the views turn about one fitted axis
    (the sim's calibration is its truth: the fitted axis within 0.05 deg and 0.1 mm of
    it), each view's angle against the commanded one shows the table's backlash (0.5
    deg), and the worst view within 0.03 deg / 0.05 mm of its true pose vs the anchor
    (measured 0.0135 / 0.0196; free poses, pulli, on this scan: 0.035 / 0.043)."""
    root = tmp_path / "copy"
    shutil.copytree(turntable.root, root)
    (root / "scan.ply").unlink()
    run = scanner("register", str(root), "--method", "posegraph", "--turntable-model", "axis")
    assert run.returncode == 0, run.stderr
    assert "loop closure" in run.stdout and "wrote" in run.stdout and "turntable axis fitted" in run.stdout
    m = json.loads((root / "session.json").read_text())
    assert m["register"]["method"] == "posegraph" and m["register"]["by"] == "scanner register"
    model = m["register"]["turntable_model"]
    assert model["model"] == "axis" and m["register"]["config"]["turntable_model"] == "axis"
    assert model["vs_calibrated_deg"] <= 0.05 and model["offset_mm"] <= 0.1
    ref = turntable.moves[model["sets"]["0"]].true_rad  # the angles are from the set's reference view
    off = [(x["fitted_deg"] - np.degrees(turntable.moves[x["index"]].true_rad - ref) + 180) % 360 - 180
           for x in model["views"]]
    print(f"turntable model: axis {model['vs_calibrated_deg']} deg, {model['offset_mm']} mm from the "
          f"calibrated (true) one; angles vs true {np.round(off, 4)}")
    assert max(np.abs(off)) <= 0.03
    assert max(abs(x["error_deg"]) for x in model["views"]) > 0.3  # backlash: off the commanded
    poses = {r["index"]: np.array(r["scan_from_view"]) for r in m["views"]}
    deg, mm = report("scanner register --method posegraph --turntable-model axis",
                     turntable.pose_errors(poses, m["register"]["anchor"]))
    assert deg <= 0.03 and mm <= 0.05
    assert len(read_ply(root / "scan.ply")) == sum(r["points"] for r in m["views"])


def test_cli_register_errors_are_one_line(tmp_path):
    run = scanner("register", str(tmp_path / "nothing"))
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "no session.json" in run.stderr
    assert "Traceback" not in run.stderr
    run = scanner("register", str(tmp_path / "nothing"), "--max-incidence-deg", "steep")
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert "--max-incidence-deg: expected a number or none, got 'steep'" in run.stderr


def test_cli_register_max_incidence_none_overrides_the_rig(monkeypatch):
    """``--max-incidence-deg none`` reaches the registration as None, a number as that
    number, and the settings take it over a rig's value (the concave rig ships 70)."""
    import scanner.register_session as register_session
    from scanner import cli

    plan = load_rig(CONFIGS / "sim-turntable-concave.yaml").scan
    assert register_session.registration_config(plan, {}).max_incidence_deg == 70
    assert register_session.registration_config(plan, {"max_incidence_deg": None}).max_incidence_deg is None
    with pytest.raises(ConfigError, match="max_incidence_deg"):
        register_session.registration_config(plan, {"max_incidence_deg": 120.0})

    seen = []

    def stop(root, overrides):
        seen.append(overrides)
        raise ConfigError("stop here")

    monkeypatch.setattr(cli, "_open_session_first", lambda root: None)
    monkeypatch.setattr(register_session, "register_session", stop)
    for value, expected in (("none", None), ("NONE", None), ("65", 65.0)):
        assert cli.main(["register", "somewhere", "--max-incidence-deg", value]) == 2
        assert seen[-1] == {"max_incidence_deg": expected}


@pytest.mark.slow
def test_cli_register_refuses_too_little_overlap_and_one_view(turntable, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(turntable.root, root)
    before = (root / "session.json").read_bytes()
    run = scanner("register", str(root), "--min-overlap", "0.99")
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert "too little overlap" in run.stderr and "Traceback" not in run.stderr
    assert (root / "session.json").read_bytes() == before  # nothing written
    run = scanner("register", str(root), "--min-overlap", "2")
    assert run.returncode == 2 and "min_overlap" in run.stderr and run.stderr.count("\n") == 1
    m = json.loads(before)
    m["views"] = m["views"][:1]
    (root / "session.json").write_text(json.dumps(m))
    run = scanner("register", str(root))
    assert run.returncode == 2 and "at least two finished views" in run.stderr


@pytest.mark.slow
def test_two_sets_upright_and_turned_over(tmp_path):
    """The object scanned upright, then turned over by the sim's hand: the sets are
    aligned to each other by features (no prior between them), then every view by ICP
    and Pulli's global step, by the rig's own register stage. The turned-over set has
    more views (its views are the most connected, and it is the larger group), yet the
    scan frame is the first set's table frame: the object stands upright in it."""
    angles = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]
    over = [0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0]
    base = load_rig(CONFIGS / "sim-turntable-sets.yaml").scan
    sets = [s.model_copy(update={"angles_deg": a}).model_dump() for s, a in zip(base.sets, (angles, over))]
    cfg = small_rig("sim-turntable-sets.yaml", sets=sets, angles_deg=angles + over)
    scan = Scan(cfg, tmp_path / "sets")
    assert [m.scan_set for m in scan.moves] == ["upright"] * 6 + ["turned-over"] * 7
    rep = scan.result.stage_reports["register"]
    assert len(rep["coarse"]) == 1 and rep["table_left_out"]
    m = json.loads((tmp_path / "sets" / "session.json").read_text())
    assert [r["set"] for r in m["views"]] == [0] * 6 + [1] * 7
    poses = {r["index"]: np.array(r["scan_from_view"]) for r in m["views"]}
    deg, mm = report("two sets", scan.pose_errors(poses, rep["anchor"]))
    # the scan frame against the truth's (set 0's table frame at angle 0), no best fit: the
    # tilt of each view's up axis (the turntable's z), and how far set 0's views moved from
    # their turntable priors (the table's angle errors and the registration's correction)
    z = np.array([0.0, 0.0, 1.0])
    tilt = {v: float(np.degrees(np.arccos(np.clip((p[:3, :3] @ np.linalg.inv(scan.true_pose(v))[:3, :3] @ z) @ z,
                                                  -1, 1)))) for v, p in poses.items()}
    moved = [(r["change_deg"], r["change_mm"]) for r in rep["views"] if r["set"] == 0]
    print(f"two sets: anchor view {rep['anchor']}, frame {rep['frame']}; up-axis tilt per view "
          + ", ".join(f"{v}: {t:.3f}" for v, t in sorted(tilt.items()))
          + f" deg; set 0 moved from its priors by at most {max(d for d, _ in moved):.3f} deg, "
          f"{max(mm for _, mm in moved):.3f} mm")
    assert rep["frame"]["set"] == 0 and rep["frame"]["view"] in range(6)
    assert max(tilt.values()) < 1.0  # upright; the frame of a turned-over view: about 180
    assert max(d for d, _ in moved) < 1.0 and max(mm for _, mm in moved) < 1.0
    cross = [p for p in rep["pairs"] if (p["target"] < 6) != (p["source"] < 6)]
    print(f"two sets: coarse {rep['coarse']}; {len(cross)} pairs across the sets; loop {rep['loop_closure']}")
    keep = {}  # the object's points: above the table, in the table's frame at the true angle
    for v, c in scan.result.view_clouds.items():
        table = table_from_camera(scan.calibration, scan.moves[v].true_rad)
        keep[v] = (c.points.astype(np.float64) @ table[:3, :3].T + table[:3, 3])[:, 2] > TABLE_CLEARANCE_MM
    print(f"two sets: merged RMS of the object's points {scan.merged_rms(poses, rep['anchor'], keep):.4f} mm")
    assert len(cross) >= 2 and rep["coarse"][0]["overlap"] > 0.8
    assert deg < 1.0 and mm < 1.0  # half size, the object alone (the table left out): 0.6 deg, 0.68 mm
    merged = read_ply(tmp_path / "sets" / "scan.ply")
    assert abs(len(merged) - sum(int(k.sum()) for k in keep.values())) < 0.01 * len(merged)  # no table
