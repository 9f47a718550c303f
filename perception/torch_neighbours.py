"""Pure-torch neighbour operations on batched point sets (farthest point sampling, radius and
k-nearest-neighbour search, k-NN interpolation).

They have the signatures of the ``torch_geometric.nn`` functions of the same names, which in
``torch_geometric`` 2.8 need the compiled ``pyg-lib`` (not on PyPI) or ``torch-cluster`` (a long
source build). Points are rows of float tensors (any dimension, the units of the caller, m for
point clouds). A batch vector assigns each row to an example; it must be sorted (as
``torch_geometric`` requires), ``None`` means one example. Searches never cross examples.

Rules (what the tests check against brute force):

- :func:`fps`: per example, ``ceil(ratio * n)`` points (at least 1, at most ``n``); the first is
  the example's first point (or a random one drawn from torch's generator with
  ``random_start``); each next one is the point farthest from those already chosen, the lowest
  index on ties.
- :func:`radius`: for each query in ``y`` the points of ``x`` at squared distance ``< r**2``, at
  most ``max_num_neighbors`` of them. ``order="nearest"`` keeps the nearest (ties: the lower
  index) and lists them nearest first; ``order="index"`` keeps the first ones in index order
  (the rule of ``torch-cluster``'s CUDA kernel). ``torch-cluster``'s CPU rule (k-d tree order,
  biased towards some quadrants) is not reproduced.
- :func:`knn`: for each query the ``k`` nearest points (ties: the lower index), nearest first;
  fewer when the example holds fewer.

Distances are computed as sums of squared coordinate differences (no ``|a|^2 + |b|^2 - 2ab``
expansion, whose cancellation would move points across a radius), in chunks of queries that
keep the distance matrix small.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from typing import Literal

import torch
from torch import Tensor

__all__ = ["fps", "install_into_torch_geometric", "knn", "knn_interpolate", "radius"]

RadiusOrder = Literal["nearest", "index"]

_CHUNK_ELEMENTS = 4_000_000  # query x point distances per chunk (16 MB of float32)


# ----------------------------------------------------------------------------- helpers


def _check_points(name: str, t: object) -> Tensor:
    if not isinstance(t, Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    if t.dim() == 1:
        t = t.view(-1, 1)
    if t.dim() != 2:
        raise ValueError(f"{name} must be a (N, D) tensor, got shape {tuple(t.shape)}")
    if not t.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {t.dtype}")
    return t


def _segments(batch: Tensor | None, n: int, name: str, batch_size: int | None) -> Tensor:
    """Start offsets (B + 1,) of the examples of a sorted batch vector over ``n`` rows."""
    if batch is None:
        return torch.tensor([0, n], dtype=torch.long)
    if not isinstance(batch, Tensor) or batch.dim() != 1 or batch.numel() != n:
        raise ValueError(f"{name} must be a 1-D tensor with one entry per point ({n})")
    if batch.is_floating_point() or batch.dtype == torch.bool:
        raise ValueError(f"{name} must be an integer tensor, got {batch.dtype}")
    b = batch.to(device="cpu", dtype=torch.long)
    if n and (b.min() < 0 or bool((b[1:] < b[:-1]).any())):
        raise ValueError(f"{name} must be sorted and non-negative")
    size = (int(b.max()) + 1 if n else 0) if batch_size is None else int(batch_size)
    if n and size <= int(b.max()):
        raise ValueError(f"batch_size={batch_size} is smaller than the largest batch index")
    counts = torch.bincount(b, minlength=size)
    return torch.cat([torch.zeros(1, dtype=torch.long), counts.cumsum(0)])


def _paired_segments(x: Tensor, y: Tensor, batch_x: Tensor | None, batch_y: Tensor | None,
                     batch_size: int | None) -> tuple[Tensor, Tensor]:
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must have the same dimension, got {x.shape[1]} and "
                         f"{y.shape[1]}")
    if batch_x is None and batch_y is None:
        return _segments(None, x.shape[0], "batch_x", None), _segments(None, y.shape[0],
                                                                       "batch_y", None)
    # One vector missing means all its rows are in example 0.
    if batch_x is None:
        batch_x = torch.zeros(x.shape[0], dtype=torch.long)
    if batch_y is None:
        batch_y = torch.zeros(y.shape[0], dtype=torch.long)
    if batch_size is None:
        # Both segment lists must cover the same examples.
        top = [int(b.max()) + 1 for b in (batch_x, batch_y)
               if isinstance(b, Tensor) and b.numel()]
        batch_size = max(top) if top else 1
    px = _segments(batch_x, x.shape[0], "batch_x", batch_size)
    py = _segments(batch_y, y.shape[0], "batch_y", batch_size)
    return px, py


def _sq_dist(q: Tensor, p: Tensor) -> Tensor:
    """(m, n) squared distances between the rows of ``q`` (m, d) and ``p`` (n, d)."""
    out = torch.zeros(q.shape[0], p.shape[0], dtype=q.dtype, device=q.device)
    for k in range(q.shape[1]):
        diff = q[:, k:k + 1] - p[:, k]
        out.addcmul_(diff, diff)
    return out


def _chunk_rows(n: int) -> int:
    """Queries per chunk against ``n`` points."""
    return max(1, _CHUNK_ELEMENTS // max(n, 1))


def _query_blocks(x: Tensor, y: Tensor, batch_x: Tensor | None, batch_y: Tensor | None,
                  batch_size: int | None) -> Iterator[tuple[int, Tensor, int, Tensor]]:
    """Per example, the rows of ``x`` and blocks of its query rows of ``y``, small enough for
    one dense distance matrix: ``(x0, x rows, c0, y rows)`` with ``x0``/``c0`` the offsets of
    the first row of each in ``x``/``y``. Examples with no ``x`` or no ``y`` rows are skipped."""
    px, py = _paired_segments(x, y, batch_x, batch_y, batch_size)
    for b in range(px.numel() - 1):
        x0, x1 = int(px[b]), int(px[b + 1])
        y0, y1 = int(py[b]), int(py[b + 1])
        if x1 == x0 or y1 == y0:
            continue
        step = _chunk_rows(x1 - x0)
        for c0 in range(y0, y1, step):
            yield x0, x[x0:x1], c0, y[c0:min(y1, c0 + step)]


def _smallest_k(d2: Tensor, k: int) -> Tensor:
    """Column indices (m, k) of the ``k`` smallest entries per row, ascending; ties: lower index.

    ``topk`` leaves the choice among entries equal to the k-th value unspecified, so the ties at
    that value are resolved explicitly and the chosen set is sorted stably.
    """
    kth = torch.topk(d2, k, dim=1, largest=False, sorted=True).values[:, -1:]
    below = d2 < kth
    tied = d2 == kth
    need = k - below.sum(dim=1, keepdim=True)
    chosen = below | (tied & (torch.cumsum(tied, dim=1) <= need))
    cols = chosen.nonzero()[:, 1].view(-1, k)  # row-major: ascending column per row
    vals = torch.gather(d2, 1, cols)
    order = torch.sort(vals, dim=1, stable=True).indices
    return torch.gather(cols, 1, order)


def _fps_one(pts: Tensor, m: int, first: int) -> Tensor:
    """``m`` farthest-point indices into ``pts`` (n, d) starting at ``first``."""
    # Per-coordinate columns and preallocated buffers: the loop runs m times, so per-step
    # allocations would dominate (about 10x slower for 2048 of 20k points).
    cols = [pts[:, k].contiguous() for k in range(pts.shape[1])]
    n = pts.shape[0]
    dist = torch.full((n,), math.inf, dtype=pts.dtype, device=pts.device)
    d = torch.empty_like(dist)
    tmp = torch.empty_like(dist)
    chosen = [first]
    last = first
    for _ in range(1, m):
        p = pts[last].tolist()
        torch.sub(cols[0], p[0], out=d)
        d.mul_(d)
        for k in range(1, len(cols)):
            torch.sub(cols[k], p[k], out=tmp)
            d.addcmul_(tmp, tmp)
        torch.minimum(dist, d, out=dist)
        last = int(torch.argmax(dist))  # the first maximum on ties
        chosen.append(last)
    return torch.tensor(chosen, dtype=torch.long)


# ----------------------------------------------------------------------------- operations


def fps(x: Tensor, batch: Tensor | None = None, ratio: float = 0.5, random_start: bool = True,
        batch_size: int | None = None) -> Tensor:
    """Farthest point sampling per example.

    Parameters
    ----------
    x : (N, D) points.
    batch : (N,) sorted example index of each point, or None (one example).
    ratio : share of each example's points to keep, in (0, 1]; ``ceil(ratio * n)`` are kept.
    random_start : start from a random point of each example (torch's generator) instead of
        its first point.
    batch_size : number of examples, or None to infer it from ``batch``.

    Returns
    -------
    (M,) long indices into ``x``, example by example, in the order they were chosen.
    """
    x = _check_points("x", x)
    r = float(ratio)
    if not (math.isfinite(r) and 0.0 < r <= 1.0):
        raise ValueError(f"ratio must be in (0, 1], got {ratio!r}")
    ptr = _segments(batch, x.shape[0], "batch", batch_size).tolist()
    out = []
    for start, end in zip(ptr[:-1], ptr[1:], strict=True):
        n = end - start
        if n == 0:
            continue
        # A small tolerance: 2048 / 20000 * 20000 must give 2048, not 2049.
        m = min(n, max(1, math.ceil(r * n - 1e-9)))
        pts = x[start:end]
        first = int(torch.randint(n, (1,)).item()) if random_start else 0
        out.append(_fps_one(pts, m, first) + start)
    if not out:
        return torch.zeros(0, dtype=torch.long, device=x.device)
    return torch.cat(out).to(x.device)


def radius(x: Tensor, y: Tensor, r: float, batch_x: Tensor | None = None,
           batch_y: Tensor | None = None, max_num_neighbors: int = 32, num_workers: int = 1,
           batch_size: int | None = None, *, order: RadiusOrder = "index") -> Tensor:
    """Points of ``x`` within ``r`` of each point of ``y`` (same example), capped per query.

    Parameters
    ----------
    x : (N, D) points searched.
    y : (M, D) query points.
    r : radius (same units); a point counts when its squared distance is ``< r**2``.
    batch_x, batch_y : sorted example indices of the rows, or None.
    max_num_neighbors : most neighbours per query.
    num_workers : accepted for signature compatibility; unused.
    batch_size : number of examples, or None to infer it.
    order : which neighbours to keep when more than ``max_num_neighbors`` are in range (see the
        module docstring); ``"index"``, the default, is the rule of ``torch-cluster``'s CUDA
        kernel.

    Returns
    -------
    (2, E) long tensor: row 0 the query index into ``y``, row 1 the neighbour index into ``x``;
    grouped by query in ascending order, and per query in ascending index (``"index"``) or
    nearest first, ties by index (``"nearest"``).
    """
    del num_workers
    x = _check_points("x", x)
    y = _check_points("y", y)
    rr = float(r)
    if not (math.isfinite(rr) and rr >= 0.0):
        raise ValueError(f"r must be a finite number >= 0, got {r!r}")
    if isinstance(max_num_neighbors, bool) or int(max_num_neighbors) < 1:
        raise ValueError(f"max_num_neighbors must be an integer >= 1, got {max_num_neighbors!r}")
    if order not in ("nearest", "index"):
        raise ValueError(f"order must be 'nearest' or 'index', got {order!r}")
    cap = int(max_num_neighbors)
    rows: list[Tensor] = []
    cols: list[Tensor] = []
    dists: list[Tensor] = []
    r2 = rr * rr
    for x0, pts, c0, q in _query_blocks(x, y, batch_x, batch_y, batch_size):
        d2 = _sq_dist(q, pts)
        inside = d2 < r2
        many = inside.sum(dim=1) > cap
        # Queries with at most ``cap`` points in range keep them all (ascending index).
        qi, xi = (inside & ~many[:, None]).nonzero(as_tuple=True)
        parts = [(qi, xi, d2[qi, xi])]
        if bool(many.any()):
            qm = many.nonzero(as_tuple=True)[0]
            if order == "index":
                sub = inside[qm]
                qj, xj = (sub & (torch.cumsum(sub, dim=1) <= cap)).nonzero(as_tuple=True)
                qj = qm[qj]
            else:
                # More than ``cap`` in range: the ``cap`` nearest are all in range.
                cand = _smallest_k(d2[qm], cap)
                qj = qm.view(-1, 1).expand_as(cand).reshape(-1)
                xj = cand.reshape(-1)
            parts.append((qj, xj, d2[qj, xj]))
        for q_idx, x_idx, dd in parts:
            rows.append(q_idx + c0)
            cols.append(x_idx + x0)
            dists.append(dd)
    if not rows:
        return torch.zeros(2, 0, dtype=torch.long, device=x.device)
    row, col, dist = torch.cat(rows), torch.cat(cols), torch.cat(dists)
    # Group by query; within a query nearest first (ties: lower index) or by index.
    key = dist if order == "nearest" else col.to(dist.dtype)
    perm = torch.sort(col, stable=True).indices
    perm = perm[torch.sort(key[perm], stable=True).indices]
    perm = perm[torch.sort(row[perm], stable=True).indices]
    return torch.stack([row[perm], col[perm]]).to(x.device)


def knn(x: Tensor, y: Tensor, k: int, batch_x: Tensor | None = None,
        batch_y: Tensor | None = None, cosine: bool = False, num_workers: int = 1,
        batch_size: int | None = None) -> Tensor:
    """The ``k`` nearest points of ``x`` to each point of ``y`` (same example).

    Parameters
    ----------
    x : (N, D) points searched.
    y : (M, D) query points.
    k : neighbours per query (fewer where an example holds fewer points).
    batch_x, batch_y : sorted example indices of the rows, or None.
    cosine : not supported (Euclidean only); True raises.
    num_workers : accepted for signature compatibility; unused.
    batch_size : number of examples, or None to infer it.

    Returns
    -------
    (2, E) long tensor: row 0 the query index into ``y``, row 1 the neighbour index into ``x``,
    nearest first per query.
    """
    del num_workers
    if cosine:
        raise NotImplementedError("knn(cosine=True) is not implemented; Euclidean only")
    x = _check_points("x", x)
    y = _check_points("y", y)
    if isinstance(k, bool) or int(k) < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    rows, cols = [], []
    for x0, pts, c0, q in _query_blocks(x, y, batch_x, batch_y, batch_size):
        kk = min(int(k), pts.shape[0])
        cand = _smallest_k(_sq_dist(q, pts), kk)
        rows.append(torch.arange(c0, c0 + q.shape[0], device=q.device).repeat_interleave(kk))
        cols.append(cand.reshape(-1) + x0)
    if not rows:
        return torch.zeros(2, 0, dtype=torch.long, device=x.device)
    return torch.stack([torch.cat(rows), torch.cat(cols)]).to(x.device)


def knn_interpolate(x: Tensor, pos_x: Tensor, pos_y: Tensor, batch_x: Tensor | None = None,
                    batch_y: Tensor | None = None, k: int = 3, num_workers: int = 1) -> Tensor:
    """Features at ``pos_y`` by inverse-squared-distance weighting of the ``k`` nearest
    ``pos_x`` (PointNet++ feature propagation).

    Parameters
    ----------
    x : (N, F) features at ``pos_x``.
    pos_x : (N, D) positions of the features.
    pos_y : (M, D) positions to interpolate at.
    batch_x, batch_y : sorted example indices, or None.
    k : neighbours per interpolated point.
    num_workers : accepted for signature compatibility; unused.

    Returns
    -------
    (M, F) features; weights are ``1 / max(d**2, 1e-16)``.
    """
    with torch.no_grad():
        y_idx, x_idx = knn(pos_x, pos_y, k, batch_x, batch_y, num_workers=num_workers)
        diff = pos_x[x_idx] - pos_y[y_idx]
        weights = 1.0 / torch.clamp((diff * diff).sum(dim=-1, keepdim=True), min=1e-16)
    num = torch.zeros(pos_y.shape[0], x.shape[1], dtype=x.dtype, device=x.device)
    num.index_add_(0, y_idx, x[x_idx] * weights.to(x.dtype))
    den = torch.zeros(pos_y.shape[0], 1, dtype=x.dtype, device=x.device)
    den.index_add_(0, y_idx, weights.to(x.dtype))
    return num / den


# ----------------------------------------------------------------------------- installation


def install_into_torch_geometric(force: bool = False) -> list[str]:
    """Put these functions into ``torch_geometric.nn`` (and its ``pool``/``unpool`` modules)
    where ``torch_geometric`` cannot run its own.

    Only names whose compiled back end is missing are replaced (``torch_geometric.typing``'s
    ``WITH_FPS``/``WITH_RADIUS``/``WITH_KNN``), unless ``force``; modules that already did
    ``from torch_geometric.nn import fps`` keep what they bound, so call this before importing
    them.

    Returns
    -------
    The replaced attribute paths, e.g. ``["torch_geometric.nn.fps", ...]``.

    Raises
    ------
    ImportError
        ``torch_geometric`` is not installed.
    """
    import torch_geometric.nn as tg_nn
    import torch_geometric.typing as tg_typing

    missing = {
        "fps": not getattr(tg_typing, "WITH_FPS", False),
        "radius": not getattr(tg_typing, "WITH_RADIUS", False),
        "knn": not getattr(tg_typing, "WITH_KNN", False),
    }
    # knn_interpolate binds torch_geometric's knn at import; it is replaced along with knn.
    missing["knn_interpolate"] = missing["knn"]
    ours = {"fps": fps, "radius": radius, "knn": knn, "knn_interpolate": knn_interpolate}
    replaced = []
    for module_name in ("torch_geometric.nn", "torch_geometric.nn.pool",
                        "torch_geometric.nn.unpool"):
        module = sys.modules.get(module_name) or (tg_nn if module_name.endswith(".nn") else None)
        if module is None:
            continue
        for name, fn in ours.items():
            if (force or missing[name]) and hasattr(module, name):
                setattr(module, name, fn)
                replaced.append(f"{module_name}.{name}")
    return replaced
