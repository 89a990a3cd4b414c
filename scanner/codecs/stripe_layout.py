"""Where the stripes of a boundary code lie on a projector (BCSL, the 4-frame stripe
boundary code): side by side, equally wide, centred; each boundary between two."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError

MIN_STRIPE_PX = 4  # narrower stripes do not survive the projector's and camera's blur


def layout(projector_width: int, stripes: int, stripe_width: int | None, code_name: str,
           remedy: str) -> tuple[int, int]:
    """(stripe width, offset of the first stripe's left edge) in projector columns;
    ``stripe_width`` None: the widest that fits. ConfigError (naming ``code_name`` and
    suggesting ``remedy``) when the stripes do not fit the projector."""
    w, n = int(projector_width), int(stripes)
    width = stripe_width if stripe_width is not None else w // n
    if width < MIN_STRIPE_PX:
        raise ConfigError(f"scan.codec: {code_name} has {n} stripes; a {w}-column projector "
                          f"gives them {w / n:.1f} columns each, under {MIN_STRIPE_PX}: {remedy}")
    if width * n > w:
        raise ConfigError(f"scan.codec.stripe_width: {n} stripes of {width} columns need "
                          f"{width * n}, the projector has {w} (at most {w // n})")
    return width, (w - width * n) // 2


def boundary_columns(width: int, offset: int, boundaries: int) -> np.ndarray:
    """(boundaries,) float64: projector column of each boundary (between the pixel
    centres on either side of it)."""
    return offset + width * np.arange(1, boundaries + 1, dtype=np.float64) - 0.5


def stripe_of_column(width: int, offset: int, stripes: int, projector_width: int) -> np.ndarray:
    """(Wp,) the stripe each projector column shows."""
    cols = np.arange(int(projector_width))
    return np.clip((cols - offset) // width, 0, stripes - 1)
