"""Rig-file sections of the scan stages that run after every view is in (the scan
plan's ``stages`` list), and of scan sets: views grouped by how the object lies."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from .calibration.model import Seed, StrictModel

Positive = Annotated[float, Field(gt=0, le=1e4)]


class RegistrationConfig(StrictModel):
    """Parameters of the ``register`` scan stage (scanner.registration): pairwise
    point-to-plane ICP, then a global step over all views."""

    method: Literal["pulli", "posegraph"] = Field(
        "pulli", description="global step: pulli (Pulli 1999: align each view to the growing "
        "set by ~200 sample pairs per overlapping pair) or posegraph (Open3D's pose graph)")
    prior: Literal["auto", "none"] = Field(
        "auto", description="auto: start each set from the turntable's axis and angles where "
        "the calibration has an axis; none: free-hand, every view placed by verified "
        "coarse alignment")
    voxel_mm: Positive = Field(2.0, description="ICP source points: one per voxel of this size")
    max_distance_mm: Positive = Field(6.0, description="first ICP correspondence distance; "
                                      "halved down to fine_distance_mm")
    fine_distance_mm: Positive = Field(1.0, description="last ICP correspondence distance, "
                                       "also the Tukey kernel's width")
    overlap_distance_mm: Positive = Field(2.0, description="a point overlaps the other view "
                                          "when it has a point within this distance")
    min_overlap: float = Field(0.5, gt=0, le=1, description="pairs that share less (a fraction "
                               "of the smaller view's points) are not registered")
    both_ways: bool = Field(False, description="register each pair in both directions and "
                            "average the two (each direction's bias halves; twice the ICP time)")
    samples_per_pair: int = Field(200, ge=10, le=100_000, description="sample point pairs "
                                  "recorded per pair for the global step")
    tolerance_mm: Positive = Field(1e-4, description="the global step stops when the RMS of "
                                   "the sample pairs changes by less than this")
    max_iterations: int = Field(500, ge=1, le=100_000)
    outlier_factor: float | None = Field(3.0, gt=1, le=100, description="after the global "
                                         "step, pairs whose sample pairs' RMS exceeds this "
                                         "times the median pair's are left out, one at a time "
                                         "(while the views stay connected), and the step rerun; "
                                         "none: keep every pair")
    refine_rounds: int = Field(1, ge=0, le=10, description="the final pass: pairwise ICP "
                               "again from the global poses (sources at final_voxel_mm, down to "
                               "final_distance_mm), then the global step again, this many times")
    turntable_model: Literal["free", "axis"] = Field(
        "free", description="free: every view moves in 6 dof in the global step; axis: after "
        "the global step and the final pass, each turntable scan set's views are re-solved as "
        "turns about one axis line (shared by all sets, fitted) by one angle each, over the "
        "same sample pairs (the report gives the fitted axis against the calibrated one and "
        "each view's angle against the commanded one); without turntable priors (prior: none, or "
        "no turntable axis calibrated) every view stays free, and the report says so")
    max_incidence_deg: float | None = Field(
        None, gt=0, le=90, description="points whose normal turns more than this from their "
        "line of sight to the camera (seen at grazing incidence: the least accurate, and what "
        "neighbouring views overlap in) are left out of registration (not of the merge); "
        "none: every point")
    final_voxel_mm: Positive = Field(0.5, description="final pass: ICP source points, one per "
                                     "voxel of this size (finer than voxel_mm)")
    final_distance_mm: Positive = Field(0.15, description="final pass: last correspondence "
                                        "distance and Tukey width (halved down to it from "
                                        "twice it), or final_noise_factor times the pair's "
                                        "noise where that is larger")
    final_noise_factor: Positive = Field(5.0, description="final pass: the last correspondence "
                                         "distance is at least this times the pair's median "
                                         "point-to-plane distance (noisier views: wider)")
    feature_voxel_mm: Positive = Field(3.0, description="coarse alignment (no prior): FPFH "
                                       "features on a cloud downsampled to this voxel")
    coarse: Literal["ransac", "fgr"] = Field("ransac", description="coarse alignment: Open3D's "
                                             "RANSAC on FPFH matches, or Fast Global Registration, "
                                             "adds its candidate to the verified ones")
    coarse_starts: int = Field(24, ge=0, le=1000, description="coarse alignment: ICP from this "
                               "many rotations (spread over all orientations) about each cloud's "
                               "best-fit sphere centre (else centroid), as more candidates")
    verify_candidates: int = Field(8, ge=1, le=100, description="coarse alignment: the distinct "
                                   "candidates refined at the fine voxel and scored")
    verify_accept: float | None = Field(None, gt=0, le=1, description="coarse alignment: when a "
                                        "feature candidate (FPFH hypotheses, RANSAC / FGR) verifies at "
                                        "this score or better, the coarse_starts candidates are not "
                                        "tried; none: they are tried while verify_candidates has room")
    verify_distance_mm: Positive = Field(0.5, description="coarse alignment: a candidate's score "
                                         "is the fraction of source points within this of the "
                                         "target after a fine ICP; the best wins")
    min_verified: float = Field(0.1, ge=0, le=1, description="coarse alignment: a winner scoring "
                                "less does not place a view (or set); a view left unplaced, or "
                                "after registration nearer none of its pairs, is an error")
    table_clearance_mm: float | None = Field(
        None, ge=-1e4, le=1e4, description="with a turntable: points less than this high "
        "above the calibrated axis point (along the axis, toward the object) are the table: "
        "left out of registration, and out of the merged cloud when the scan has several "
        "sets; none: every point is the object's")
    seed: Seed = 0


class ScanSet(StrictModel):
    """Views taken with the object lying one way (e.g. upright, then turned over): the
    turntable's angles hold within a set, and sets are registered to each other."""

    name: str = Field(min_length=1, max_length=64)
    angles_deg: list[float] = Field(min_length=1)
    prompt: str = Field("", max_length=400, description="what to do before the set (shown to "
                        "the user; a sim turntable places the object as the scene's "
                        "set_poses says)")


STAGE_NAMES = ("register",)
StageName = Literal["register", "mesh", "brdf"]  # mesh, brdf: on the session, after the merge
