"""Issue 11's speed paths give the plain path's results at a fixed seed.

* ``method.loss.functional=false`` (TorchRL's ``ClipPPOLoss`` calls the actor and critic
  directly instead of swapping a parameter TensorDict into them at every call): the same
  computation, so bit-equal. The scalar-critic PPO recipes (ppo, ppo_finsler) use it.
* ``optim.fused=true`` (torch's fused CPU Adam kernel): the same update rule in another
  order of float32 operations, so equal within a stated tolerance, not bit for bit.
"""

from __future__ import annotations

import pytest
import torch

from conftest import TINY
from firl_torchrl.recipes import RecipeError, compose, train

RUN = [*TINY, "max_iterations=2", "checkpoint.every=2"]


def _train(tmp_path, name: str, *overrides: str):
    cfg = compose([f"run_dir={tmp_path}/{name}", *RUN, *overrides])
    return train(cfg)


def _params(res) -> dict[str, torch.Tensor]:
    return {
        **res.actor.state_dict(),
        **{f"critic.{k}": v for k, v in res.critic.state_dict().items()},
    }


@pytest.mark.parametrize("method", ["ppo", "ppo_finsler"])
def test_the_scalar_ppo_recipes_run_torchrls_loss_non_functionally(method):
    cfg = compose([f"method={method}", *RUN])
    assert cfg.method.loss.functional is False


@pytest.mark.parametrize("method", ["ppo", "ppo_finsler"])
def test_a_non_functional_ppo_loss_trains_bit_for_bit_like_the_functional_one(tmp_path, method):
    a = _train(tmp_path, "functional", f"method={method}", "method.loss.functional=true")
    b = _train(tmp_path, "direct", f"method={method}", "method.loss.functional=false")
    pa, pb = _params(a), _params(b)
    assert pa.keys() == pb.keys()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    strip = ("fps", "fps_collect")
    rows = [[{k: v for k, v in r.items() if k not in strip} for r in x.history] for x in (a, b)]
    assert rows[0] == rows[1]


@pytest.mark.parametrize("method", ["ppo", "firl"])
def test_fused_adam_trains_like_the_default_adam_within_float32_rounding(tmp_path, method):
    extra = ["method.num_quantiles=8"] if method == "firl" else []
    a = _train(tmp_path, "loop", f"method={method}", *extra)
    b = _train(tmp_path, "fused", f"method={method}", "optim.fused=true", *extra)
    pa, pb = _params(a), _params(b)
    # two iterations (dozens of Adam steps, data collected by the updated policy): the
    # weights move by ~1e-2 from their start; the two kernels differ by float32 rounding
    for k in pa:
        torch.testing.assert_close(pb[k], pa[k], rtol=1e-4, atol=1e-5, msg=k)


def test_fused_adam_needs_a_boolean(tmp_path):
    with pytest.raises(RecipeError, match="optim.fused"):
        _train(tmp_path, "bad", "method=ppo", "optim.fused=maybe")
