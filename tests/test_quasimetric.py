"""The quasimetric critic of quasimetric_ppo (firl_torchrl.modules.quasimetric)."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from conftest import TINY
from firl_torchrl.modules.quasimetric import (
    interval_union_length,
    iqe,
    iqe_maxmean,
    iqe_mrn_distance,
    make_quasimetric_critic,
)
from firl_torchrl.recipes import compose, train

SETTINGS = settings(max_examples=100, deadline=None)
COMPONENTS, WIDTH = 3, 12  # 3 groups of 4 reals


def _latents(seed: int, n: int = 3) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    # a coarse grid as well as continuous values, so that ties (shared endpoints) occur
    coarse = torch.randint(-3, 4, (n, WIDTH), generator=g).double()
    fine = torch.randn(n, WIDTH, generator=g, dtype=torch.float64)
    pick = torch.rand(n, 1, generator=g) < 0.5
    return list(torch.where(pick, coarse, fine))


def _brute_union(start: list[float], end: list[float]) -> float:
    """The union's length by sweeping a fine grid of the sorted endpoints' cells."""
    pts = sorted(set(start) | set(end))
    total = 0.0
    for a, b in zip(pts, pts[1:]):
        mid = 0.5 * (a + b)
        if any(s <= mid <= e for s, e in zip(start, end) if e > s):
            total += b - a
    return total


@SETTINGS
@given(st.integers(0, 2**31 - 1))
def test_interval_union_length_equals_a_brute_force_sweep(seed):
    g = torch.Generator().manual_seed(seed)
    start = torch.randint(-5, 5, (6,), generator=g).double()
    end = start + torch.randint(-2, 5, (6,), generator=g).double()
    got = float(interval_union_length(start, end))
    assert got == pytest.approx(_brute_union(start.tolist(), end.tolist()), abs=1e-12)


@SETTINGS
@given(st.integers(0, 2**31 - 1))
def test_iqe_satisfies_the_triangle_inequality_per_component_and_maxmean(seed):
    x, y, z = _latents(seed)
    dxz, dxy, dyz = iqe(x, z, COMPONENTS), iqe(x, y, COMPONENTS), iqe(y, z, COMPONENTS)
    assert (dxz <= dxy + dyz + 1e-9).all()
    w = torch.rand((), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    d = lambda a, b: iqe_maxmean(a, b, COMPONENTS, w)  # noqa: E731
    assert d(x, z) <= d(x, y) + d(y, z) + 1e-9
    # the critic's distance: IQE on the first 8 reals + the symmetric part on the last 4
    d = lambda a, b: iqe_mrn_distance(a, b, 2, 4, w)  # noqa: E731
    assert d(x, z) <= d(x, y) + d(y, z) + 1e-9
    assert float(d(x, x)) < 1e-5  # (the square root's floor: 1e-6)


@SETTINGS
@given(st.integers(0, 2**31 - 1))
def test_iqe_is_zero_on_the_diagonal_and_non_negative(seed):
    x, y, _ = _latents(seed)
    assert float(iqe_maxmean(x, x, COMPONENTS)) == 0.0
    assert (iqe(x, y, COMPONENTS) >= 0).all()


def test_iqe_is_asymmetric():
    x = torch.zeros(4)
    y = torch.tensor([3.0, 0.0, 0.0, 0.0])
    # from x up to y: the interval [0, 3]; from y to x every interval is empty or a point
    assert float(iqe_maxmean(x, y, 1)) == 3.0
    assert float(iqe_maxmean(y, x, 1)) == 0.0


@SETTINGS
@given(st.integers(0, 2**31 - 1))
def test_iqe_asymmetry_is_the_rule_on_random_latents(seed):
    # d(x, y) = d(y, x) only on a null set of continuous latents
    g = torch.Generator().manual_seed(seed)
    a, b = torch.randn(2, WIDTH, generator=g, dtype=torch.float64)
    for d in (
        lambda u, v: iqe_maxmean(u, v, COMPONENTS),
        lambda u, v: iqe_mrn_distance(u, v, 2, 4),
    ):
        assert not math.isclose(float(d(a, b)), float(d(b, a)), abs_tol=1e-12)


def test_bad_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="components=5"):
        iqe(torch.zeros(12), torch.zeros(12), 5)
    with pytest.raises(ValueError, match="w must lie in"):
        iqe_maxmean(torch.zeros(4), torch.zeros(4), 2, w=1.5)
    with pytest.raises(ValueError, match="dim_per_component=0"):
        make_quasimetric_critic(in_features=3, dim_per_component=0)
    with pytest.raises(ValueError, match="sym_dim=12"):
        iqe_mrn_distance(torch.zeros(12), torch.zeros(12), 3, 12)


@pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
def test_the_critic_writes_a_value_bounded_by_its_offset_with_gradients(batch):
    critic = make_quasimetric_critic(
        in_features=3, num_cells=(8,), components=4, dim_per_component=2
    )
    td = critic(TensorDict({"observation": torch.randn(*batch, 3)}, batch))
    v = td["state_value"]
    assert v.shape == (*batch, 1)
    value = critic.module
    assert (v <= value.offset + 1e-7).all()  # V = b - d with d >= 0
    v.sum().backward()
    assert value.goal.grad is not None and value.offset_raw.grad is not None
    assert value.encoder[0].weight.grad is not None


def test_the_recipe_trains_a_tiny_budget(tmp_path):
    cfg = compose(["method=quasimetric_ppo", f"run_dir={tmp_path}", "max_iterations=2", *TINY])
    assert cfg.method.critic == "quasimetric"
    res = train(cfg)
    assert res.iterations == 2 and res.frames == 128
    row = res.history[-1]
    assert math.isfinite(row["train/loss_critic"]) and math.isfinite(row["train/loss_objective"])
    assert type(res.critic.module).__name__ == "QuasimetricValue"


def test_the_critic_reaches_returns_of_a_hundred_within_a_few_ppo_iterations_of_updates():
    # V <= b: b must climb to the task's returns at PPO's learning rate (offset_scale), and
    # d must come back from 0 once b overshoots (the symmetric part keeps its gradient)
    torch.manual_seed(0)
    critic = make_quasimetric_critic(
        in_features=3, num_cells=(16,), components=4, dim_per_component=2, sym_dim=4
    )
    opt = torch.optim.Adam(critic.parameters(), lr=3e-4, eps=1e-5)
    td = TensorDict({"observation": torch.randn(64, 3)}, [64])
    target = 100.0 + 10.0 * td["observation"][:, :1]
    losses = []
    for _ in range(1000):  # about 3 PPO iterations of 320 minibatch steps
        loss = (critic(td.clone(False))["state_value"] - target).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.02 * losses[0]  # from about 10,000 (V = 0) to below 200
    assert float(critic.module.offset) > 90.0
    assert float(critic.module.distance(td["observation"]).std()) > 0.1  # d varies again
