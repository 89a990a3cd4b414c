"""Material regions on a mesh: the parts of the surface that one reflectance (Lambert plus
a Blinn-Phong lobe, scanner.appearance.brdf) describes, segmented by albedo and by normal.

- **Albedo**: each mesh vertex's diffuse albedo (the median its observations imply once
  a first, whole-surface lobe is taken off) is clustered: split in two (exact 1-D
  two-means) while the halves differ by more than ``contrast``.
- **Normal**: within an albedo cluster the surface is cut at creases into contiguous
  patches. A crease is where the normals within ``crease_radius_mm`` of a vertex spread
  over more than a smooth surface's do: 1 - |mean of the unit normals| there, which a
  crease of angle A raises to 1 - cos(A / 2) while a smooth surface of curvature radius R
  gives only about (radius / R)^2. Two bodies of different gloss joined along a groove, or
  separate bodies, so become separate patches even where their albedos are equal.
- **Specular evidence**: each patch is fitted alone, and patches are merged back (greedy,
  cheapest first) while describing both with one material raises either one's squared
  error by less than ``merge_tolerance``: patches of one material merge (whatever their
  place), patches whose lobes differ stay apart. A patch that saw no highlight has no
  evidence against the lobe of its neighbour and merges with it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .brdf import Material, Observations, diffuse_estimates, fit_material

MIN_PATCH_OBSERVATIONS = 200  # a patch seen less than this is absorbed by its neighbours


def _two_means(x: np.ndarray) -> tuple[float, float, float]:
    """The best split of sorted values ``x`` into a low and a high cluster (1-D k-means,
    exact: every split point tried): (threshold, mean low, mean high)."""
    csum = np.cumsum(x)
    csq = np.cumsum(x * x)
    n = len(x)
    k = np.arange(1, n)
    left = csq[:-1] - csum[:-1] ** 2 / k
    right = (csq[-1] - csq[:-1]) - (csum[-1] - csum[:-1]) ** 2 / (n - k)
    j = int(np.argmin(left + right))
    return float((x[j] + x[j + 1]) / 2), float(csum[j] / (j + 1)), float((csum[-1] - csum[j]) / (n - j - 1))


@dataclass
class Regions:
    """Material regions: a label per vertex and per triangle, the albedo split thresholds,
    and how many contiguous patches the normals cut the surface into before merging."""

    vertex_label: np.ndarray  # (V,) int64
    triangle_label: np.ndarray  # (T,) int64
    thresholds: list[float] = field(default_factory=list)
    patches: int = 1
    regions: int | None = None  # None: one per albedo cluster

    @property
    def count(self) -> int:
        return self.regions if self.regions is not None else len(self.thresholds) + 1


def albedo_cuts(albedo: np.ndarray, max_regions: int = 4, contrast: float = 0.15,
                min_fraction: float = 0.02) -> list[float]:
    """Albedo thresholds (sorted) splitting the known values of ``albedo`` (NaN: unknown)
    in two, largest cluster first, while the halves' means differ by more than
    ``contrast`` of their mean and each holds ``min_fraction`` of the values."""
    values = np.sort(albedo[np.isfinite(albedo)])
    cuts: list[float] = []
    groups = [values] if len(values) >= 2 else []
    total = max(len(values), 1)
    while groups and len(cuts) + 1 < max_regions:
        groups.sort(key=len)
        g = groups.pop()
        if len(g) < 2:
            break
        t, lo, hi = _two_means(g)
        small = min(np.sum(g < t), np.sum(g >= t))
        if (hi - lo) <= contrast * (hi + lo) / 2 or small < min_fraction * total:
            continue
        cuts.append(t)
        groups += [g[g < t], g[g >= t]]
    return sorted(cuts)


def triangle_labels(labels: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """A triangle takes its vertices' majority label (the first vertex's on a three-way tie)."""
    t = labels[triangles]
    return np.where(t[:, 1] == t[:, 2], t[:, 1], t[:, 0])


def segment(albedo: np.ndarray, triangles: np.ndarray, max_regions: int = 4,
            contrast: float = 0.15, min_fraction: float = 0.02) -> Regions:
    """Regions by albedo alone (``albedo``: per vertex, NaN where unknown): the clusters
    of ``albedo_cuts``; vertices without an estimate take the label most of their
    triangles' other vertices have (the largest region where none has one)."""
    cuts = albedo_cuts(albedo, max_regions, contrast, min_fraction)
    known = np.isfinite(albedo)
    labels = np.full(len(albedo), -1, np.int64)
    labels[known] = np.searchsorted(np.asarray(cuts), albedo[known], side="right")
    labels = fill_labels(labels, triangles, len(cuts) + 1)
    return Regions(labels, triangle_labels(labels, triangles), cuts)


