"""firl_torchrl.modules: quantile critic and actor builders."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor

from firl_torchrl.modules import (
    STATE_VALUE_QUANTILES,
    make_categorical_actor,
    make_quantile_critic,
    make_tanh_normal_actor,
)


@pytest.mark.parametrize("batch", [(), (4,), (6, 4)])
def test_quantile_critic_shapes(batch):
    critic = make_quantile_critic(7, in_features=3)
    td = critic(TensorDict({"observation": torch.randn(*batch, 3)}, batch))
    assert td[STATE_VALUE_QUANTILES].shape == (*batch, 7)
    assert critic.out_keys == [STATE_VALUE_QUANTILES]


def test_quantile_critic_several_keys_lazy_and_custom_out_key():
    critic = make_quantile_critic(
        5, in_keys=["a", ("b", "c")], out_key=("critic", "z"), num_cells=(8,)
    )
    td = TensorDict({"a": torch.randn(2, 3), "b": {"c": torch.randn(2, 4)}}, [2])
    out = critic(td)
    assert out["critic", "z"].shape == (2, 5)
    first = critic.module[0]
    assert first.in_features == 7  # the lazy layer materialised on 3 + 4 inputs


def test_quantile_critic_initial_atoms_are_small_and_trainable():
    torch.manual_seed(0)
    critic = make_quantile_critic(16, in_features=4)
    z = critic(TensorDict({"observation": torch.randn(64, 4)}, [64]))[STATE_VALUE_QUANTILES]
    assert z.abs().max() < 0.2  # output gain 0.01 (PPO example style)
    z.sum().backward()
    assert all(p.grad is not None for p in critic.parameters())


def test_quantile_critic_in_sequential_and_vmap():
    critic = make_quantile_critic(4, in_features=2)
    seq = TensorDictSequential(critic)
    x = torch.randn(3, 5, 2)
    td = TensorDict({"observation": x}, [3, 5])
    ref = seq(td.clone())[STATE_VALUE_QUANTILES]
    vm = torch.vmap(lambda t: critic(t))(td.clone())[STATE_VALUE_QUANTILES]
    torch.testing.assert_close(ref, vm)


def test_quantile_critic_bad_args():
    with pytest.raises(ValueError, match="num_quantiles"):
        make_quantile_critic(0)
    with pytest.raises(ValueError, match="in_keys"):
        make_quantile_critic(3, in_keys=[])


def test_tanh_normal_actor_bounds_logprob_and_modes():
    torch.manual_seed(0)
    spec = Bounded(low=-2.0, high=torch.tensor([2.0, 0.5]), shape=(2,))
    actor = make_tanh_normal_actor(spec, in_features=3)
    assert isinstance(actor, ProbabilisticActor)
    td = actor(TensorDict({"observation": torch.randn(256, 3)}, [256]))
    a = td["action"]
    assert a.shape == (256, 2)
    assert torch.all(a[:, 0].abs() <= 2.0) and torch.all(a[:, 1] <= 0.5)
    assert torch.all(a[:, 1] >= -2.0)
    assert td["action_log_prob"].shape == (256,)
    dist = actor.get_dist(td)
    torch.testing.assert_close(dist.log_prob(a), td["action_log_prob"])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        d1 = actor(td.select("observation").clone())["action"]
        d2 = actor(td.select("observation").clone())["action"]
    torch.testing.assert_close(d1, d2)


def test_tanh_normal_actor_state_dependent_scale():
    actor = make_tanh_normal_actor(action_dim=3, in_features=4, scale="state_dependent")
    td = actor(TensorDict({"observation": torch.randn(5, 4)}, [5]))
    assert td["scale"].shape == (5, 3) and torch.all(td["scale"] > 0)
    ind = make_tanh_normal_actor(action_dim=3, in_features=4)
    td = ind(TensorDict({"observation": torch.randn(5, 4)}, [5]))
    # one learned scale per action dim, the same for every state
    torch.testing.assert_close(td["scale"], td["scale"][:1].expand(5, 3))


def test_tanh_normal_actor_bad_args():
    with pytest.raises(ValueError, match="action_dim"):
        make_tanh_normal_actor(in_features=3)
    with pytest.raises(ValueError, match="scale"):
        make_tanh_normal_actor(action_dim=1, scale="learned")


def test_categorical_actor_integer_and_one_hot():
    torch.manual_seed(0)
    actor = make_categorical_actor(3, in_features=4, num_cells=(8,))
    td = actor(TensorDict({"observation": torch.randn(10, 4)}, [10]))
    assert td["action"].dtype == torch.int64 and td["action"].shape == (10,)
    assert torch.all((td["action"] >= 0) & (td["action"] < 3))
    probs = torch.softmax(td["logits"], -1)
    torch.testing.assert_close(
        td["action_log_prob"], probs.gather(-1, td["action"].unsqueeze(-1)).squeeze(-1).log()
    )
    oh = make_categorical_actor(3, in_features=4, one_hot=True)
    td = oh(TensorDict({"observation": torch.randn(10, 4)}, [10]))
    assert td["action"].shape == (10, 3)
    assert torch.all(td["action"].sum(-1) == 1)
    with pytest.raises(ValueError, match="num_actions"):
        make_categorical_actor(1)
