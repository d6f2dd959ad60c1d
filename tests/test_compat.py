"""The private TorchRL / tensordict API of firl_torchrl._compat still behaves as we use it.

An upgrade that removes or changes one of these fails here, by name."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from firl_torchrl import _compat


def test_make_target_param_clones_a_detached_copy():
    p = torch.nn.Parameter(torch.randn(3))
    t = _compat.make_target_param(clone=True)(p)
    assert torch.equal(t, p.detach()) and not t.requires_grad
    assert t.data_ptr() != p.data_ptr()  # a copy: the target moves only through SoftUpdate


def test_estimator_decorators_set_grad_mode_and_skip_existing():
    class Probe:
        differentiable, skip_existing = False, True

        @_compat.self_set_skip_existing
        @_compat.self_set_grad_enabled
        def __call__(self, td):
            from tensordict.nn import skip_existing

            return torch.is_grad_enabled(), skip_existing()

    grad, skip = Probe()(TensorDict({}, []))
    assert grad is False and skip is True
    probe = Probe()
    probe.differentiable, probe.skip_existing = True, False
    with torch.enable_grad():
        assert probe(TensorDict({}, [])) == (True, False)


def test_set_validated_equals_the_public_set():
    td = TensorDict({"a": torch.zeros(4, 1)}, [4])
    source = {"x": torch.randn(4, 3), "y": torch.randn(4, 2, 2)}
    out = _compat.set_validated(td.clone(), "physics", source, torch.Size([4]), td.device)
    ref = td.clone().set("physics", TensorDict(source, [4]))
    assert (out == ref).all()
    assert out["physics"].batch_size == torch.Size([4])
    # and a TensorDictModule downstream reads it as usual
    mod = TensorDictModule(lambda x: x.sum(-1, keepdim=True), [("physics", "x")], ["s"])
    assert torch.allclose(mod(out)["s"], source["x"].sum(-1, keepdim=True))


def test_wrapped_env_reaches_the_library_env_of_gymenv():
    import mujoco
    from torchrl.envs import GymEnv

    env = GymEnv("Hopper-v5")
    try:
        inner = _compat.wrapped_env(env)
        assert isinstance(inner.unwrapped.model, mujoco.MjModel)
    finally:
        env.close()
    assert _compat.wrapped_env(object()) is None