def fill_labels(labels: np.ndarray, triangles: np.ndarray, count: int, rounds: int = 64) -> np.ndarray:
    """Unlabelled vertices (-1) take the most common label among their triangles'
    vertices, repeatedly (growing into unseen parts); the rest the largest region."""
    labels = labels.copy()
    for _ in range(rounds):
        missing = labels < 0
        if not missing.any():
            break
        cells = []
        for a in range(3):
            for b in range(3):
                if a == b:
                    continue
                src = labels[triangles[:, b]]
                ok = (src >= 0) & missing[triangles[:, a]]
                cells.append(triangles[ok, a].astype(np.int64) * count + src[ok])
        votes = np.bincount(np.concatenate(cells), minlength=len(labels) * count
                            ).reshape(len(labels), count)
        new = missing & (votes.sum(axis=1) > 0)
        if not new.any():
            break
        labels[new] = np.argmax(votes[new], axis=1)
    if (labels < 0).any():
        known = labels[labels >= 0]
        labels[labels < 0] = np.bincount(known, minlength=count).argmax() if len(known) else 0
    return labels


def _adjacency(triangles: np.ndarray, vertices: int):
    """The vertex graph (V, V) CSR, 1 between vertices sharing a triangle."""
    from scipy.sparse import coo_matrix

    rows = np.concatenate([triangles[:, a] for a in range(3) for b in range(3) if a != b])
    cols = np.concatenate([triangles[:, b] for a in range(3) for b in range(3) if a != b])
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(vertices, vertices)).tocsr()
    adj.data[:] = 1.0
    return adj


def normal_spread(vertices: np.ndarray, triangles: np.ndarray, normals: np.ndarray,
                  radius_mm: float) -> np.ndarray:
    """(V,) 1 - |mean of the unit ``normals`` around each vertex|, the mean a random walk's
    over the mesh graph spreading about ``radius_mm`` (the walk's steps: the mean edge
    length e, (radius / e)^2 of them, at most 400): 0 on a plane, about
    (radius / R)^2 on a smooth surface of curvature radius R, 1 - cos(A / 2) on a crease
    of angle A."""
    from scipy.sparse import diags

    v = np.asarray(vertices, np.float64)
    if not len(triangles):
        return np.zeros(len(v))
    edge = float(np.mean(np.linalg.norm(v[triangles[:, 0]] - v[triangles[:, 1]], axis=1)))
    steps = int(min(max(round((radius_mm / max(edge, 1e-9)) ** 2), 1), 400))
    adj = _adjacency(triangles, len(v))
    adj = adj + diags(np.ones(len(v)))
    walk = diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj
    m = np.asarray(normals, np.float64)
    for _ in range(steps):
        m = walk @ m
    return 1.0 - np.linalg.norm(m, axis=1)


def crease_spread(crease_deg: float) -> float:
    """The normal spread at the middle of a crease whose two sides' normals differ by
    ``crease_deg`` (half the walk on either side): 1 - cos(A / 2)."""
    return float(1.0 - np.cos(np.radians(crease_deg) / 2))


