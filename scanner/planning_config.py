"""The scan plan's ``planning:`` section: how acquisition planning (``scanner capture
--plan auto``, scanner.planning) finds the surface not yet seen well and which further
views it proposes."""

from __future__ import annotations

from pydantic import Field

from .calibration.model import StrictModel


class PlanningConfig(StrictModel):
    """Parameters of acquisition planning on a turntable rig: candidate table angles,
    what counts as seen well, and when to stop."""

    step_deg: float = Field(10.0, gt=0, le=90, description="candidate turntable angles: every "
                            "this many degrees around the table, in the set the object lies in")
    max_incidence_deg: float = Field(70.0, gt=0, lt=90, description="a surface is seen well by "
                                     "a view when both the camera's and the projector's rays meet "
                                     "it within this angle of its normal; beyond: grazing")
    support_mm: float = Field(1.0, gt=0, le=50, description="the closed surface (screened "
                              "Poisson, untrimmed) counts as measured within this distance of a "
                              "merged point; farther: a hole, surface no view measured")
    depth: int = Field(7, ge=5, le=10, description="octree depth of the closed surface the "
                       "planner reasons on")
    views_per_round: int = Field(3, ge=1, le=36, description="turntable angles proposed per round")
    max_rounds: int = Field(4, ge=1, le=20, description="planning rounds at most (each scans "
                            "its proposed views, registers and estimates again)")
    max_views: int = Field(24, ge=1, le=360, description="views the planner may add in all")
    min_gain: float = Field(0.002, ge=0, le=1, description="a view is worth taking when it would "
                            "see at least this fraction of the surface well that no view sees "
                            "well yet; planning stops when no view would, or the estimated coverage "
                            "rose by less than this in a round")
    turn_over: bool = Field(True, description="propose turning the object over (a new scan set) "
                            "when the surface left unseen faces the table")
    turn_over_angles_deg: list[float] | None = Field(
        None, min_length=1, description="the views of the turned-over set (default: the first "
        "set's angles)")
    turn_table_clearance_mm: float = Field(8.0, ge=-1e4, le=1e4, description="after a turn, "
                                           "registration's table_clearance_mm where the plan sets "
                                           "none: the table stays put while the object turns, so "
                                           "it is left out of registration and of the merge")
    table_radius_mm: float = Field(85.0, ge=0, le=1e4, description="the table top as a disc of "
                                   "this radius about the axis at the scan frame's z = 0: it hides "
                                   "what lies behind it from camera and projector")
