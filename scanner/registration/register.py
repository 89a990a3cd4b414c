"""Registration of a scan's views: coarse alignment where there is no prior (free-hand
views, or scan sets with the object turned over by hand), pairwise ICP between every
overlapping pair, then the global step (Pulli's, or Open3D's pose graph), with a report
of overlaps, residuals, loop closure and pose changes. Deterministic for a given seed."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..errors import RegistrationError
from ..geometry import rotation_angle_deg
from ..stage_config import RegistrationConfig
from .clouds import RegView, downsampled, facing, o3d_cloud, transform_points
from .graph import anchor_view, chained_poses, components, spanning_tree
from .pairwise import PairResult, near_fraction, overlap, plane_residual, register_pair
from .axis_model import Axis, turntable_model
from .posegraph import posegraph
from .pulli import Samples, pulli, sample_rms
from .verify import Levels, levels, pair_hypotheses, verify_alignment

MIN_POINTS = 100  # a view with fewer (after downsampling) cannot be registered


@dataclass
class RegistrationResult:
    """The registered scan_from_view of every view, the pairs, and the report."""

    poses: dict[int, np.ndarray]
    pairs: list[PairResult]
    report: dict


@dataclass
class _Prepared:
    view: RegView
    small: o3d.geometry.PointCloud  # downsampled: ICP source, overlap
    target: o3d.geometry.PointCloud  # every point: ICP target
    tree: cKDTree  # of the downsampled points
    fine: o3d.geometry.PointCloud  # downsampled finer: the final pass's ICP source
    full_tree: cKDTree | None = None  # of every point, made when the final pass first needs it

    def every_point_tree(self) -> cKDTree:
        if self.full_tree is None:
            self.full_tree = cKDTree(self.view.points)
        return self.full_tree

    @property
    def small_points(self) -> np.ndarray:
        return np.asarray(self.small.points)


def _prepare(view: RegView, voxel_mm: float, final_voxel_mm: float) -> _Prepared:
    small = downsampled(view.points, view.normals, voxel_mm)
    if len(small.points) < MIN_POINTS:
        raise RegistrationError(f"view {view.index:03d}: too few points to register "
                                f"({len(view.points)}; at least {MIN_POINTS} voxels of {voxel_mm:g} mm)")
    return _Prepared(view, small, o3d_cloud(view.points, view.normals), cKDTree(np.asarray(small.points)),
                     downsampled(view.points, view.normals, final_voxel_mm))


def _group_levels(members: list[_Prepared], poses: dict[int, np.ndarray], cfg: RegistrationConfig) -> Levels:
    """A set's views in the scan frame (their current poses), at verification's voxels."""
    pts = [transform_points(poses[m.view.index], m.view.points) for m in members]
    nrm = [m.view.normals @ poses[m.view.index][:3, :3].T for m in members]
    return levels(np.concatenate(pts), np.concatenate(nrm), cfg)


def _align_groups(prepared: dict[int, _Prepared], poses: dict[int, np.ndarray], groups: list[list[int]],
                  cfg: RegistrationConfig) -> list[dict]:
    """Coarse-align the groups (scan sets, or single free-hand views) to each other with
    no prior and move every view's pose with its group. From the largest group, one group
    at a time joins the placed ones: the two unplaced groups whose best feature hypotheses
    to a placed group have the most inliers are verified against all placed groups
    together (``verify.verify_alignment``: their hypotheses to each placed group, best
    first, and more candidates, refined by ICP and scored by their near fraction), and
    the better joins when its winner scores at least ``min_verified``. Against the union, an alignment that fits
    one placed view but not its neighbours loses to the one that fits them all (pairwise,
    a view 90 degrees from its partner was placed 69 degrees off on the sim blob). The
    groups tried, in order."""
    clouds = [_group_levels([prepared[v] for v in g], poses, cfg) for g in groups]
    hyps = {(a, b): pair_hypotheses(clouds[b], clouds[a], cfg, cfg.seed + 7919 * a + b)
            for a in range(len(groups)) for b in range(a + 1, len(groups))}
    hyps.update({(b, a): [(np.linalg.inv(m), k) for m, k in h] for (a, b), h in list(hyps.items())})

    def inliers(a: int, b: int) -> int:
        return hyps[(a, b)][0][1] if hyps[(a, b)] else 0

    root = max(range(len(groups)), key=lambda g: (len(groups[g]), sum(inliers(a, g) for a in range(len(groups))
                                                                        if a != g), -g))
    correction = {root: np.eye(4)}
    tried: list[dict] = []
    failed: set[int] = set()
    while len(correction) < len(groups):
        todo = [g for g in range(len(groups)) if g not in correction and g not in failed]
        if not todo:
            left = sorted(v for g in range(len(groups)) if g not in correction for v in groups[g])
            best = max((t["score"] for t in tried), default=0.0)
            raise RegistrationError(
                f"views {', '.join(f'{v:03d}' for v in left)}: no verified alignment to the other views "
                f"without a prior (best near fraction {best:.3f}, needs min_verified {cfg.min_verified:g})")
        placed = sorted(correction)
        union = _group_levels([prepared[v] for p in placed for v in groups[p]],
                              {v: correction[p] @ poses[v] for p in placed for v in groups[p]}, cfg)
        # the two unplaced groups with most inliers are verified; the better scoring joins
        # (a view whose placed neighbours are few scores low, and may do better later)
        step = []
        for g in sorted(todo, key=lambda g: (-max(inliers(p, g) for p in placed), g))[:2]:
            # each placed group's best hypothesis first (by inliers), then each one's second, ...:
            # a far group's wrong hypothesis can have more inliers than a neighbour's right one
            per = sorted(([(correction[p] @ m, k) for m, k in hyps[(p, g)][:3]] for p in placed),
                         key=lambda h: -h[0][1] if h else 0)
            cands = [h[r] for r in range(3) for h in per if r < len(h)]
            res = verify_alignment(clouds[g], union, cfg, cfg.seed + 7919 * g, cands)  # placed frame from g's
            ov = overlap(union.mid_points, clouds[g].mid_points, res.transform, cfg.overlap_distance_mm)
            tried.append({"groups": [[v for p in placed for v in groups[p]], groups[g]],
                          "inliers": max(inliers(p, g) for p in placed), "overlap": round(ov, 4),
                          **res.record(), "placed": False})
            step.append((res.score, -g, g, res.transform, len(tried) - 1))
            if res.score < cfg.min_verified:
                failed.add(g)
        score, _, g, transform, k = max(step)
        if score >= cfg.min_verified:
            correction[g] = transform
            tried[k]["placed"] = True
            failed.clear()  # a larger union may verify them now
    for g, members in enumerate(groups):
        for v in members:
            poses[v] = correction[g] @ poses[v]
    return tried


def _edge_error(p: PairResult, poses: dict[int, np.ndarray]) -> tuple[float, float]:
    """How far the poses' relative transform of a pair is from its ICP result: the
    rotation (deg) and the displacement of the source's sample points (RMS, mm)."""
    rel = np.linalg.inv(poses[p.target]) @ poses[p.source]
    e = np.linalg.inv(p.target_from_source) @ rel
    d = transform_points(e, p.samples_source) - p.samples_source
    return rotation_angle_deg(e[:3, :3]), float(np.sqrt(np.mean((d**2).sum(axis=1)))) if len(d) else 0.0


