"""The scan stages a scan plan's ``stages`` list names, built for a calibration: what
``scanner capture`` and ``scanner process`` run after the views, before the merge.
Each stage's module is imported only when a plan names it (registration pulls in
Open3D, which ``import scanner`` must not)."""

from __future__ import annotations

from .calibration.model import Calibration
from .config import ScanPlan
from .appearance.view_albedo import AlbedoStep, albedo_settings
from .pipeline import ScanStage


def build_scan_stages(plan: ScanPlan, calibration: Calibration) -> list[ScanStage]:
    """One stage per name in ``plan.stages``, in order, with its section's parameters."""
    stages: list[ScanStage] = []
    for name in plan.stages:
        if name == "register":
            from .registration.stage import Register

            stages.append(Register(plan.registration, calibration))
    return stages


def albedo_step(plan: ScanPlan, rig: dict, calibration: Calibration) -> AlbedoStep | None:
    """The albedo step of a plan whose ``colour`` is albedo (None otherwise), for a rig
    (its sections as session.json keeps them) and calibration."""
    if plan.colour != "albedo":
        return None
    codec = plan.codec.model_dump(mode="json")
    return AlbedoStep(calibration, albedo_settings(plan.albedo, rig, calibration, codec))
