"""Acquisition planning (issue 12): the visibility model, the estimate of what the views
have seen, the views proposed (table angles, turning the object), the plan extended,
``scanner capture --plan auto`` on the sim turntable against the true surface, and the
scan plan's stages run from Python as ``scanner capture`` runs them."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest
import yaml

from scanner import ScanController, build_rig, load_rig
from scanner.acquisition import FIRST_SET, extended
from scanner.config import RigConfig
from scanner.pipeline import table_from_camera
from scanner.planning.coverage import estimate_surface
from scanner.planning.propose import choose_turn, propose, taken_view
from scanner.planning.visibility import Occluder, seen_well, view_geometry
from scanner.planning_config import PlanningConfig
from scanner.meshing.surface import boundary_edge_count
from scanner.types import PointCloud, TriangleMesh
from sim.surface_truth import true_distances
from sim.world import SimWorld

from .conftest import CONFIGS
from .test_faults import one_line_error, run_cli
from .test_mesh import half_size_turntable, read_ply_mesh
from .test_registration import small_rig


@pytest.fixture(scope="module")
def calibration():
    """The sim turntable's true calibration (camera, projector, tilted axis)."""
    return SimWorld(load_rig(CONFIGS / "sim-turntable.yaml")).true_calibration()


def sphere(radius: float, centre: np.ndarray, n: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """Points evenly on a sphere (Fibonacci) and their outward normals."""
    k = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * k / n)
    theta = np.pi * (1 + 5**0.5) * k
    nrm = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    return centre + radius * nrm, nrm


CENTRE = np.array([0.0, 0.0, 50.0])  # a 40 mm ball 10 mm above the table (turntable frame)


def view_at(calibration, angle_deg: float):
    return taken_view(calibration, table_from_camera(calibration, float(np.radians(angle_deg))), angle_deg,
                      np.eye(4))


# ------------------------------------------------------------------ the visibility model
def test_a_view_sees_the_side_facing_it_and_not_the_back_nor_under_the_table(calibration):
    pts, nrm = sphere(40.0, CENTRE, 4000)
    view = view_at(calibration, 0.0)
    geo = view_geometry(calibration, view.scan_from_camera, view.scan_from_table)
    cam = np.linalg.inv(geo.camera_from_scan)[:3, 3]
    facing = ((cam - pts) * nrm).sum(axis=1) / np.linalg.norm(cam - pts, axis=1)
    mesh = o3d.geometry.TriangleMesh.create_sphere(40.0, 40)
    mesh.translate(CENTRE)
    occ = Occluder(np.asarray(mesh.vertices), np.asarray(mesh.triangles))
    well = seen_well(pts, nrm, geo, 70.0, occ, 85.0)
    # seen: facing the camera within 70 degrees (and the projector, 17 degrees beside it)
    assert well.any() and np.all(facing[well] > np.cos(np.radians(70)))
    assert not well[facing < 0].any()  # the back
    share = well.mean()
    assert 0.15 < share < 0.45, share  # a cap of the ball, the part both devices see steeply
    # the table hides the underside from the projector below its top: lower it and more is seen
    no_table = seen_well(pts, nrm, geo, 70.0, occ, 0.0)
    below = pts[:, 2] < CENTRE[2] - 20
    assert no_table[below].sum() > well[below].sum()
    # a point hidden behind a wall of the surface: the occluder blocks it
    wall = o3d.geometry.TriangleMesh.create_box(200, 200, 1).translate([-100, -100, -0.5])
    wall.rotate(geo.camera_from_scan[:3, :3].T, center=[0, 0, 0])  # square to the camera's axis
    wall.translate(0.5 * cam)
    blocked = seen_well(pts, nrm, geo, 70.0, Occluder(np.asarray(wall.vertices), np.asarray(wall.triangles)))
    assert not blocked.any()


# ------------------------------------------------------------------ estimate and proposals
def merged_ball(keep: np.ndarray, pts: np.ndarray, nrm: np.ndarray) -> PointCloud:
    return PointCloud(pts[keep].astype(np.float32), normals=nrm[keep].astype(np.float32),
                      confidence=np.ones(int(keep.sum()), np.float32))