def register_views(views: list[RegView], cfg: RegistrationConfig, use_prior: bool,
                   axis: Axis | None = None) -> RegistrationResult:
    """Register ``views``: from their priors (``use_prior``: the turntable's, exact up to
    its errors within a scan set; the sets placed by verified coarse alignment), else
    every view so placed (``_align_groups``); then pairwise ICP and the global step. With
    priors the poses end in the first set's turntable frame (one of its views keeps its
    prior), else in the global step's anchor view's. ``turntable_model: axis`` (with
    priors): each set's views re-solved as turns about one axis (``axis_model``; ``axis``
    is the calibrated one, camera frame, which the report compares the fitted one with)."""
    t0 = time.perf_counter()
    if len(views) < 2:
        raise RegistrationError(f"registration needs at least two views (got {len(views)})")
    if cfg.max_incidence_deg is not None:  # the points seen at grazing incidence left out
        views = [facing(v, cfg.max_incidence_deg) for v in views]
    prepared = {v.index: _prepare(v, cfg.voxel_mm, cfg.final_voxel_mm) for v in views}
    ids = sorted(prepared)
    prior = {v.index: (v.prior if use_prior else np.eye(4)) for v in views}
    poses = {k: m.copy() for k, m in prior.items()}
    if use_prior:
        sets = sorted({v.set_index for v in views})
        groups = [[v.index for v in views if v.set_index == s] for s in sets]
    else:
        groups = [[v] for v in ids]
    coarse = _align_groups(prepared, poses, groups, cfg) if len(groups) > 1 else []
    t_coarse = time.perf_counter() - t0

    rng = np.random.default_rng(cfg.seed)
    pairs: list[PairResult] = []
    candidates = []
    for a_i, i in enumerate(ids):
        for j in ids[a_i + 1:]:
            a, b = prepared[i], prepared[j]
            init = np.linalg.inv(poses[i]) @ poses[j]
            ov = overlap(a.small_points, b.small_points, init, cfg.max_distance_mm, (a.tree, b.tree))
            candidates.append({"target": i, "source": j, "overlap_before": round(ov, 4)})
            if ov < cfg.min_overlap:
                continue
            p = _pair(prepared, i, j, init, cfg, cfg.max_distance_mm, rng)
            candidates[-1]["overlap"] = round(p.overlap, 4)
            if p.overlap >= cfg.min_overlap and len(p.samples_source) >= 3:
                pairs.append(p)
    t_pairs = time.perf_counter() - t0 - t_coarse
    parts = components(ids, pairs)
    if len(parts) > 1:
        apart = [f"{', '.join(f'{v:03d}' for v in g)}" for g in parts[1:]]
        raise RegistrationError(
            f"view(s) {'; '.join(apart)}: too little overlap with the other views to register "
            f"(every pair shares less than min_overlap {cfg.min_overlap:g} of its points)")
    anchor = anchor_view(ids, pairs)
    tree = spanning_tree(anchor, pairs)
    chained = chained_poses(poses[anchor], anchor, tree)
    first_pairs = pairs
    final, extra = _global(chained, pairs, anchor, tree, cfg)
    pairs, final, extra, dropped = _drop_inconsistent(ids, pairs, final, extra, anchor, cfg)
    tree = spanning_tree(anchor, pairs)
    chained = chained_poses(poses[anchor], anchor, tree)
    t_final = time.perf_counter()
    for _ in range(cfg.refine_rounds):  # the final pass: fine pairwise ICP from the global poses, then global
        pairs = [_pair(prepared, p.target, p.source, np.linalg.inv(final[p.target]) @ final[p.source],
                       cfg, 0.0, rng, final=True) for p in pairs]
        tree = spanning_tree(anchor, pairs)
        final, extra = _global(final, pairs, anchor, tree, cfg)
    t_final = time.perf_counter() - t_final
    model, t_model = {"model": "free"}, time.perf_counter()
    if cfg.turntable_model == "axis" and use_prior:  # each set's views about one axis, from the free poses
        final, model = turntable_model(final, [_s(p) for p in pairs], views, prior, anchor, axis)
    elif cfg.turntable_model == "axis":
        model = {"model": "free", "skipped": "no turntable prior (prior: none, or no turntable "
                 "axis in the calibration): every view is placed freely"}
    t_model = time.perf_counter() - t_model
    verified = _verified_views(prepared, final, pairs, cfg) if coarse else {}
    final, frame = (_first_set_frame(final, prior, views, pairs, anchor) if use_prior
                    else (final, {"set": None, "view": anchor}))
    samples = [_s(p) for p in pairs]
    tree_keys = {(p.target, p.source) for p in tree}
    loops = [p for p in pairs if (p.target, p.source) not in tree_keys]

    def worst(which: dict[int, np.ndarray], edges: list[PairResult]) -> dict:
        errs = [_edge_error(p, which) for p in edges]
        return {"deg": round(max((e[0] for e in errs), default=0.0), 5),
                "mm": round(max((e[1] for e in errs), default=0.0), 5)}

    pair_records = []
    for p in pairs:
        rec = p.record()
        rec["residual_mm"] = {"prior": round(sample_rms(prior, [_s(p)]), 5),
                              "chained": round(sample_rms(chained, [_s(p)]), 5),
                              "registered": round(sample_rms(final, [_s(p)]), 5)}
        pair_records.append(rec)
    view_records = []
    for v in views:
        d = final[v.index] @ np.linalg.inv(prior[v.index])
        c = transform_points(prior[v.index], v.centroid[None])[0]
        view_records.append({"index": v.index, "set": v.set_index,
                             "change_deg": round(rotation_angle_deg(d[:3, :3]), 5),
                             "change_mm": round(float(np.linalg.norm(transform_points(d, c[None])[0] - c)), 5)})
    report = {
        "method": cfg.method, "prior": "turntable" if use_prior else "none", "anchor": anchor, "frame": frame,
        "pairs": pair_records, "candidates": candidates, "coarse": coarse,
        "loop_closure": {"edges": len(loops), "chained": worst(chained, loops),
                         "registered": worst(final, loops)},
        "sample_rms_mm": {"prior": round(sample_rms(prior, samples), 5),
                          "chained": round(sample_rms(chained, samples), 5),
                          "registered": round(sample_rms(final, samples), 5)},
        "views": view_records, "turntable_model": model, **extra, "pairs_first_round": [p.record() for p in first_pairs],
        "dropped": dropped, "verified": {str(v): round(f, 4) for v, f in verified.items()},
        "timings": {"coarse_s": round(t_coarse, 3), "pairs_s": round(t_pairs, 3), "final_pass_s": round(t_final, 3),
                    "turntable_model_s": round(t_model, 3),
                    "total_s": round(time.perf_counter() - t0, 3)},
    }
    return RegistrationResult(final, pairs, report)


