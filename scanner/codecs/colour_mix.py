"""The projector's colour mixing as colour codecs use it: the matrix that turns a camera
pixel's per-channel normalised response back into the projector's primaries.

Per camera channel c a pixel sees I_c = u_c + r_c sum_p M[c, p] e_p: u_c the ambient
light and the projector's black, r_c the surface's reflectance in that channel (times the
shading), M the mixing matrix (the sim projector's ``color_mixing``: row = camera
channel, column = primary) and e_p the linear level of primary p (0 black, 1 full). The
white and black frames give W_c - B_c = r_c (1 - b) sum_p M[c, p], so

    n_c = (I_c - B_c) / (W_c - B_c) = (D^-1 M e')_c,   e' = (e - b) / (1 - b)

with D the diagonal of M's row sums: albedo, its colour, ambient light and black level
cancel, and ``e' = unmixing(M) @ n`` with ``unmixing(M) = M^-1 D``."""

from __future__ import annotations

import numpy as np

from ..frames import check_image

Mix3 = tuple[float, float, float]
IDENTITY3: tuple[Mix3, Mix3, Mix3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
MAX_CONDITION = 100.0  # a mixing matrix worse conditioned than this cannot be unmixed


def unmixing(color_mixing: tuple[Mix3, Mix3, Mix3] | np.ndarray) -> np.ndarray:
    """(3, 3) float64 M^-1 D: white-normalised camera channels to the primaries' levels.
    ValueError for a matrix that cannot be unmixed (singular, badly conditioned, or a
    channel that sees no light)."""
    m = np.asarray(color_mixing, np.float64)
    if m.shape != (3, 3) or not np.isfinite(m).all():
        raise ValueError("color_mixing must be a 3x3 matrix of finite numbers")
    rowsum = m.sum(axis=1)
    if (rowsum <= 0).any():
        raise ValueError("color_mixing: every camera channel (row) must see some light")
    if np.linalg.cond(m) > MAX_CONDITION:
        raise ValueError(f"color_mixing: the primaries are too alike to be told apart "
                         f"(condition number {np.linalg.cond(m):.0f}, at most {MAX_CONDITION:.0f})")
    return np.linalg.inv(m) @ np.diag(rowsum)


def check_colour_frame(index: int, image: np.ndarray, codec_name: str, shape: tuple[int, int],
                       patterns: int, dtype: np.dtype | None) -> np.dtype:
    """ValueError unless ``image`` can be frame ``index`` of a colour code's view of
    ``shape`` (rows, columns) with ``patterns`` frames, all of one dtype (``dtype``: the
    earlier frames', None for the first); returns the view's dtype."""
    check_image(image, f"frame {index}")
    if image.ndim != 3:
        raise ValueError(f"frame {index}: the {codec_name} codec decodes colour frames (H, W, 3); "
                         "this one is grey (set the camera's color: true)")
    if image.shape[:2] != tuple(shape):
        raise ValueError(f"frame {index}: expected {shape[1]}x{shape[0]}, got "
                         f"{image.shape[1]}x{image.shape[0]}")
    if not 0 <= index < patterns:
        raise ValueError(f"frame {index}: the {codec_name} codec has {patterns} patterns")
    if dtype is not None and image.dtype != dtype:
        raise ValueError(f"frame {index}: {image.dtype}, the earlier frames are {dtype}")
    return image.dtype