def test_a_hole_on_one_side_is_filled_by_the_table_angle_facing_it(calibration):
    """A ball measured all round but for a patch facing the camera at table angle 120:
    the estimate finds the hole, and the first view proposed is within 20 deg of 120."""
    pts, nrm = sphere(40.0, CENTRE)
    cfg = PlanningConfig(depth=6, views_per_round=2, step_deg=10.0)
    v120 = view_at(calibration, 120.0)
    cam = np.linalg.inv(view_geometry(calibration, v120.scan_from_camera, np.eye(4)).camera_from_scan)[:3, 3]
    towards = (cam - CENTRE) / np.linalg.norm(cam - CENTRE)
    hole = nrm @ towards > np.cos(np.radians(25))
    taken = [view_at(calibration, a) for a in (0.0, 240.0)]
    est = estimate_surface(merged_ball(~hole, pts, nrm), taken, calibration, cfg)
    rec = est.record()
    print(f"ball with a hole: {rec}")
    assert 0.03 < rec["holes"] < 0.12  # the patch: (1 - cos 25 deg) / 2 = 4.7 % of the area
    prop = propose(est, calibration, np.eye(4), [0.0, 240.0], cfg, turns_left=1)
    print(f"proposal: {prop.record()}")
    assert prop.turn is None and prop.angles_deg
    off = abs((prop.angles_deg[0] - 120.0 + 180.0) % 360.0 - 180.0)
    assert off <= 20.0 and prop.gains[0] > 0.02


def test_the_top_out_of_every_angles_reach_asks_to_lay_the_object_on_its_side(calibration):
    """Camera and projector look at the ball from beside the table: a cap facing up is out
    of reach of every table angle, so the planner turns the object on its side; a cap
    facing the table, upside down (when up is in reach)."""
    pts, nrm = sphere(40.0, CENTRE)
    cfg = PlanningConfig(depth=6)
    taken = [view_at(calibration, a) for a in range(0, 360, 45)]
    top = nrm[:, 2] > np.cos(np.radians(35))
    est = estimate_surface(merged_ball(~top, pts, nrm), taken, calibration, cfg)
    prop = propose(est, calibration, np.eye(4), list(range(0, 360, 45)), cfg, turns_left=1)
    print(f"top missing: {est.record()}, {prop.record()}")
    # within about 20 deg of up no table angle sees it within 70 deg (the rest of the cap
    # the angles reach, at their steepest): (1 - cos 20 deg) / 2 = 3 % of the ball
    assert prop.turn == "on-its-side" and not prop.angles_deg and prop.unreachable["up"] > 0.02
    assert "side" in prop.prompt
    assert propose(est, calibration, np.eye(4), [], cfg, turns_left=0).turn is None  # no turn left
    # the projector sits below the table top (it lights the ball from below), so on this rig
    # the top is never in reach and the turn is always onto the side; the choice itself:
    assert choose_turn({"up": 0.0, "down": 0.05, "side": 0.0}, 0.01, 0.002) == "upside-down"
    assert choose_turn({"up": 0.01, "down": 0.05, "side": 0.0}, 0.01, 0.002) == "on-its-side"
    assert choose_turn({"up": 0.01, "down": 0.01, "side": 0.3}, 0.03, 0.002) is None  # angles first
    assert choose_turn({"up": 0.001, "down": 0.0, "side": 0.0}, 0.0, 0.002) is None  # not worth it


def test_the_plan_grows_by_angles_in_its_last_set_then_by_a_set():
    plan = load_rig(CONFIGS / "sim-turntable.yaml").scan
    more = extended(plan, [10.0, 200.0], None, "", None, 8.0)
    assert [s.name for s in more.sets] == [FIRST_SET]
    assert more.angles_deg == list(plan.angles_deg) + [10.0, 200.0]
    turned = extended(more, [], "on-its-side", "lay it on its side", None, 8.0)
    assert [s.name for s in turned.sets] == [FIRST_SET, "on-its-side"]
    assert turned.sets[1].angles_deg == more.sets[0].angles_deg and turned.sets[1].prompt
    assert turned.set_of_view(len(more.angles_deg)) == 1
    assert turned.stages == ["register", "mesh"] and turned.registration.table_clearance_mm == 8.0
    again = extended(turned, [], "on-its-side", "", [0.0, 90.0], 8.0)
    assert again.sets[2].name == "on-its-side-2" and again.sets[2].angles_deg == [0.0, 90.0]


# ------------------------------------------------------------------ errors a user can cause
def test_plan_auto_without_a_turntable_or_with_resume_is_one_line(tmp_path):
    one_line_error(run_cli("capture", "--rig", CONFIGS / "sim-rig.yaml", "--out", tmp_path / "s",
                           "--plan", "auto"), 2, "has no turntable")
    one_line_error(run_cli("capture", "--resume", tmp_path, "--plan", "auto"), 2, "cannot --resume")


