"""Acquisition planning: what the views so far have not seen well, and which views to take
next (turntable angles, or turning the object over)."""

from .coverage import SurfaceEstimate, TakenView, estimate_surface
from .propose import TURNS, Proposal, propose, set_table_frame, taken_view

__all__ = ["SurfaceEstimate", "TakenView", "estimate_surface", "TURNS", "Proposal", "propose",
           "set_table_frame", "taken_view"]
