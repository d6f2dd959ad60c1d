"""Observation normalisation of the MuJoCo recipes (``task.obs_norm``, issue 42 item 2):
TorchRL's VecNormV2 in the training env over statistics shared with the learner, saved in the
checkpoint, frozen at evaluation (the policy reads raw observations)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import ObservationNorm, VecNormV2
from torchrl.envs.utils import step_mdp

from conftest import TINY, rollout_observations
from firl_torchrl.recipes import RecipeError, compose, graph, train
from firl_torchrl.recipes.compare import _evaluate, evaluate_checkpoint, load_actor

MONITOR = {"w_energy": 1.0, "w_drift": 1.0, "w_friction": 1.0, "beta": 1.0, "lam": 1.0}


def _stats(task="SlopedHopper-12"):
    return graph.make_obs_norm(compose([f"task={task}", *TINY]))


def test_the_mujoco_recipes_normalise_and_directional_terrain_does_not():
    for task in ("SlopedHopper-12", "SlopedWalker2d-5-wind", "SlopedHalfCheetah-5", "SpotRamp"):
        assert compose([f"task={task}"]).task.obs_norm is True
    assert compose(["task=DirectionalTerrain"]).task.obs_norm is False
    assert graph.make_obs_norm(compose(["task=DirectionalTerrain"])) is None


def test_statistics_pool_the_batch_and_are_shared():
    stats = _stats()
    assert stats.is_shared() and stats["loc", "observation"].shape == (11,)
    env = graph.build_train_env("SlopedHopper-12", 4, {}, None, MONITOR, seed=0, obs_norm=stats)
    torch.manual_seed(0)
    rollout_observations(env, torch.rand(20, 4, 3) * 2 - 1)
    # the env's transform writes into the very tensors the learner holds
    # the first reset (no statistics yet) and 20 steps, of 4 envs each; later resets don't count
    assert int(stats["count", "observation"]) == 4 * 21
    assert float(stats["var", "observation"].min()) > 0


def test_frozen_policy_normalises_as_the_training_env():
    """The evaluation's ObservationNorm (``normalized_policy``) maps a raw observation where the
    training env's VecNormV2 maps it, under the same (frozen) statistics."""
    stats = _stats()
    torch.manual_seed(1)
    actions = torch.rand(31, 2, 3) * 2 - 1
    norm_env = graph.build_train_env(
        "SlopedHopper-12", 2, {}, None, MONITOR, seed=5, obs_norm=stats
    )
    raw_env = graph.build_train_env("SlopedHopper-12", 2, {}, None, MONITOR, seed=5)
    (vecnorm,) = [t for t in norm_env.transform if isinstance(t, VecNormV2)]
    normed = []
    td = norm_env.reset()
    for i, a in enumerate(actions):
        if i == 30:
            vecnorm.freeze()  # the last step normalises with fixed statistics
            frozen = stats.clone()
        td["action"] = a
        td = norm_env.step(td)
        normed.append(td["next", "observation"].clone())
        td = step_mdp(td)
    raw = rollout_observations(raw_env, actions)
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    ident = TensorDictModule(torch.nn.Identity(), in_keys=["observation"], out_keys=["seen"])
    policy = graph.normalized_policy(ident, frozen)
    out = policy(TensorDict({"observation": raw[30]}, [2]))["seen"]
    torch.testing.assert_close(out, normed[30], rtol=1e-5, atol=1e-5)
    assert not torch.allclose(raw[30], normed[30])


def test_no_statistics_no_wrapper():
    actor = torch.nn.Identity()
    assert graph.normalized_policy(actor, None) is actor


def test_ray_backend_is_refused():
    cfg = compose(["task=SlopedHopper-12", "collector=ray", *TINY])
    with pytest.raises(RecipeError, match="task.obs_norm"):
        graph.make_obs_norm(cfg)