# ------------------------------------------------------------------ stages from Python
@pytest.mark.slow
def test_scan_controller_runs_the_plans_stages_as_capture_does(tmp_path):
    """ScanController.run() ends with the mesh stage, as ``scanner capture`` does (it did
    not: the CLI ran it after the controller)."""
    cfg = small_rig("sim-turntable.yaml", angles_deg=[0.0, 45.0, 90.0], stages=["register", "mesh"])
    with build_rig(cfg) as rig:
        result = ScanController(rig, out_dir=tmp_path / "s", save_frames=False).run()
    assert result.mesh is not None and result.stage_reports["register"]["pairs"]
    m = json.loads((tmp_path / "s" / "session.json").read_text())
    assert m["mesh"]["files"] == {"ply": ["mesh.ply"], "obj": ["mesh.obj", "mesh.mtl", "mesh_texture.png"],
                                  "stl": ["mesh.stl"]}
    _, vert, faces = read_ply_mesh(tmp_path / "s" / "mesh.ply")
    assert len(faces) == result.mesh.surface.triangles > 10_000
    assert all("scan_from_view" in r for r in m["views"])


# ------------------------------------------------------------------ --plan auto on the sim
@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """``scanner capture --plan auto`` of the half-size sim turntable (8 planned views)."""
    tmp = tmp_path_factory.mktemp("planned")
    path = half_size_turntable(tmp)
    data = yaml.safe_load(path.read_text())
    data["scan"]["planning"] = {"max_rounds": 2}
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    proc = run_cli("capture", "--rig", path, "--out", tmp / "session", "--quiet", "--no-frames",
                   "--plan", "auto", timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "session", proc


@pytest.mark.slow
def test_plan_auto_turns_the_object_and_covers_the_true_surface(planned):
    root, proc = planned
    print(proc.stdout)
    m = json.loads((root / "session.json").read_text())
    rounds = m["planning"]["rounds"]
    first, last = rounds[0]["true_coverage"], m["planning"]["true_coverage_final_mesh"]
    print(f"true coverage: planned views {100 * first:.2f} %, after planning {100 * last:.2f} %")
    assert first < 0.92  # upright, the top and the bottom are missed
    assert rounds[0]["proposal"]["turn"] == "on-its-side"
    assert [s["name"] for s in m["rig"]["scan"]["sets"]][:2] == [FIRST_SET, "on-its-side"]
    assert last >= 0.99
    assert "true coverage of the final mesh" in proc.stdout and "planning round 1" in proc.stderr


@pytest.mark.slow
def test_the_mesh_of_the_upright_and_turned_object_is_watertight_and_on_the_truth(planned):
    """The issue's targets for a closed object scanned upright and turned: a watertight
    mesh (no boundary edge, edge- and vertex-manifold, one piece of sphere topology), and
    Hausdorff distance p99 at most 0.5 mm both ways to the true surface."""
    root, _ = planned
    m = json.loads((root / "session.json").read_text())
    _, vert, faces = read_ply_mesh(root / "mesh.ply")
    v = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(faces))
    assert boundary_edge_count(faces) == 0 and m["mesh"]["surface"]["closed"]
    assert o3.is_edge_manifold(allow_boundary_edges=False) and o3.is_vertex_manifold()
    assert o3.is_orientable()
    labels, _, _ = o3.cluster_connected_triangles()
    assert len(set(np.asarray(labels).tolist())) == 1
    euler = len(v) - len(np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]],
                                                           faces[:, [2, 0]]]), axis=1), axis=0)) + len(faces)
    assert euler == 2  # a sphere's: no handle, no hole
    world = SimWorld(RigConfig.model_validate(m["rig"]))
    world.moves = _replayed_moves(world, m)
    poses = {r["index"]: np.array(r["scan_from_view"]) for r in m["views"]}
    to_truth, from_truth = true_distances(world, TriangleMesh(v.astype(np.float32), faces.astype(np.int32)),
                                          poses, "blob")
    print(f"planned mesh: mesh -> truth {to_truth}; truth -> mesh {from_truth}; euler {euler}")
    assert to_truth.p99 <= 0.5 and from_truth.p99 <= 0.5


def _replayed_moves(world: SimWorld, manifest: dict) -> list:
    """The sim turntable's log for a session (the table's true angles: this rig's table
    has no angle error; each view's set placed by the sim's hand)."""
    from sim.world import TableMove

    sets = manifest["rig"]["scan"]["sets"]
    moves = []
    for rec in manifest["views"]:
        world.place_set(sets[rec["set"]]["name"])
        world.set_turntable_angle(float(np.radians(rec["angle_deg"])))
        moves.append(TableMove(float(np.radians(rec["angle_deg"])), float(np.radians(rec["angle_deg"])),
                               sets[rec["set"]]["name"], world.body_poses()))
    return moves