def _first_set_frame(poses: dict[int, np.ndarray], prior: dict[int, np.ndarray], views: list[RegView],
                     pairs: list[PairResult], anchor: int) -> tuple[dict[int, np.ndarray], dict]:
    """``poses`` moved as one so that a view of the first scan set keeps its turntable
    prior: the global step's anchor where it lies in that set (then nothing moves), else
    the set's most connected view. The scan frame is then the first set's table frame,
    upright, whichever view anchored the global step (the most connected one can lie in a
    set turned over by hand, and the mesh and the preview lay on their side in its
    frame). The poses, and what was moved for the report."""
    first = min(v.set_index for v in views)
    members = [v.index for v in views if v.set_index == first]
    ref = anchor if anchor in members else anchor_view(members, [p for p in pairs if p.target in members
                                                                   and p.source in members])
    g = prior[ref] @ np.linalg.inv(poses[ref])
    c = transform_points(poses[ref], next(v.centroid for v in views if v.index == ref)[None])
    return {v: g @ m for v, m in poses.items()}, {
        "set": first, "view": ref, "correction_deg": round(rotation_angle_deg(g[:3, :3]), 5),
        "correction_mm": round(float(np.linalg.norm(transform_points(g, c) - c)), 5)}  # at the view's centroid


def _verified_views(prepared: dict[int, _Prepared], poses: dict[int, np.ndarray], pairs: list[PairResult],
                    cfg: RegistrationConfig) -> dict[int, float]:
    """After a coarse alignment without a prior: per view, its best near fraction over its
    pairs at the registered poses (its fine points within ``verify_distance_mm`` of the
    other view's points). A view under ``min_verified`` sits on a wrong coarse alignment
    the global step could not undo: an error, rather than a silently wrong merge."""
    best = {v: 0.0 for v in prepared}
    for p in pairs:
        for i, j in ((p.target, p.source), (p.source, p.target)):
            m = np.linalg.inv(poses[i]) @ poses[j]
            f, _ = near_fraction(transform_points(m, np.asarray(prepared[j].fine.points)),
                                 prepared[i].every_point_tree(), cfg.verify_distance_mm)
            best[j] = max(best[j], f)
    low = [v for v, f in sorted(best.items()) if f < cfg.min_verified]
    if low:
        raise RegistrationError(
            f"view(s) {', '.join(f'{v:03d}' for v in low)}: do not fit the other views after registration "
            f"without a prior (near fraction {min(best[v] for v in low):.3f}, needs min_verified "
            f"{cfg.min_verified:g}): the coarse alignment was wrong")
    return best


