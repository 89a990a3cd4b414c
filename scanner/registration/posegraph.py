"""Global registration by Open3D's pose-graph optimisation (Choi et al. 2015): a node
per view, an edge per registered pair (its ICP transform and information matrix);
every edge is kept (the pairs were checked by their overlap), so this is the
least-squares pose graph, loop closures included."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from .pairwise import PairResult

reg = o3d.pipelines.registration


def posegraph(poses: dict[int, np.ndarray], pairs: list[PairResult], anchor: int,
              tree: set[tuple[int, int]], max_distance_mm: float,
              max_iterations: int = 500) -> dict[int, np.ndarray]:
    """Optimised scan_from_view poses (``anchor`` fixed), starting from ``poses`` (the
    spanning tree's ``tree`` pairs are kept for the record)."""
    ids = sorted(poses)
    node = {v: k for k, v in enumerate(ids)}
    graph = reg.PoseGraph()
    for v in ids:
        graph.nodes.append(reg.PoseGraphNode(np.asarray(poses[v], np.float64)))
    for p in pairs:
        graph.edges.append(reg.PoseGraphEdge(node[p.source], node[p.target], p.target_from_source,
                                             p.information, uncertain=False))
    criteria = reg.GlobalOptimizationConvergenceCriteria()
    criteria.max_iteration = max_iterations
    option = reg.GlobalOptimizationOption(max_correspondence_distance=max_distance_mm,
                                          edge_prune_threshold=0.25, preference_loop_closure=1.0,
                                          reference_node=node[anchor])
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(), criteria, option)
    return {v: np.asarray(graph.nodes[node[v]].pose).copy() for v in ids}
