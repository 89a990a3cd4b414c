"""Which frames of a pattern sequence can be checked for staleness, for any codec.

A frame is stale when the camera still saw the previous pattern (the display latency
outran the wait). Where a pattern changes every projector pixel from the one before it
(white to black, a pattern to its inverse), every lit camera pixel must change too, so
the frame is checked against the previous one. A codec without such pairs (phase
shifting, colour codes, grey levels) gets a sync flash: before every ``SYNC_EVERY``-th
unchecked pattern in a row the projector briefly shows that pattern's opposite (black
where it is bright, white where it is dark), and the pattern's frame is checked against
the flash's; the first pattern of such a code gets one too, so a camera lagging from the
start is caught. A sequence of fewer patterns (a white frame to light a board) goes
unchecked, as nothing decodes it. The
flashes are extra patterns loaded after the codec's own and never enter the stack."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .types import PatternSequence

SYNC_EVERY = 4  # at most this many patterns in a row go unchecked
CHANGE_DN = 64  # a projector pixel "changes" by at least this much
DENSE = 0.9  # ... and a pattern change is checkable when this fraction of pixels do


def changes_everywhere(a: np.ndarray, b: np.ndarray) -> bool:
    """Every projector pixel (nearly) changes from ``a`` to ``b``: then every lit camera
    pixel must change too, however small the object."""
    return bool(np.mean(cv2.absdiff(a, b) > CHANGE_DN) > DENSE)


def opposite(pattern: np.ndarray) -> np.ndarray:
    """The sync flash for ``pattern``: at least 128 grey levels from it at every pixel."""
    return np.where(pattern > 127, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class CapturePlan:
    """How to capture one sequence: what the projector holds (the codec's patterns, then
    any sync flashes), the pattern shown and settled before the first (``prime``), and
    for each pattern what its frame is checked against: ``"previous"``, a sync flash's
    index in ``loaded``, or nothing (None)."""

    loaded: PatternSequence
    n_patterns: int
    prime: int | None
    check: tuple[object, ...]

    @property
    def sync_count(self) -> int:
        return len(self.loaded) - self.n_patterns


PLAN_CACHE_SIZE = 2  # plans kept, most recent first out last: each holds its sequence (45 MB
# for Gray code at 1280x800), so a process scanning again and again keeps two, not nine
_plans: dict[int, tuple[PatternSequence, CapturePlan]] = {}


def capture_plan(sequence: PatternSequence) -> CapturePlan:
    """The plan of ``sequence`` (computed once per sequence object)."""
    hit = _plans.get(id(sequence))
    if hit is not None and hit[0] is sequence:
        return hit[1]
    images = sequence.images
    # prime: the pattern least like the first, so a camera lagging from the start shows
    prime = int(np.argmax([np.mean(cv2.absdiff(img[::8, ::8], images[0][::8, ::8])) for img in images]))
    prime_ok = changes_everywhere(images[prime], images[0])
    check: list[object] = []
    flashes: list[np.ndarray] = []
    unchecked = 0
    for i in range(len(images)):
        dense = prime_ok if i == 0 else changes_everywhere(images[i], images[i - 1])
        if dense:
            check.append("previous")
            unchecked = 0
        elif unchecked + 1 >= SYNC_EVERY or (i == 0 and len(images) >= SYNC_EVERY):
            check.append(len(images) + len(flashes))
            flashes.append(opposite(images[i]))
            unchecked = 0
        else:
            check.append(None)
            unchecked += 1
    loaded = sequence
    if flashes:
        names = tuple(f"sync-{k:03d}" for k in range(len(flashes)))
        loaded = PatternSequence(np.concatenate([images, np.stack(flashes)]), sequence.names + names)
    plan = CapturePlan(loaded, len(images), prime if prime_ok else None, tuple(check))
    _plans.pop(id(sequence), None)
    while len(_plans) >= PLAN_CACHE_SIZE:
        _plans.pop(next(iter(_plans)))  # the oldest
    _plans[id(sequence)] = (sequence, plan)
    return plan


def capture_sequence(sequence: PatternSequence) -> PatternSequence:
    """What to load into the projector to capture ``sequence`` (itself when no sync
    flash is needed, as for Gray code)."""
    return capture_plan(sequence).loaded
