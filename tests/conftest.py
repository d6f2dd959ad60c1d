"""Test-session set-up shared by every test module."""

from __future__ import annotations

import os

# Off-screen MuJoCo rendering, never a display (dm_control picks its GL backend at import).
os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

# Tiny tensors everywhere: extra intra-op threads only add contention on a 2-core machine.
torch.set_num_threads(1)

#: the smallest training run of the recipes (hydra overrides): 8 envs x 8 steps per
#: iteration, 2 minibatch updates of 32 frames, one epoch, a [16, 16] network, no bar.
#: The test modules import it (``from conftest import TINY``).
TINY = (
    "task.num_envs=8",
    "collector.frames_per_batch=64",
    "ppo.mini_batch_size=32",
    "ppo.epochs=1",
    "hidden=[16,16]",
    "progress=false",
)

#: a short episode for the smoke tests that evaluate on the default task ``DirectionalTerrain``
#: (the seeds' terrain: 600 steps of 0.05 s by default, each about 2x the contour layout's
#: cost): 100 steps (hydra override of ``make_env``'s ``horizon``)
SHORT = "+task.env_kwargs.horizon=100"


def rollout_observations(env, actions):
    """``[T, *B, obs]`` next observations of ``env`` driven by the fixed ``actions``
    (``[T, *B, act]``) from a reset: the open-loop rollout two envs are compared on."""
    from torchrl.envs.utils import step_mdp

    td = env.reset()
    out = []
    for a in actions:
        td["action"] = a
        td = env.step(td)
        out.append(td["next", "observation"].clone())
        td = step_mdp(td)
    return torch.stack(out)
