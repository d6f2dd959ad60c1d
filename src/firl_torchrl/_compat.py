"""The TorchRL and tensordict private API firl-torchrl uses, in one place.

Each name below is private upstream and may change in an upgrade; each has a one-line reason
and ``tests/test_compat.py`` exercises it, so that an upgrade that removes or changes one fails
there, loudly and by name, instead of somewhere deep in a loss or a transform.
"""

from __future__ import annotations

from tensordict import TensorDict, TensorDictBase

# what LossModule.convert_to_functional(create_target_params=True) applies: FiRLNestedLoss builds the
# target critic for a critic that ClipPPOLoss has already made functional
from torchrl.objectives.common import _make_target_param as make_target_param  # noqa: F401

# the decorators TorchRL's own value estimators (GAE, TD(lambda)) wear: CVaRGAE keeps their
# grad-mode (``differentiable``) and ``skip_existing`` semantics exactly
from torchrl.objectives.value.advantages import (  # noqa: F401
    _self_set_grad_enabled as self_set_grad_enabled,
)
from torchrl.objectives.value.advantages import (  # noqa: F401
    _self_set_skip_existing as self_set_skip_existing,
)

__all__ = [
    "make_target_param",
    "self_set_grad_enabled",
    "self_set_skip_existing",
    "set_validated",
    "wrapped_env",
]


def wrapped_env(env: object) -> object | None:
    """The library env inside a torchrl ``GymEnv`` / ``DMControlEnv`` (``None`` for any other env).

    torchrl's ``_EnvWrapper`` keeps it in the private ``_env`` and has no public accessor;
    MujocoKinematics reads the MuJoCo model/data through it and ``env_dt`` the control step.
    """
    return getattr(env, "_env", None)


def set_validated(
    tensordict: TensorDictBase, key: str, source: dict, batch_size, device
) -> TensorDictBase:
    """Write ``source`` (tensors of the right shapes) as a sub-TensorDict under ``key``.

    ``TensorDict._new_unsafe`` and ``_set_str(validated=True)`` skip the per-key checks of the
    public ``tensordict.set(key, TensorDict(source, ...))``: MujocoKinematics does this once per
    env step, on its hot path, with tensors it built itself.
    """
    tensordict._set_str(
        key,
        TensorDict._new_unsafe(source, batch_size=batch_size, device=device),
        validated=True,
        inplace=False,
    )
    return tensordict
