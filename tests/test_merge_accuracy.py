"""Issue 12's merged-cloud targets at full resolution (the camera cut to the sensor window
that sees object and table, test_registration.window_rig), against the sim's truth:

- phase shift on the sim turntable (configs/sim-turntable-phase.yaml: the table's angles
  off by backlash and a random error per move, the register stage from that prior):
  per-view pose error and the merged cloud's RMS to the true surface (target 0.05 mm);
- the concave object (configs/sim-turntable-concave.yaml, Gray code with stripe edges):
  per-view pose error from a prior 2 deg and 2 mm off, the merged RMS (target 0.15 mm)
  and the mesh's Hausdorff distances to the true surface (target p99 0.5 mm); free-hand
  (no prior) registration of its views, the object alone.

One 8-view scan per rig, shared by the asserts of each (module fixtures), no frames saved."""

from __future__ import annotations

import numpy as np
import pytest

from scanner import read_ply
from scanner.config import RigConfig
from scanner.pipeline import table_from_camera
from scanner.registration import register_views
from scanner.stage_config import RegistrationConfig
from scanner.types import TriangleMesh
from sim.surface_truth import Distances, area_samples, distance_to_mesh, placed_truth

from .test_concave import POCKET, ConcaveScan
from .test_mesh import read_ply_mesh
from .test_registration import Scan, perturbed, report, window_rig


class PhaseScan(Scan):
    """Scan (test_registration) of the blob, with its register stage's poses."""

    registered = ConcaveScan.registered  # session.json's scan_from_view of every view


@pytest.fixture(scope="module")
def phase(tmp_path_factory) -> PhaseScan:
    """8 views of the shipped phase-shift turntable rig, registered by its register stage."""
    cfg = window_rig("sim-turntable-phase.yaml", stages=["register"])
    return PhaseScan(cfg, tmp_path_factory.mktemp("phase") / "s")


@pytest.fixture(scope="module")
def concave(tmp_path_factory) -> ConcaveScan:
    """8 views of the concave rig, registered (from the table's erroneous angles) and
    meshed by its stages."""
    data = window_rig("sim-turntable-concave.yaml").model_dump(mode="json")
    data["scan"]["mesh"].update(formats=["ply"], preview=False)  # the mesh is all the tests read
    return ConcaveScan(RigConfig.model_validate(data), tmp_path_factory.mktemp("concave") / "s")


def merged(scan: Scan, what: str, poses: dict[int, np.ndarray], anchor: int) -> dict[str, float]:
    """Merged RMS to the true surface (mm) for the table's commanded angles, ``poses`` and
    the true poses, printed."""
    commanded = {v: table_from_camera(scan.calibration, np.radians(45 * v)) for v in poses}
    rms = {k: scan.merged_rms(p, anchor) for k, p in
           (("prior", commanded), ("registered", poses), ("true poses", {v: scan.true_pose(v) for v in poses}))}
    print(f"{what}: merged RMS to the true surface " + ", ".join(f"{k} {v:.4f} mm" for k, v in rms.items()))
    return rms


@pytest.mark.slow
def test_phase_shift_merged_cloud_on_the_turntable(phase):
    """Registered from the table's angles (0.5 deg backlash): per-view pose and the merged
    cloud's RMS to the true surface, target 0.05 mm with phase shift."""
    res = phase.result
    assert res.status == "complete"
    sizes = [len(c) for c in res.view_clouds.values()]
    rep = res.stage_reports["register"]
    print(f"phase shift: points per view {sizes}; pairs "
          + ", ".join(f"{p['target']}-{p['source']} {p['overlap']:.2f}" for p in rep["pairs"]))
    commanded = {v: table_from_camera(phase.calibration, np.radians(45 * v)) for v in range(8)}
    poses = phase.registered()
    before = report("phase shift: turntable prior", phase.pose_errors(commanded, rep["anchor"]))
    deg, mm = report("phase shift: registered", phase.pose_errors(poses, rep["anchor"]))
    fit_deg, fit_mm = report("phase shift: registered, best-fit frame", phase.pose_errors(poses, None))
    rms = merged(phase, "phase shift", poses, rep["anchor"])
    assert min(sizes) > 50_000  # dense at full resolution (8-13 thousand at half size: edge_px)
    assert all(p["overlap"] >= 0.5 for p in rep["pairs"]) and len(rep["pairs"]) >= 8
    assert before[0] > 0.15
    assert deg <= 0.05 and mm <= 0.1 and fit_deg <= 0.05 and fit_mm <= 0.1
    assert rms["true poses"] <= 0.05
    assert rms["registered"] <= 0.05 < rms["prior"]


