"""Registration of a scan's views into one frame (issue 12): pairwise point-to-plane
ICP, Pulli's global registration or Open3D's pose graph, coarse alignment by features
where there is no prior, and the ``register`` scan stage."""

from .clouds import RegView, reg_view
from .register import RegistrationResult, register_views

__all__ = ["RegView", "RegistrationResult", "reg_view", "register_views"]
