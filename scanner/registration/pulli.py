"""Global registration after Pulli (1999), "Multiview registration for large data
sets": the pairwise alignments are kept only as sample point pairs (about 200 a pair);
starting from the most connected view, each view is added to the growing set by the
rigid fit of its samples to its neighbours already placed, the set is relaxed (every
placed view refitted to its placed neighbours, the anchor fixed) until the RMS of the
sample pairs changes by less than a tolerance, and so on until every view is in."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import rigid_fit
from .clouds import transform_points


@dataclass(frozen=True)
class Samples:
    """Corresponding points of views ``a`` and ``b``, each in its own camera frame."""

    a: int
    b: int
    points_a: np.ndarray  # (K, 3)
    points_b: np.ndarray  # (K, 3)


@dataclass
class PulliResult:
    poses: dict[int, np.ndarray]  # scan_from_view
    order: list[int]  # the order views joined the set (the anchor first)
    sweeps: int  # relaxation sweeps in all
    rms_mm: float  # RMS of every sample pair at the end
    history: list[float] = field(default_factory=list)  # RMS after each sweep



def sample_rms(poses: dict[int, np.ndarray], samples: list[Samples], among: set[int] | None = None) -> float:
    """RMS distance (mm) between the sample pairs under ``poses`` (pairs within ``among``)."""
    sq, n = 0.0, 0
    for s in samples:
        if among is not None and not (s.a in among and s.b in among):
            continue
        d = transform_points(poses[s.a], s.points_a) - transform_points(poses[s.b], s.points_b)
        sq += float((d**2).sum())
        n += len(d)
    return float(np.sqrt(sq / n)) if n else 0.0


def _fit_view(view: int, poses: dict[int, np.ndarray], samples: list[Samples], placed: set[int]) -> np.ndarray | None:
    """The pose of ``view`` that best fits its samples to its placed neighbours."""
    src, dst = [], []
    for s in samples:
        if s.a == view and s.b in placed:
            src.append(s.points_a)
            dst.append(transform_points(poses[s.b], s.points_b))
        elif s.b == view and s.a in placed:
            src.append(s.points_b)
            dst.append(transform_points(poses[s.a], s.points_a))
    if not src:
        return None
    return rigid_fit(np.concatenate(src), np.concatenate(dst))


def pulli(poses: dict[int, np.ndarray], samples: list[Samples], anchor: int,
          tolerance_mm: float = 1e-4, max_sweeps: int = 500) -> PulliResult:
    """Global poses from the sample pairs; ``anchor`` keeps its pose in ``poses`` (the
    others' are only used for views no sample reaches, which keep theirs)."""
    poses = {k: np.asarray(v, np.float64).copy() for k, v in poses.items()}
    links: dict[int, int] = {k: 0 for k in poses}
    for s in samples:
        links[s.a] += len(s.points_a)
        links[s.b] += len(s.points_b)
    placed, order, history, sweeps = {anchor}, [anchor], [], 0

    def relax() -> None:
        nonlocal sweeps
        before = sample_rms(poses, samples, placed)
        while sweeps < max_sweeps:
            for v in order[1:]:
                poses[v] = _fit_view(v, poses, samples, placed)
            sweeps += 1
            after = sample_rms(poses, samples, placed)
            history.append(after)
            if abs(before - after) < tolerance_mm:
                break
            before = after

    while True:
        # the view with the most sample pairs to the placed set joins next
        reach: dict[int, int] = {}
        for s in samples:
            for v, w, k in ((s.a, s.b, len(s.points_a)), (s.b, s.a, len(s.points_b))):
                if v not in placed and w in placed:
                    reach[v] = reach.get(v, 0) + k
        if not reach:
            break
        nxt = max(reach, key=lambda v: (reach[v], links[v], -v))
        poses[nxt] = _fit_view(nxt, poses, samples, placed)
        placed.add(nxt)
        order.append(nxt)
        relax()
    return PulliResult(poses, order, sweeps, sample_rms(poses, samples, placed), history)