def test_checkpoint_carries_the_statistics_and_evaluate_repeats_the_run(tmp_path):
    cfg = compose(
        [
            "method=ppo",
            "task=SlopedHopper-12",
            f"run_dir={tmp_path / 'run'}",
            "collector.total_frames=128",
            *TINY,
        ]
    )
    result = train(cfg)
    ckpt = torch.load(result.run_dir / "checkpoint.pt", weights_only=False)
    assert int(ckpt["obs_norm"]["count"]["observation"]) > 0
    torch.testing.assert_close(
        ckpt["obs_norm"]["loc"]["observation"], result.obs_norm["loc", "observation"]
    )
    policy, saved = load_actor(result.run_dir)
    assert isinstance(policy[0], ObservationNorm)  # raw observations in
    # firl evaluate of the folder = the run's own evaluation through result.policy
    a = _evaluate(result.policy, cfg, 4, [10000])
    b = evaluate_checkpoint(result.run_dir, episodes=4)
    for key in ("success_rate", "fall_rate", "energy", "cvar_cost"):
        torch.testing.assert_close(a["deterministic", key], b["deterministic", key])
    torch.testing.assert_close(
        a["deterministic", "episodes", "cost"], b["deterministic", "episodes", "cost"]
    )


def test_resume_continues_the_statistics(tmp_path):
    base = ["method=ppo", "task=SlopedHopper-12", f"run_dir={tmp_path / 'run'}", *TINY]
    first = train(compose([*base, "collector.total_frames=64"]))
    count = int(first.obs_norm["count", "observation"])
    second = train(compose([*base, "collector.total_frames=128", f"resume={first.run_dir}"]))
    assert int(second.obs_norm["count", "observation"]) > count


def test_policy_file_evaluates_without_the_checkpoint(tmp_path):
    """The reproduction grids commit ``policy.pt`` (not the git-ignored checkpoint): it loads
    for evaluation, gives the same numbers, is small, and refuses a resume."""
    from firl_torchrl.recipes import checkpoint as ckpts

    cfg = compose(
        ["method=ppo", "task=SlopedHopper-12", f"run_dir={tmp_path / 'run'}", *TINY]
        + ["collector.total_frames=64"]
    )
    result = train(cfg)
    before = evaluate_checkpoint(result.run_dir, episodes=3)
    (result.run_dir / ckpts.CHECKPOINT).unlink()
    assert (result.run_dir / ckpts.POLICY).stat().st_size < 200_000
    after = evaluate_checkpoint(result.run_dir, episodes=3)
    torch.testing.assert_close(
        before["deterministic", "episodes", "cost"], after["deterministic", "episodes", "cost"]
    )
    with pytest.raises(RecipeError, match="policy.pt"):
        ckpts.load_resume_checkpoint(result.run_dir)


def test_the_per_leaf_update_is_vecnormv2s_bit_for_bit():
    """_StepVecNorm's update and normalisation (plain tensor ops per leaf) against VecNormV2's
    own (TensorDict ops) on a real env: every normalised observation and every statistic equal,
    through steps and partial resets."""

    class TensorDictOps(graph._StepVecNorm):
        _stateful_update = VecNormV2._stateful_update
        _stateful_norm = VecNormV2._stateful_norm

    outs, stats = [], []
    for cls in (graph._StepVecNorm, TensorDictOps):
        shared = _stats()
        env = graph.build_train_env("SlopedHopper-12-wind", 4, {}, None, MONITOR, seed=3)
        env.append_transform(
            cls(
                in_keys=[graph.OBS_NORM_KEY],
                decay=graph.OBS_NORM_DECAY,
                eps=graph.OBS_NORM_EPS,
                shared_data=shared,
                reduce_batch_dims=True,
            )
        )
        torch.manual_seed(0)
        # 120 steps of random actions: the hopper falls, so the envs reset partially
        outs.append(rollout_observations(env, torch.rand(120, 4, 3) * 2 - 1))
        stats.append(shared.clone())
        env.close()
    assert torch.equal(outs[0], outs[1])
    assert (stats[0] == stats[1]).all()


def test_a_normalized_policy_rolls_out_as_the_actor_does(tmp_path):
    """``env.rollout(n, policy)`` takes the evaluation policy (raw observations in) as it takes
    a TensorDictModule actor: TorchRL does not wrap it with the env's observation keys."""
    res = train(
        compose(
            [
                "task=SlopedHopper-12",
                "method=ppo",
                f"run_dir={tmp_path}",
                "max_iterations=1",
                "compile=false",
                "collector.sync=true",
                *TINY,
            ]
        )
    )
    from firl_torchrl.envs import make_env

    env = make_env("SlopedHopper-12", num_envs=2, seed=0)  # raw observations, as a user's
    td = env.rollout(4, res.policy, break_when_any_done=False)
    assert td["action"].shape == (2, 4, 3)
    env.close()
