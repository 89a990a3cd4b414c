"""Calibration data model (and, later, the calibration wizard)."""

from .model import Calibration, LensParams, RigidTransform, StrictModel, TurntableAxis

__all__ = ["Calibration", "LensParams", "RigidTransform", "StrictModel", "TurntableAxis"]