def _pair(prepared: dict[int, _Prepared], i: int, j: int, init: np.ndarray, cfg: RegistrationConfig,
          first_mm: float, rng: np.random.Generator, final: bool = False) -> PairResult:
    """ICP of view j onto view i from ``init``: the 2 mm-voxel source from ``first_mm``
    down to ``fine_distance_mm``, or (``final``) the finer source down to
    ``final_distance_mm`` or ``final_noise_factor`` times the pair's noise (median
    point-to-plane distance at ``init``), whichever is larger, from twice that."""
    a, b = prepared[i], prepared[j]
    if final:  # the finer source onto every point of the target, as tight as the pair's noise allows
        noise = plane_residual(np.asarray(b.fine.points), a.view.points, a.view.normals, a.every_point_tree(),
                               init, cfg.fine_distance_mm)
        last = max(cfg.final_distance_mm, cfg.final_noise_factor * noise) if np.isfinite(noise) else cfg.fine_distance_mm
        first_mm = 2 * last
        source, target, rev, rev_target = b.fine, a.target, a.fine, b.target
    else:  # the 2 mm source onto the finer target: 3-5 times faster than onto every point
        source, target, rev, rev_target, last = b.small, a.fine, a.small, b.fine, cfg.fine_distance_mm
    return register_pair(i, j, target, source, a.small_points, init, first_mm, min(first_mm, last),
                         cfg.overlap_distance_mm, cfg.samples_per_pair, rng, (a.tree, b.tree),
                         (rev, rev_target) if cfg.both_ways else None, information=cfg.method == "posegraph")