def patches(labels: np.ndarray, triangles: np.ndarray, crease: np.ndarray,
            min_vertices: int) -> np.ndarray:
    """(V,) patch index: the connected parts of the mesh graph within one label
    (``labels``, per vertex) once the ``crease`` vertices are taken out; parts of fewer
    than ``min_vertices`` and the crease vertices join the patch most of their
    neighbours are in (growing from both sides of a crease to its middle)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    v = len(labels)
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    keep = (labels[e[:, 0]] == labels[e[:, 1]]) & ~crease[e[:, 0]] & ~crease[e[:, 1]]
    e = e[keep]
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(v, v))
    _, comp = connected_components(graph, directed=False)
    comp = comp.astype(np.int64)
    comp[crease] = -1
    sizes = np.bincount(comp[comp >= 0], minlength=int(comp.max()) + 1 if len(comp) else 0)
    big = np.flatnonzero(sizes >= min_vertices)
    if not len(big):
        return np.zeros(v, np.int64)
    index = np.full(len(sizes), -1, np.int64)
    index[big] = np.arange(len(big))
    out = np.where(comp >= 0, index[np.maximum(comp, 0)], -1)
    return fill_labels(out, triangles, len(big))


def _sse(m: Material, obs: Observations, scale: float) -> float:
    r = obs.value - scale / obs.light_mm**2 * m.shade(obs.cos_light, obs.cos_half)
    return float(r @ r)


def merge_patches(obs: Observations, patch: np.ndarray, count: int, scale: float,
                  tolerance: float, max_regions: int, min_shininess: float = 1.0,
                  max_shininess: float = 5000.0) -> np.ndarray:
    """(count,) region of each patch: patches merged, cheapest pair first, while one
    material fitted to both raises either one's squared error by less than
    ``tolerance`` (a fraction), and always while there are more than ``max_regions``;
    ``patch`` the patch of each observation."""
    members = {p: [p] for p in range(count)}
    parts = {p: np.flatnonzero(patch == p) for p in range(count)}
    own = {p: _sse(fit_material(obs.subset(parts[p]), scale, min_shininess, max_shininess),
                   obs.subset(parts[p]), scale) for p in range(count)}

    def cost(a: int, b: int) -> float:
        ia, ib = parts[a], parts[b]
        both = fit_material(obs.subset(np.concatenate([ia, ib])), scale, min_shininess,
                            max_shininess)
        return max(_sse(both, obs.subset(ia), scale) / max(own[a], 1e-12),
                   _sse(both, obs.subset(ib), scale) / max(own[b], 1e-12)) - 1.0

    costs = {(a, b): cost(a, b) for a in members for b in members if a < b}
    while len(members) > 1:
        (a, b), c = min(costs.items(), key=lambda kv: kv[1])
        if c >= tolerance and len(members) <= max_regions:
            break
        members[a] += members.pop(b)
        parts[a] = np.concatenate([parts[a], parts.pop(b)])
        own[a] = _sse(fit_material(obs.subset(parts[a]), scale, min_shininess, max_shininess),
                      obs.subset(parts[a]), scale)
        costs = {k: v for k, v in costs.items() if a not in k and b not in k}
        costs.update({(min(a, o), max(a, o)): cost(min(a, o), max(a, o)) for o in members if o != a})
    region = np.zeros(count, np.int64)
    for r, ps in enumerate(sorted(members.values())):
        region[ps] = r
    return region


def find_regions(obs: Observations, vertices: np.ndarray, triangles: np.ndarray,
                 normals: np.ndarray, scale: float, *, max_regions: int = 4,
                 contrast: float = 0.15, crease_deg: float = 40.0, crease_radius_mm: float = 1.5,
                 merge_tolerance: float = 0.1, min_fraction: float = 0.02,
                 min_shininess: float = 1.0, max_shininess: float = 5000.0) -> Regions:
    """Material regions of a mesh (``vertices``, ``triangles``, unit vertex ``normals``)
    from its observations: albedo clusters, cut at creases of ``crease_deg`` or more
    (0: not by normal) into patches, merged back by their fitted materials."""
    whole = fit_material(obs, scale, min_shininess, max_shininess)
    by_albedo = segment(diffuse_estimates(obs, scale, len(vertices), whole), triangles,
                        max_regions, contrast, min_fraction)
    if crease_deg <= 0:
        return by_albedo
    spread = normal_spread(vertices, triangles, normals, crease_radius_mm)
    patch = patches(by_albedo.vertex_label, triangles, spread > crease_spread(crease_deg),
                    max(int(min_fraction * len(vertices)), 1))
    count = int(patch.max()) + 1
    seen = np.bincount(patch[obs.vertex], minlength=count)
    if (seen < MIN_PATCH_OBSERVATIONS).any() and (seen >= MIN_PATCH_OBSERVATIONS).any():
        ok = seen >= MIN_PATCH_OBSERVATIONS  # the rarely seen ones join their neighbours
        index = np.cumsum(ok) - 1
        patch = fill_labels(np.where(ok[patch], index[patch], -1), triangles, int(ok.sum()))
        count = int(ok.sum())
    elif not (seen >= MIN_PATCH_OBSERVATIONS).any():
        patch, count = np.zeros(len(vertices), np.int64), 1
    region = merge_patches(obs, patch[obs.vertex], count, scale, merge_tolerance, max_regions,
                           min_shininess, max_shininess)
    labels = region[patch]
    return Regions(labels, triangle_labels(labels, triangles), by_albedo.thresholds, count,
                   int(region.max()) + 1)
