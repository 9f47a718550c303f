"""The pure-torch neighbour operations against brute force on small batched clouds."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hypothesis import given, settings  # noqa: E402 - after the skip
from hypothesis import strategies as st  # noqa: E402

from perception import torch_neighbours as tn  # noqa: E402

# Coordinates on a 1/8 grid: squared distances are exact in float64 and ties are frequent, so
# the tie-breaking and strict-radius rules are exercised.
_COORD = st.integers(-4, 4).map(lambda v: v / 8.0)
_POINT = st.tuples(_COORD, _COORD, _COORD)


@st.composite
def batched(draw: st.DrawFn, max_examples: int = 3, max_points: int = 12,
            min_points: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) and a sorted batch vector (n,) over 1..max_examples examples."""
    sizes = draw(st.lists(st.integers(min_points, max_points), min_size=1,
                          max_size=max_examples))
    pts = [draw(st.lists(_POINT, min_size=s, max_size=s)) for s in sizes]
    flat = [p for group in pts for p in group]
    cloud = np.array(flat, dtype=np.float64).reshape(-1, 3)
    batch = np.repeat(np.arange(len(sizes)), sizes)
    return cloud, batch


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(a)


def _sq(a: np.ndarray, b: np.ndarray) -> float:
    d = a - b
    return float(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


# ----------------------------------------------------------------------------- references


def ref_fps(x: np.ndarray, batch: np.ndarray, ratio: float) -> list[int]:
    out: list[int] = []
    for b in np.unique(batch):
        idx = np.nonzero(batch == b)[0]
        m = min(idx.size, max(1, math.ceil(ratio * idx.size - 1e-9)))
        chosen = [0]
        dist = np.full(idx.size, np.inf)
        for _ in range(1, m):
            last = x[idx[chosen[-1]]]
            dist = np.minimum(dist, [_sq(x[i], last) for i in idx])
            chosen.append(int(np.argmax(dist)))
        out += [int(idx[c]) for c in chosen]
    return out


def ref_radius(x: np.ndarray, y: np.ndarray, r: float, bx: np.ndarray, by: np.ndarray,
               cap: int, order: str) -> list[tuple[int, int]]:
    pairs = []
    for q in range(y.shape[0]):
        cand = [(_sq(x[i], y[q]), i) for i in range(x.shape[0])
                if bx[i] == by[q] and _sq(x[i], y[q]) < r * r]
        if order == "nearest":
            cand.sort()
        pairs += [(q, i) for _, i in cand[:cap]]
    return pairs


def ref_knn(x: np.ndarray, y: np.ndarray, k: int, bx: np.ndarray,
            by: np.ndarray) -> list[tuple[int, int]]:
    pairs = []
    for q in range(y.shape[0]):
        cand = sorted((_sq(x[i], y[q]), i) for i in range(x.shape[0]) if bx[i] == by[q])
        pairs += [(q, i) for _, i in cand[:k]]
    return pairs


def _pairs(edge: torch.Tensor) -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a, b in edge.t().tolist()]


# ----------------------------------------------------------------------------- properties


@settings(max_examples=60, deadline=None)
@given(batched(min_points=1), st.sampled_from([0.1, 0.25, 0.5, 0.8, 1.0]))
def test_fps_matches_brute_force(data: tuple[np.ndarray, np.ndarray], ratio: float) -> None:
    x, batch = data
    got = tn.fps(_t(x), _t(batch), ratio=ratio, random_start=False).tolist()
    assert got == ref_fps(x, batch, ratio)


@settings(max_examples=80, deadline=None)
@given(batched(), batched(max_points=6), st.sampled_from([0.0, 0.125, 0.25, 0.4, 1.0]),
       st.integers(1, 5), st.sampled_from(["nearest", "index"]))
def test_radius_matches_brute_force(xs: tuple[np.ndarray, np.ndarray],
                                    ys: tuple[np.ndarray, np.ndarray], r: float, cap: int,
                                    order: str) -> None:
    (x, bx), (y, by) = xs, ys
    got = tn.radius(_t(x), _t(y), r, _t(bx), _t(by), max_num_neighbors=cap, order=order)
    assert _pairs(got) == ref_radius(x, y, r, bx, by, cap, order)


@settings(max_examples=80, deadline=None)
@given(batched(), batched(max_points=6), st.integers(1, 5))
def test_knn_matches_brute_force(xs: tuple[np.ndarray, np.ndarray],
                                 ys: tuple[np.ndarray, np.ndarray], k: int) -> None:
    (x, bx), (y, by) = xs, ys
    got = tn.knn(_t(x), _t(y), k, _t(bx), _t(by))
    assert _pairs(got) == ref_knn(x, y, k, bx, by)


