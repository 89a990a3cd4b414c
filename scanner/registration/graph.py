"""The view graph of registered pairs: the anchor (most connected view), a maximum
spanning tree by overlap, and poses chained along it (sequential registration, before
any loop closes)."""

from __future__ import annotations

import numpy as np

from .pairwise import PairResult


def anchor_view(views: list[int], pairs: list[PairResult]) -> int:
    """The most connected view: most pairs, then the largest summed overlap, then the
    lowest index."""
    degree = {v: 0 for v in views}
    weight = {v: 0.0 for v in views}
    for p in pairs:
        for v in (p.target, p.source):
            degree[v] += 1
            weight[v] += p.overlap
    return max(views, key=lambda v: (degree[v], weight[v], -v))


def components(views: list[int], pairs: list[PairResult]) -> list[list[int]]:
    """Connected groups of views (each sorted), the largest first."""
    parent = {v: v for v in views}

    def root(v: int) -> int:
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for p in pairs:
        parent[root(p.target)] = root(p.source)
    groups: dict[int, list[int]] = {}
    for v in views:
        groups.setdefault(root(v), []).append(v)
    return sorted((sorted(g) for g in groups.values()), key=lambda g: (-len(g), g[0]))


def spanning_tree(anchor: int, pairs: list[PairResult]) -> list[PairResult]:
    """Prim's maximum spanning tree by overlap from ``anchor``, in the order edges join."""
    reached, tree = {anchor}, []
    while True:
        edges = [p for p in pairs if (p.target in reached) != (p.source in reached)]
        if not edges:
            return tree
        best = max(edges, key=lambda p: (p.overlap, -p.target, -p.source))
        tree.append(best)
        reached |= {best.target, best.source}


def chained_poses(anchor_pose: np.ndarray, anchor: int, tree: list[PairResult]) -> dict[int, np.ndarray]:
    """Poses by composing the tree's pairwise transforms outward from the anchor."""
    poses = {anchor: np.asarray(anchor_pose, np.float64)}
    for p in tree:
        if p.target in poses:
            poses[p.source] = poses[p.target] @ p.target_from_source
        else:
            poses[p.target] = poses[p.source] @ np.linalg.inv(p.target_from_source)
    return poses
