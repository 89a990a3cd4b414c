"""``scanner capture --plan auto``: the planned views, then acquisition planning rounds on
a turntable rig until the estimated coverage stops improving. Each round estimates what
the session's views have seen (scanner.planning: the closed Poisson surface, its holes and
grazing-only parts), takes the proposed views (further table angles in the set the object
lies in, or a new scan set after turning the object over) by resuming the session with
the plan extended, and registers again; the mesh stage runs once, at the end. What each
round estimated and proposed goes into session.json's ``planning``."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from pydantic import ValidationError

from .calibration.model import Calibration
from .config import RigConfig, ScanPlan
from .controller import ScanController, ScanProgress, ScanResult
from .errors import ConfigError, SessionError
from .files import write_json_atomic
from .mesh_session import MeshResult, crop_frames, mesh_session, view_poses
from .meshing.merge import merge_views, view_of_points
from .meshing.surface import trimmed_surface
from .planning.coverage import SurfaceEstimate, estimate_surface
from .planning.propose import propose, set_table_frame, taken_view
from .ply import read_ply
from .rig import Rig
from .session import MANIFEST, SavedSession
from .types import TriangleMesh

FIRST_SET = "as-placed"  # the planned views' set, when the plan had none
Truth = Callable[[TriangleMesh, dict[int, np.ndarray]], float]  # mesh, poses -> true coverage


@dataclass
class PlannedScan:
    """The last scan run (the session with every view), each round's record, the mesh."""

    result: ScanResult
    rounds: list[dict] = field(default_factory=list)
    mesh: MeshResult | None = None
    true_coverage: float | None = None  # of the final mesh, when a truth was given


def plan_with(plan: ScanPlan, **changes) -> ScanPlan:
    """``plan`` with fields replaced, validated again."""
    data = plan.model_dump(mode="json")
    data.update(changes)
    if "sets" in changes:
        data.pop("angles_deg", None)
    try:
        return ScanPlan.model_validate(data)
    except ValidationError as exc:  # only a plan the planner built wrongly gets here
        raise ConfigError(f"the extended scan plan is not valid: {exc.errors()[0]['msg']}") from None


def extended(plan: ScanPlan, angles_deg: list[float], turn: str | None, prompt: str,
             turn_angles: list[float] | None, clearance_mm: float) -> ScanPlan:
    """The plan with ``angles_deg`` added to its last set, or a new set named ``turn``
    (the object turned over: registration needed, the table left out of it)."""
    sets = ([s.model_dump(mode="json") for s in plan.sets] if plan.sets is not None
            else [{"name": FIRST_SET, "angles_deg": list(plan.angles_deg), "prompt": ""}])
    changes: dict = {}
    if angles_deg:
        sets[-1]["angles_deg"] = list(sets[-1]["angles_deg"]) + [float(a) for a in angles_deg]
    if turn is not None:
        name, k = turn, 2
        while name in {s["name"] for s in sets}:
            name, k = f"{turn}-{k}", k + 1
        sets.append({"name": name, "angles_deg": list(turn_angles or sets[0]["angles_deg"]),
                     "prompt": prompt})
        stages = list(plan.stages)
        if "register" not in stages:
            stages.insert(0, "register")
        changes["stages"] = stages
        if plan.registration.table_clearance_mm is None:
            changes["registration"] = {**plan.registration.model_dump(mode="json"),
                                       "table_clearance_mm": clearance_mm}
    return plan_with(plan, sets=sets, **changes)


def session_estimate(root: Path, plan: ScanPlan
                     ) -> tuple[SurfaceEstimate, dict, list[np.ndarray], object, Calibration]:
    """The estimate of what a session's views have seen: its scan.ply merged as the mesh
    stage merges it, closed and judged (scanner.planning); with the manifest, the views'
    poses, the merged cloud and the session's calibration."""
    session = SavedSession.open(root)
    m = session.manifest
    where = session.root / MANIFEST
    calibration = session.calibration()
    poses = view_poses(m, calibration, where)
    cloud = read_ply(session.root / "scan.ply")
    counts = [int(r["points"]) for r in m["views"]]
    if sum(counts) != len(cloud):
        raise SessionError(f"{session.root / 'scan.ply'}: holds {len(cloud)} points, session.json's "
                           f"views {sum(counts)}")
    centres = np.stack([p[:3, 3] for p in poses])
    merged, _ = merge_views(cloud, view_of_points(counts), centres, plan.mesh,
                            crop_frames(m, calibration, poses))
    if len(merged) < 100:
        raise SessionError(f"{session.root}: {len(merged)} merged points: too few to plan views from")
    tables = _set_tables(m, calibration, poses)
    taken = [taken_view(calibration, p, rec["angle_deg"], tables[int(rec.get("set", 0))])
             for rec, p in zip(m["views"], poses)]
    return estimate_surface(merged, taken, calibration, plan.planning), m, poses, merged, calibration


def _set_tables(manifest: dict, calibration: Calibration, poses: list[np.ndarray]) -> dict[int, np.ndarray]:
    """Each scan set's table frame in the scan frame, from its first view."""
    tables: dict[int, np.ndarray] = {}
    for rec, p in zip(manifest["views"], poses):
        tables.setdefault(int(rec.get("set", 0)), set_table_frame(calibration, p, rec["angle_deg"]))
    return tables


def trimmed_mesh(est: SurfaceEstimate, merged, plan: ScanPlan) -> TriangleMesh:
    """The mesh the mesh stage would make of the same merged cloud (at the planner's
    depth): the closed surface with the mesh section's trims."""
    import copy

    cfg = plan.mesh
    mesh, *_ = trimmed_surface(copy.deepcopy(est.closed), est.densities, merged, cfg.trim,
                               cfg.support_voxels * cfg.voxel_mm)
    return mesh


