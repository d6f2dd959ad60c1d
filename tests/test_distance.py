"""The lattice quasi-metric d_F on a height map (firl_torchrl.geometry.distance)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from firl_torchrl.geometry import (
    critical_grade,
    finsler_distance,
    lattice_edge_costs,
    terrain_finsler_cost,
)
from firl_torchrl.geometry.distance import lattice_offsets

SETTINGS = settings(max_examples=50, deadline=None)


def _plane(H: int, W: int, slope: float, cell_size: float = 1.0) -> torch.Tensor:
    """A uniform slope rising with the row index: ``h = slope * y``."""
    rows = torch.arange(H, dtype=torch.float64) * cell_size
    return (slope * rows)[:, None].expand(H, W).clone()


def _terrain(seed: int, H: int, W: int, roughness: float) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return roughness * torch.randn(H, W, generator=g, dtype=torch.float64)


def _lateral_sign_changes(path):
    cols = [c for _, c in path]
    steps = [b - a for a, b in zip(cols, cols[1:]) if b != a]
    return sum(1 for a, b in zip(steps, steps[1:]) if (a > 0) != (b > 0))


def _path_cost(path, height, **kw):
    src, dst, cost = lattice_edge_costs(height, **kw)
    W = height.shape[1]
    table = {(s, d): c for s, d, c in zip(src.tolist(), dst.tolist(), cost.tolist())}
    return sum(table[(a[0] * W + a[1], b[0] * W + b[1])] for a, b in zip(path, path[1:]))


TERRAIN = st.tuples(
    st.integers(0, 2**31 - 1),  # seed
    st.integers(2, 7),  # H
    st.integers(2, 7),  # W
    st.floats(0.0, 3.0),  # roughness
)
COSTS = st.fixed_dictionaries(
    {
        "beta": st.floats(0.0, 3.0),
        "grade_gain": st.floats(0.0, 5.0),
        "w_energy": st.floats(0.1, 2.0),
        "w_drift": st.floats(0.0, 2.0),
        "connectivity": st.sampled_from([8, 16]),
    }
)


def test_flat_ground_gives_the_symmetric_lattice_length():
    height = torch.zeros(7, 7, dtype=torch.float64)
    d = finsler_distance(height, 0.5, source=(3, 3)).distance
    assert d[3, 3] == 0
    torch.testing.assert_close(d[3, 4], torch.tensor(0.5, dtype=torch.float64))
    torch.testing.assert_close(d[4, 4], torch.tensor(0.5 * math.sqrt(2), dtype=torch.float64))
    torch.testing.assert_close(d[4, 5], torch.tensor(0.5 * math.sqrt(5), dtype=torch.float64))
    torch.testing.assert_close(d[3, 6], torch.tensor(1.5, dtype=torch.float64))
    back = finsler_distance(height, 0.5, source=(0, 6)).distance
    torch.testing.assert_close(back[3, 3], d[0, 6], rtol=0, atol=1e-12)


@pytest.mark.parametrize("grade_gain", [0.0, 2.0])
def test_uphill_costs_more_than_downhill(grade_gain):
    height = _plane(12, 7, slope=0.3)
    up = finsler_distance(height, source=(0, 3), target=(11, 3), grade_gain=grade_gain)
    down = finsler_distance(height, source=(11, 3), target=(0, 3), grade_gain=grade_gain)
    d_up, d_down = up.distance[11, 3].item(), down.distance[0, 3].item()
    assert d_up > d_down + 1.0
    # downhill pays only the 3-D length of the straight line
    assert d_down == pytest.approx(11 * math.sqrt(1 + 0.3**2), rel=1e-12)
    if grade_gain == 0.0:
        assert d_up - d_down == pytest.approx(0.3 * 11, rel=1e-12)  # beta * climb


@SETTINGS
@given(terrain=TERRAIN, beta=st.floats(0.0, 3.0), w_drift=st.floats(0.0, 2.0), data=st.data())
def test_asymmetry_is_exactly_the_height_difference_without_grade_term(
    terrain, beta, w_drift, data
):
    """F(d) - F(-d) = w_d beta dz, so every path's cost minus its reverse's is
    w_d beta (h(y) - h(x)); hence d(x, y) - d(y, x) = w_d beta (h(y) - h(x))."""
    seed, H, W, rough = terrain
    height = _terrain(seed, H, W, rough)
    x = (data.draw(st.integers(0, H - 1)), data.draw(st.integers(0, W - 1)))
    y = (data.draw(st.integers(0, H - 1)), data.draw(st.integers(0, W - 1)))
    kw = dict(beta=beta, w_drift=w_drift)
    d_xy = finsler_distance(height, source=x, **kw).distance[y]
    d_yx = finsler_distance(height, source=y, **kw).distance[x]
    expected = w_drift * beta * (height[y] - height[x])
    assert (d_xy - d_yx).item() == pytest.approx(expected.item(), abs=1e-9 * (1 + d_xy.item()))


@SETTINGS
@given(terrain=TERRAIN, costs=COSTS, data=st.data())
def test_triangle_inequality_on_random_triples(terrain, costs, data):
    seed, H, W, rough = terrain
    height = _terrain(seed, H, W, rough)
    cell = st.tuples(st.integers(0, H - 1), st.integers(0, W - 1))
    x, y, z = data.draw(cell), data.draw(cell), data.draw(cell)
    d_x = finsler_distance(height, source=x, **costs).distance
    d_y = finsler_distance(height, source=y, **costs).distance
    assert d_x[x] == 0 and (d_x >= 0).all()
    assert d_x[z] <= d_x[y] + d_y[z] + 1e-9 * (1 + d_x[z])


@SETTINGS
@given(terrain=TERRAIN, costs=COSTS, scale=st.floats(0.1, 10.0))
def test_distance_is_one_homogeneous_in_the_terrain_scale(terrain, costs, scale):
    seed, H, W, rough = terrain
    height = _terrain(seed, H, W, rough)
    d1 = finsler_distance(height, 0.7, source=(0, 0), **costs).distance
    d2 = finsler_distance(scale * height, 0.7 * scale, source=(0, 0), **costs).distance
    torch.testing.assert_close(d2, scale * d1, rtol=1e-10, atol=1e-12)


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    beta=st.floats(0.0, 3.0),
    grade_gain=st.floats(0.0, 5.0),
    t=st.one_of(st.just(0.0), st.floats(1e-6, 10.0)),  # not subnormal: l = 0 means vertical
)
def test_local_cost_is_positively_one_homogeneous(seed, beta, grade_gain, t):
    d = torch.randn(16, 3, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    f = terrain_finsler_cost(d, beta, grade_gain)
    torch.testing.assert_close(terrain_finsler_cost(t * d, beta, grade_gain), t * f)
    assert (f > 0).all()


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), beta=st.floats(0.0, 3.0), w_drift=st.floats(0.0, 3.0))
def test_local_cost_is_subadditive_without_grade_term(seed, beta, w_drift):
    """grade_gain=0: F is a Finsler (Randers-type) norm, convex and subadditive."""
    g = torch.Generator().manual_seed(seed)
    d1, d2 = torch.randn(2, 32, 3, generator=g, dtype=torch.float64)
    f = lambda d: terrain_finsler_cost(d, beta, 0.0, 1.0, w_drift)  # noqa: E731
    assert (f(d1 + d2) <= f(d1) + f(d2) + 1e-12).all()


@pytest.mark.parametrize("grade_gain", [1.0, 4.0])
def test_grade_term_breaks_convexity_exactly_above_the_critical_grade(grade_gain):
    """Two traverses at the critical grade g* beat the direct climb on a plane of slope s > g*
    (F(d1) + F(d2) < F(d1 + d2)), and never win on a slope s < g*."""
    g_star = critical_grade(grade_gain)
    assert g_star**2 * math.sqrt(1 + g_star**2) == pytest.approx(1 / grade_gain)

    def cost(d):
        return terrain_finsler_cost(torch.tensor(d, dtype=torch.float64), 1.0, grade_gain).item()

    for s, tacks in [(2.0 * g_star, True), (0.9 * g_star, False)]:
        direct = cost([0.0, 1.0, s])  # straight up the fall line, climb s
        # traverse at grade g <= s: lateral offset +-w, same climb split in two
        best = min(
            cost([w, 0.5, 0.5 * s]) + cost([-w, 0.5, 0.5 * s])
            for w in torch.linspace(0.0, 5.0, 501).tolist()
        )
        if tacks:
            assert best < direct - 1e-3
        else:
            assert best == pytest.approx(direct, rel=1e-12)  # w = 0, the straight line


@pytest.mark.parametrize("samples", [1, 3, 8])
def test_edge_integral_is_exact_on_a_plane(samples):
    height = _plane(5, 5, slope=0.8) + 0.3 * torch.arange(5, dtype=torch.float64)
    src, dst, cost = lattice_edge_costs(height, samples=samples, grade_gain=1.5)
    ref_src, ref_dst, ref = lattice_edge_costs(height, samples=1, grade_gain=1.5)
    assert torch.equal(src, ref_src) and torch.equal(dst, ref_dst)
    torch.testing.assert_close(cost, ref, rtol=1e-12, atol=1e-12)


def test_edge_list_has_every_in_bounds_move():
    src, dst, _ = lattice_edge_costs(torch.zeros(5, 6, dtype=torch.float64))
    expected = sum(
        (5 - abs(di)) * (6 - abs(dj)) for di, dj in lattice_offsets(16)
    )  # every in-bounds (cell, move) pair
    assert len(src) == expected
    assert len(set(zip(src.tolist(), dst.tolist()))) == expected


@pytest.mark.parametrize("grade_gain", [0.0, 4.0])
def test_path_is_a_lattice_path_whose_cost_is_the_distance(grade_gain):
    height = _terrain(3, 9, 8, 1.0)
    res = finsler_distance(height, 0.5, source=(0, 1), target=(8, 6), grade_gain=grade_gain)
    assert res.path[0] == (0, 1) and res.path[-1] == (8, 6)
    moves = set(lattice_offsets(16))
    assert all((b[0] - a[0], b[1] - a[1]) in moves for a, b in zip(res.path, res.path[1:]))
    cost = _path_cost(res.path, height, cell_size=0.5, grade_gain=grade_gain)
    assert cost == pytest.approx(res.distance[8, 6].item(), rel=1e-12)
    assert res.predecessor[0, 1] == -1


def _climb(slope: float, grade_gain: float, H: int = 31, W: int = 11):
    height = _plane(H, W, slope)
    res = finsler_distance(
        height, source=(0, W // 2), target=(H - 1, W // 2), grade_gain=grade_gain
    )
    straight = [(i, W // 2) for i in range(H)]
    return res, _path_cost(straight, height, grade_gain=grade_gain)


def test_cheapest_path_tacks_on_a_steep_slope():
    grade_gain = 4.0
    slope = 3.0 * critical_grade(grade_gain)  # ~1.43, well above g* ~ 0.475
    res, straight_cost = _climb(slope, grade_gain)
    d = res.distance[-1, 5].item()
    excursion = max(abs(c - 5) for _, c in res.path)
    assert _lateral_sign_changes(res.path) >= 2
    assert excursion >= 2
    assert d < 0.8 * straight_cost  # tacking is much cheaper than the direct climb


def test_path_goes_straight_on_a_gentle_slope():
    grade_gain = 4.0
    slope = 0.4 * critical_grade(grade_gain)
    res, straight_cost = _climb(slope, grade_gain)
    assert max(abs(c - 5) for _, c in res.path) <= 1
    assert _lateral_sign_changes(res.path) == 0
    assert res.distance[-1, 5].item() == pytest.approx(straight_cost, rel=1e-12)


def test_convex_finsler_norm_never_tacks():
    """grade_gain=0 keeps F convex: on any uniform slope the straight line is cheapest."""
    res, straight_cost = _climb(1.5, 0.0)
    assert [c for _, c in res.path] == [5] * len(res.path)
    assert res.distance[-1, 5].item() == pytest.approx(straight_cost, rel=1e-12)


def test_beta_map_equal_to_a_constant_matches_the_scalar():
    height = _terrain(1, 6, 7, 0.8)
    a = finsler_distance(height, source=(2, 3), beta=1.7, grade_gain=1.0).distance
    b = finsler_distance(
        height, source=(2, 3), beta=torch.full((6, 7), 1.7, dtype=torch.float64), grade_gain=1.0
    ).distance
    torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


def test_a_dear_band_is_avoided():
    """beta as a map: a band of expensive climbing in the middle columns is walked around."""
    height = _plane(12, 9, slope=0.5)
    beta = torch.ones(12, 9, dtype=torch.float64)
    beta[:, 3:6] = 50.0
    res = finsler_distance(height, source=(0, 4), target=(11, 4), beta=beta)
    climbs = [(a, b) for a, b in zip(res.path, res.path[1:]) if b[0] != a[0]]
    assert climbs and all(a[1] not in (3, 4, 5) and b[1] not in (3, 4, 5) for a, b in climbs)
    straight = finsler_distance(height, source=(0, 4), target=(11, 4), beta=1.0)
    assert {c for _, c in straight.path} == {4}  # without the band it climbs straight


@pytest.mark.parametrize(
    "match, kwargs",
    [
        ("height", dict(height=torch.zeros(5), source=(0,))),
        ("height", dict(height=torch.full((3, 3), float("nan")), source=(0, 0))),
        ("cell_size", dict(height=torch.zeros(3, 3), cell_size=0.0, source=(0, 0))),
        ("cell_size", dict(height=torch.zeros(3, 3), cell_size=-1.0, source=(0, 0))),
        ("source", dict(height=torch.zeros(3, 3), source=(3, 0))),
        ("source", dict(height=torch.zeros(3, 3), source=5)),
        ("target", dict(height=torch.zeros(3, 3), source=(0, 0), target=(0, -1))),
        ("beta", dict(height=torch.zeros(3, 3), source=(0, 0), beta=-1.0)),
        ("beta", dict(height=torch.zeros(3, 3), source=(0, 0), beta=torch.ones(2, 3))),
        ("grade_gain", dict(height=torch.zeros(3, 3), source=(0, 0), grade_gain=-0.5)),
        ("w_energy", dict(height=torch.zeros(3, 3), source=(0, 0), w_energy=float("inf"))),
        ("connectivity", dict(height=torch.zeros(3, 3), source=(0, 0), connectivity=4)),
        ("samples", dict(height=torch.zeros(3, 3), source=(0, 0), samples=0)),
    ],
)
def test_bad_inputs_raise(match, kwargs):
    with pytest.raises(ValueError, match=match):
        finsler_distance(**kwargs)
