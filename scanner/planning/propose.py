"""The next views: from the surface not yet seen well (holes and grazing-only regions of
the estimate), greedily the turntable angles of the set the object lies in that would see
most of it well; and turning the object when more of what is left faces the table or the
sky (where a camera and projector beside the table cannot see it from any angle) than
those angles would add: upside down when it faces the table, on its side when it faces up
(a half turn would only put that surface on the table)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..calibration.model import Calibration
from ..pipeline import table_from_camera
from ..planning_config import PlanningConfig
from .coverage import SurfaceEstimate, TakenView
from .visibility import seen_well, view_geometry

UP_COS = 0.5  # normals within 60 degrees of the table's up (down) face up (the table)
TURNS = {
    "upside-down": "turn the object upside down (a half turn about a horizontal axis) and put "
                   "it back in the middle of the table",
    "on-its-side": "lay the object on its side (a quarter turn about a horizontal axis) and put "
                   "it back in the middle of the table",
}


@dataclass
class Proposal:
    """The views proposed: turntable angles in the current set (each with the share of the
    closed surface it would add, seen well), or a turn of the object into a new set."""

    angles_deg: list[float] = field(default_factory=list)
    gains: list[float] = field(default_factory=list)
    turn: str | None = None  # a key of TURNS
    unreachable: dict[str, float] = field(default_factory=dict)  # by where it faces

    @property
    def prompt(self) -> str:
        return TURNS[self.turn] if self.turn else ""

    @property
    def empty(self) -> bool:
        return not self.angles_deg and self.turn is None

    def record(self) -> dict:
        return {"angles_deg": [round(a, 3) for a in self.angles_deg],
                "gains": [round(g, 5) for g in self.gains], "turn": self.turn,
                "unreachable": {k: round(v, 5) for k, v in self.unreachable.items()}}


def set_table_frame(calibration: Calibration, scan_from_camera: np.ndarray, angle_deg: float) -> np.ndarray:
    """A scan set's table frame in the scan frame (scan_from_table), from one of its views:
    the view's pose and the table angle it was taken at."""
    return np.asarray(scan_from_camera, np.float64) @ np.linalg.inv(
        table_from_camera(calibration, float(np.radians(angle_deg))))


def candidate_angles(step_deg: float) -> list[float]:
    """Turntable angles every ``step_deg`` around the table."""
    return [float(a) for a in np.arange(0.0, 360.0 - 1e-9, step_deg)]


def propose(est: SurfaceEstimate, calibration: Calibration, scan_from_table: np.ndarray,
            taken_deg: list[float], cfg: PlanningConfig, turns_left: int) -> Proposal:
    """The next views for the set whose table frame is ``scan_from_table`` (the object lies
    there now; ``taken_deg`` its angles already taken); a turn only when ``turns_left``."""
    target = np.flatnonzero(~est.well)
    prop = Proposal()
    if not len(target):
        return prop
    pts, nrm, area = est.centroids[target], est.normals[target], est.areas[target]
    total = est.total_area
    taken = {round(a % 360.0, 6) for a in taken_deg}
    cands = [a for a in candidate_angles(cfg.step_deg) if round(a, 6) not in taken]
    sees = {}
    for a in cands:
        pose = scan_from_table @ table_from_camera(calibration, float(np.radians(a)))
        sees[a] = seen_well(pts, nrm, view_geometry(calibration, pose, scan_from_table),
                            cfg.max_incidence_deg, est.occluder, cfg.table_radius_mm)
    reachable = np.zeros(len(target), bool)
    for m in sees.values():
        reachable |= m
    left = np.ones(len(target), bool)
    while len(prop.angles_deg) < cfg.views_per_round and sees:
        gain = {a: float(area[m & left].sum()) / total for a, m in sees.items()}
        best = max(gain, key=lambda a: (gain[a], -a))
        if gain[best] < cfg.min_gain:
            break
        prop.angles_deg.append(best)
        prop.gains.append(gain[best])
        left &= ~sees.pop(best)
    up = (nrm @ scan_from_table[:3, 2])
    out_of_reach = ~reachable
    prop.unreachable = {"up": float(area[out_of_reach & (up > UP_COS)].sum()) / total,
                        "down": float(area[out_of_reach & (up < -UP_COS)].sum()) / total,
                        "side": float(area[out_of_reach & (np.abs(up) <= UP_COS)].sum()) / total}
    if cfg.turn_over and turns_left > 0:
        prop.turn = choose_turn(prop.unreachable, sum(prop.gains), cfg.min_gain)
        if prop.turn is not None:
            prop.angles_deg, prop.gains = [], []
    return prop


def choose_turn(unreachable: dict[str, float], angles_gain: float, min_gain: float) -> str | None:
    """Turn when more faces up or down out of every angle's reach than the angles would
    add (once turned, this placement's angles are gone, and a turn sees most of it anew):
    on its side when the sky-facing part is worth it (upside down would put it on the
    table), else upside down; None: no turn."""
    up_down = unreachable["up"] + unreachable["down"]
    if up_down < min_gain or up_down <= angles_gain:
        return None
    return "on-its-side" if unreachable["up"] >= min_gain else "upside-down"


def taken_view(calibration: Calibration, scan_from_camera: np.ndarray, angle_deg: float,
               scan_from_table: np.ndarray | None = None) -> TakenView:
    """A TakenView from a view's pose, its set's table frame defaulting to its own."""
    table = scan_from_table if scan_from_table is not None else set_table_frame(
        calibration, scan_from_camera, angle_deg)
    return TakenView(np.asarray(scan_from_camera, np.float64), table)