def scan_planned(rig: Rig, config: RigConfig, out_dir: Path, *, progress: ScanProgress | None = None,
                 rig_file: Path | None = None, save_frames: bool | None = None, truth: Truth | None = None,
                 say: Callable[[str], None] | None = None) -> PlannedScan:
    """The scan plan's views, then planning rounds (see the module's docstring); the
    plan's mesh stage at the end. ``truth`` (a sim rig): the true coverage of each round's
    mesh, reported and recorded. ``say`` hears one line per round."""
    if rig.turntable is None or config.turntable is None:
        raise ConfigError("--plan auto: the rig has no turntable (planning proposes table angles "
                          "and turning the object over)")
    say = say or (lambda line: None)
    cfg = config.scan.planning
    plan = plan_with(config.scan, stages=[s for s in config.scan.stages if s != "mesh"])

    def run(p: ScanPlan, resume: SavedSession | None = None) -> ScanResult:
        ctl = ScanController(rig, plan=p, out_dir=out_dir, save_frames=save_frames, progress=progress,
                             rig_file=rig_file)
        return ctl.run(resume=resume)

    t0 = time.perf_counter()
    result = run(plan)
    root = result.session_dir
    rounds: list[dict] = []
    added, turns, previous = 0, 0, None
    for r in range(cfg.max_rounds + 1):
        t1 = time.perf_counter()
        est, m, poses, merged, calibration = session_estimate(root, plan)
        rec = {"round": r, "views": len(m["views"]), "estimate": est.record()}
        if truth is not None:
            rec["true_coverage"] = round(truth(trimmed_mesh(est, merged, plan),
                                               {v["index"]: p for v, p in zip(m["views"], poses)}), 5)
        gained = None if previous is None else est.coverage - previous
        last_set = max(int(v.get("set", 0)) for v in m["views"])
        stop = None
        if gained is not None and gained < cfg.min_gain and not rounds[-1]["proposal"]["turn"]:
            stop = f"the estimated coverage rose by {100 * gained:.2f} % (under min_gain)"
        elif r == cfg.max_rounds:
            stop = f"max_rounds ({cfg.max_rounds})"
        elif added >= cfg.max_views:
            stop = f"max_views ({cfg.max_views}) added"
        prop = None
        if stop is None:
            tables = _set_tables(m, calibration, poses)
            taken = [v["angle_deg"] for v in m["views"] if int(v.get("set", 0)) == last_set]
            prop = propose(est, calibration, tables[last_set], taken, cfg, 1 - turns)
            prop.angles_deg = prop.angles_deg[:max(0, cfg.max_views - added)]
            prop.gains = prop.gains[:len(prop.angles_deg)]
            rec["proposal"] = prop.record()
            if prop.empty:
                stop = "no view would see more of the surface well" + (
                    f" (out of reach: {_reach(prop.unreachable)})" if any(prop.unreachable.values()) else "")
        rec["seconds"] = round(time.perf_counter() - t1, 2)
        if stop is not None:
            rec["stopped"] = stop
        rounds.append(rec)
        say(_round_line(rec))
        if stop is not None:
            break
        if prop.turn is not None:
            turns += 1
            added += len(cfg.turn_over_angles_deg or (plan.sets[0].angles_deg if plan.sets else plan.angles_deg))
        added += len(prop.angles_deg)
        plan = extended(plan, prop.angles_deg, prop.turn, prop.prompt, cfg.turn_over_angles_deg,
                        cfg.turn_table_clearance_mm)
        previous = est.coverage
        session = SavedSession.open(root)
        session.manifest["rig"]["scan"] = plan.model_dump(mode="json")  # resume and process see it
        result = run(plan, resume=session)
    final_stages = config.scan.stages
    record = {"rounds": rounds, "views": len(result.views), "seconds": round(time.perf_counter() - t0, 2)}
    session = SavedSession.open(root)
    stored = {**session.manifest, "planning": record}
    stored["rig"]["scan"] = plan_with(plan, stages=list(plan.stages) + (
        ["mesh"] if "mesh" in final_stages else [])).model_dump(mode="json")
    write_json_atomic(session.root / MANIFEST, stored)
    out = PlannedScan(result, rounds)
    if "mesh" in final_stages:
        out.mesh = mesh_session(root)
        if truth is not None:
            saved = SavedSession.open(root)
            m = saved.manifest
            poses = view_poses(m, saved.calibration(), root / MANIFEST)
            out.true_coverage = truth(out.mesh.mesh, {v["index"]: p for v, p in zip(m["views"], poses)})
            record["true_coverage_final_mesh"] = round(out.true_coverage, 5)
            write_json_atomic(root / MANIFEST, {**m, "planning": record})
    return out


def _reach(unreachable: dict[str, float]) -> str:
    return ", ".join(f"{100 * v:.1f} % facing {k}" for k, v in unreachable.items() if v > 0)


def _round_line(rec: dict) -> str:
    """One line a round: views, the estimate, the truth where known, what comes next."""
    e = rec["estimate"]
    line = (f"planning round {rec['round']}: {rec['views']} views, estimated coverage "
            f"{100 * e['coverage']:.1f} % (holes {100 * e['holes']:.1f} %, grazing only "
            f"{100 * e['grazing_only']:.1f} %)")
    if "true_coverage" in rec:
        line += f", true coverage {100 * rec['true_coverage']:.2f} %"
    prop = rec.get("proposal")
    if rec.get("stopped"):
        return line + f"; stop: {rec['stopped']}"
    if prop and prop["angles_deg"]:
        line += "; next: table at " + ", ".join(f"{a:g}" for a in prop["angles_deg"]) + " deg"
    if prop and prop["turn"]:
        line += f"; next: turn the object ({prop['turn']})"
    return line