@pytest.mark.slow
def test_concave_object_registered_from_a_prior_off_by_2_degrees_and_2_mm(concave):
    """Per-view pose error and merged RMS (target 0.15 mm): from a prior 2 deg and 2 mm off
    with every point (the table turns with the object), free and on the rig's turntable
    model, and the rig's register stage from the table's angles with the table left out
    (``table_clearance_mm``: the object alone)."""
    rng = np.random.default_rng(5)
    priors = {v: perturbed(concave.true_pose(v), rng) for v in concave.result.view_clouds}
    before = report("concave: prior", concave.pose_errors(priors, 0))
    res = register_views(concave.reg_views(priors), RegistrationConfig(), use_prior=True)
    anchor = res.report["anchor"]
    deg, mm = report("concave: registered", concave.pose_errors(res.poses, anchor))
    fit_deg, fit_mm = report("concave: registered, best-fit frame", concave.pose_errors(res.poses, None))
    rms = merged(concave, "concave, from 2 deg / 2 mm", res.poses, anchor)
    # the rig's own settings (the turntable model, grazing points left out), the table in
    rig = concave.ctl.plan.registration.model_copy(update={"table_clearance_mm": None})
    on_axis = register_views(concave.reg_views(priors), rig, use_prior=True)
    adeg, amm = report("concave: registered on the axis model", concave.pose_errors(on_axis.poses, on_axis.report["anchor"]))
    afit = report("concave: registered on the axis model, best-fit frame", concave.pose_errors(on_axis.poses, None))
    arms = merged(concave, "concave, from 2 deg / 2 mm, axis model", on_axis.poses, on_axis.report["anchor"])
    stage, stage_anchor = concave.registered(), concave.result.stage_reports["register"]["anchor"]
    sdeg, smm = report("concave: register stage, object alone", concave.pose_errors(stage, stage_anchor))
    sfit = report("concave: register stage, object alone, best-fit frame", concave.pose_errors(stage, None))
    srms = merged(concave, "concave, register stage", stage, stage_anchor)
    assert before[0] > 1.5
    assert deg <= 0.05 and mm <= 0.1 and fit_deg <= 0.05 and fit_mm <= 0.1
    assert rms["registered"] <= 0.15 and srms["registered"] <= 0.15
    assert rms["true poses"] <= 0.07
    # on the axis model from 2 deg / 2 mm, table in: measured 0.024 deg / 0.032 mm worst view
    # vs the anchor, 0.012 / 0.015 in the best-fit frame, merged 0.055 mm (free: 0.034 / 0.047)
    assert adeg <= 0.05 and amm <= 0.1 and afit[0] <= 0.05 and afit[1] <= 0.1 and arms["registered"] <= 0.15
    # the object alone, the rig's register stage (turntable_model axis, max_incidence_deg 70):
    # measured 0.032 deg / 0.043 mm worst view vs the anchor, 0.025 / 0.026 in the best-fit
    # frame, merged 0.057 mm (free 6-dof poses, no grazing cut: 0.070 / 0.089 and 0.054 / 0.056,
    # rotations about the near-round blob's centre weakly held; axis, no grazing cut: 0.052 deg)
    assert rig.turntable_model == "axis"
    assert sdeg <= 0.05 and smm <= 0.1 and sfit[0] <= 0.05 and sfit[1] <= 0.1


@pytest.mark.slow
def test_concave_mesh_lies_on_the_true_surface(concave):
    """Hausdorff distance p99 at most 0.5 mm, mesh -> truth and truth (seen) -> mesh."""
    import json

    from scanner.meshing.surface import boundary_edge_count

    _, vert, faces = read_ply_mesh(concave.root / "mesh.ply")
    mesh = TriangleMesh(np.stack([vert["x"], vert["y"], vert["z"]], axis=1), faces.astype(np.int32))
    truth, fit = placed_truth(concave.world, concave.registered(), "dented")
    scan = read_ply(concave.root / "scan.ply").points.astype(np.float64)
    to_truth = Distances.of(distance_to_mesh(area_samples(mesh.vertices, mesh.triangles, 200_000), truth))
    samples = area_samples(truth.vertices, truth.triangles, 200_000)
    from scipy.spatial import cKDTree

    near, _ = cKDTree(scan).query(samples, distance_upper_bound=0.5)
    seen = np.isfinite(near)
    d = distance_to_mesh(samples, mesh)
    local = (samples - fit[:3, 3]) @ fit[:3, :3]
    inside = (local / np.linalg.norm(local, axis=1, keepdims=True)) @ POCKET > np.cos(0.35)
    seen_d, pocket_d = Distances.of(d[seen]), Distances.of(d[seen & inside])
    surface = json.loads((concave.root / "session.json").read_text())["mesh"]["surface"]
    print(f"concave mesh (full resolution): mesh -> truth {to_truth}; truth (seen) -> mesh {seen_d}; "
          f"pocket (seen) -> mesh {pocket_d}; seen {100 * seen.mean():.1f} % of the true surface, "
          f"{100 * seen[inside].mean():.1f} % of the pocket; boundary edges "
          f"{boundary_edge_count(faces)}, closed {surface['closed']}")
    assert to_truth.p99 <= 0.5 and seen_d.p99 <= 0.5 and pocket_d.p99 <= 0.5


@pytest.mark.slow
def test_free_hand_registration_of_the_concave_object(concave):
    """No prior (every view at the identity), the object's points alone (the table left
    out by clearance): verified coarse alignment, then ICP and Pulli; every view against
    the truth (the issue's free-hand target 0.1 deg / 0.2 mm)."""
    from .test_registration import TABLE_CLEARANCE_MM

    views = concave.reg_views({v: np.eye(4) for v in concave.result.view_clouds}, clearance=TABLE_CLEARANCE_MM)
    res = register_views(views, RegistrationConfig(prior="none"), use_prior=False)
    deg, mm = report("concave free-hand", concave.pose_errors(res.poses, res.report["anchor"]))
    fit = report("concave free-hand, best-fit frame", concave.pose_errors(res.poses, None))
    print(f"concave free-hand: verified {res.report['verified']}; {res.report['timings']}")
    assert sum(c["placed"] for c in res.report["coarse"]) == len(views) - 1
    assert min(res.report["verified"].values()) >= 0.3
    # measured: 0.068 deg / 0.087 mm (best-fit frame 0.052 / 0.054)
    assert deg <= 0.1 and mm <= 0.2 and fit[0] <= 0.1 and fit[1] <= 0.2