@settings(max_examples=40, deadline=None)
@given(batched(min_points=1), batched(min_points=1, max_points=6), st.integers(1, 4))
def test_knn_interpolate_matches_brute_force(xs: tuple[np.ndarray, np.ndarray],
                                             ys: tuple[np.ndarray, np.ndarray],
                                             k: int) -> None:
    (px, bx), (py, by) = xs, ys
    # Every query's example needs points to interpolate from.
    by = np.minimum(by, bx.max())
    by.sort()
    feat = np.arange(px.shape[0] * 2, dtype=np.float64).reshape(-1, 2)
    got = tn.knn_interpolate(_t(feat), _t(px), _t(py), _t(bx), _t(by), k=k).numpy()
    want = np.zeros((py.shape[0], 2))
    for q, i_list in _group(ref_knn(px, py, k, bx, by)).items():
        w = np.array([1.0 / max(_sq(px[i], py[q]), 1e-16) for i in i_list])
        want[q] = (w[:, None] * feat[i_list]).sum(axis=0) / w.sum()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def _group(pairs: list[tuple[int, int]]) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for q, i in pairs:
        out.setdefault(q, []).append(i)
    return out


# ----------------------------------------------------------------------------- edges


def test_fps_count_is_exact_for_the_network_ratio() -> None:
    x = torch.rand(20000, 3, generator=torch.Generator().manual_seed(0))
    assert tn.fps(x, None, ratio=2048 / 20000, random_start=False).numel() == 2048


def test_fps_random_start_follows_torch_seed() -> None:
    x = torch.rand(200, 3, generator=torch.Generator().manual_seed(1))
    torch.manual_seed(5)
    a = tn.fps(x, None, 0.1)
    torch.manual_seed(5)
    b = tn.fps(x, None, 0.1)
    assert torch.equal(a, b)


def test_radius_is_strict_and_float32_works() -> None:
    x = torch.tensor([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.25, 0.0, 0.0]], dtype=torch.float32)
    y = torch.zeros(1, 3, dtype=torch.float32)
    got = tn.radius(x, y, 0.5, max_num_neighbors=8, order="nearest")
    assert got.tolist() == [[0, 0], [0, 2]]  # nearest first; the point at exactly r is out
    # With a cap, the default keeps the first in index order, "nearest" the nearest.
    x2 = torch.tensor([[0.25, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert tn.radius(x2, torch.zeros(1, 3), 0.5, max_num_neighbors=1).tolist() == [[0], [0]]
    assert tn.radius(x2, torch.zeros(1, 3), 0.5, max_num_neighbors=1,
                     order="nearest").tolist() == [[0], [1]]


def test_missing_batch_vector_means_example_zero() -> None:
    x = torch.tensor([[0.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0]])
    bx = torch.tensor([0, 0, 1])
    got = tn.knn(x, torch.zeros(1, 3), 1, bx, None)
    assert got.tolist() == [[0], [0]]


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: tn.fps(torch.zeros(3, 3), None, ratio=0.0), "ratio"),
        (lambda: tn.fps(torch.zeros(3, 3), torch.tensor([1, 0, 0]), 0.5), "sorted"),
        (lambda: tn.radius(torch.zeros(3, 3), torch.zeros(1, 2), 1.0), "dimension"),
        (lambda: tn.radius(torch.zeros(3, 3), torch.zeros(1, 3), -1.0), "r must"),
        (lambda: tn.radius(torch.zeros(3, 3), torch.zeros(1, 3), 1.0, order="kd"), "order"),
        (lambda: tn.knn(torch.zeros(3, 3), torch.zeros(1, 3), 0), "k must"),
        (lambda: tn.knn(torch.zeros(3, 3, dtype=torch.long), torch.zeros(1, 3), 1), "float"),
    ],
)
def test_bad_arguments_raise(call, match: str) -> None:  # noqa: ANN001 - a lambda
    with pytest.raises(ValueError, match=match):
        call()


def test_install_replaces_only_missing_operations() -> None:
    pytest.importorskip("torch_geometric")
    import torch_geometric.nn as tg_nn
    import torch_geometric.typing as tg_typing

    replaced = tn.install_into_torch_geometric()
    if not tg_typing.WITH_FPS:
        assert tg_nn.fps is tn.fps and "torch_geometric.nn.fps" in replaced
    if not tg_typing.WITH_RADIUS:
        assert tg_nn.radius is tn.radius
    if not tg_typing.WITH_KNN:
        assert tg_nn.knn_interpolate is tn.knn_interpolate