def _drop_inconsistent(ids: list[int], pairs: list[PairResult], final: dict[int, np.ndarray], extra: dict,
                       anchor: int, cfg: RegistrationConfig):
    """Leave out the pairs the global result disagrees with most (their sample pairs' RMS
    over ``outlier_factor`` times the median of all pairs': a pairwise ICP that slid,
    typically between views far apart), one at a time while the views stay connected, and
    redo the global step; the pairs kept, the poses, and what was dropped."""
    dropped: list[dict] = []
    while cfg.outlier_factor is not None and len(pairs) > len(ids) - 1:
        res = {id(p): sample_rms(final, [_s(p)]) for p in pairs}
        limit = cfg.outlier_factor * float(np.median(list(res.values())))
        worst = [p for p in sorted(pairs, key=lambda p: -res[id(p)]) if res[id(p)] > limit]
        worst = [p for p in worst if len(components(ids, [q for q in pairs if q is not p])) == 1]
        if not worst:
            break
        p = worst[0]
        dropped.append({"target": p.target, "source": p.source, "residual_mm": round(res[id(p)], 5),
                        "limit_mm": round(limit, 5)})
        pairs = [q for q in pairs if q is not p]
        final, extra = _global(final, pairs, anchor, spanning_tree(anchor, pairs), cfg)
    return pairs, final, extra, dropped


def _global(poses: dict[int, np.ndarray], pairs: list[PairResult], anchor: int, tree: list[PairResult],
            cfg: RegistrationConfig) -> tuple[dict[int, np.ndarray], dict]:
    """The global step the config asks for, from ``poses`` (the anchor's is kept)."""
    if cfg.method == "pulli":
        res = pulli(poses, [_s(p) for p in pairs], anchor, cfg.tolerance_mm, cfg.max_iterations)
        return res.poses, {"order": res.order, "sweeps": res.sweeps}
    return posegraph(poses, pairs, anchor, {(p.target, p.source) for p in tree}, cfg.fine_distance_mm,
                     cfg.max_iterations), {}


def _s(p: PairResult) -> Samples:
    return Samples(p.target, p.source, p.samples_target, p.samples_source)
