r"""``evaluate(policy, task_id, ...)``: evaluation episodes and their metrics, per seed.

For every seed the env is built (``make_env(task_id, seed=seed, ...)`` or a user factory),
completed with :class:`~firl_torchrl.transforms.FinslerTransform` (when the env does not
already write ``"finsler_cost"``) and :class:`~firl_torchrl.transforms.energy.EnergyMeter`
(when it does not already write ``("episode", ...)``), and run with the policy until each
env slot of the batch has finished its share of the ``episodes`` (slot ``i`` of ``B`` runs
``episodes // B + (i < episodes % B)`` episodes; keeping each slot's *first* episodes, not
the first to finish overall, avoids biasing the sample towards short, fallen episodes).
Envs are auto-reset the TorchRL way (``step_and_maybe_reset``). Each mode runs under
TorchRL's exploration type: ``ExplorationType.DETERMINISTIC`` (the policy's mode / mean) or
``ExplorationType.RANDOM`` (sampling); both modes use the same env and torch seeds (common
random numbers). The global torch RNG is forked, so evaluation leaves it untouched.

Per episode: ``success`` (the task's success flag set at some step and no fall), ``fall``
(the fall flag at the final step), ``energy``, ``distance``, ``peak_contact_force``,
``finsler_cost`` and ``length`` (EnergyMeter's values at the final step) and ``return``
(sum of the reward). Success/fall flags are read from ``("task", "success")`` /
``("task", "fall")`` (every registered task writes them); an env with neither gets
``fall = terminated`` and ``success = not fall``, only when ``success_key=None`` and
``fall_key=None`` are passed explicitly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from firl_torchrl import keys
from firl_torchrl.evaluation.metrics import summarize_episodes
from firl_torchrl.keys import (
    EPISODE_DISTANCE,
    EPISODE_ENERGY,
    EPISODE_FINSLER,
    EPISODE_LENGTH,
    EPISODE_PEAK_FORCE,
    TASK_FALL,
    TASK_SUCCESS,
)
from firl_torchrl.transforms.energy import EnergyMeter

__all__ = ["evaluate", "run_episodes", "MODES"]

#: result entry -> exploration type
MODES = {"deterministic": ExplorationType.DETERMINISTIC, "stochastic": ExplorationType.RANDOM}


def _modes(deterministic: bool | str) -> list[str]:
    if deterministic is True:
        return ["deterministic"]
    if deterministic is False:
        return ["stochastic"]
    if deterministic == "both":
        return ["deterministic", "stochastic"]
    raise ValueError(
        f"deterministic must be True, False or 'both', got deterministic={deterministic!r}."
    )


def _obs_keys(env: EnvBase) -> set:
    return set(env.observation_spec.keys(True, True))


def _forward_direction(env: EnvBase) -> tuple[float, ...] | None:
    """The innermost base env's declared ``forward_direction`` (a 3-vector), or ``None``."""
    base = env
    while hasattr(base, "base_env"):
        base = base.base_env
    forward = getattr(base, "forward_direction", None)
    return None if forward is None else tuple(float(v) for v in forward)


def prepare_env(
    env: EnvBase, finsler: Mapping[str, Any] | None = None, energy: Mapping[str, Any] | None = None
) -> EnvBase:
    """Append FinslerTransform / EnergyMeter to ``env`` where it lacks their keys.

    The meter's distance runs along ``energy["forward"]`` when given, else along the base
    env's ``forward_direction`` (a world-frame 3-vector) when it declares one (the seeds'
    terrain: start to goal, uphill), else EnergyMeter's default ("world ``+x`` along the
    slope").

    Args:
        env: the task env (it must write the physics keys).
        finsler: keyword arguments of :class:`~firl_torchrl.transforms.FinslerTransform`
            (default weights when ``None``).
        energy: keyword arguments of :class:`~firl_torchrl.transforms.energy.EnergyMeter`.

    Examples:
        >>> from firl_torchrl.envs import make_env
        >>> from firl_torchrl.evaluation import prepare_env
        >>> env = prepare_env(make_env("DirectionalTerrain", num_envs=2, seed=0))
        >>> env.transform[-1].forward_vector.tolist()  # uphill, towards the goal (0, 10)
        [0.0, 1.0, 0.0]
    """
    from firl_torchrl.transforms import FinslerTransform

    have = _obs_keys(env)
    transforms = []
    if keys.FINSLER_COST not in have:
        transforms.append(FinslerTransform(**dict(finsler or {})))
    if EPISODE_ENERGY not in have:
        energy = dict(energy or {})
        forward = _forward_direction(env)
        if "forward" not in energy and forward is not None:
            energy["forward"] = forward
        transforms.append(EnergyMeter(finsler=True, **energy))
    elif EPISODE_FINSLER not in have:
        raise ValueError(
            "the env already carries an EnergyMeter that does not accumulate finsler_cost; "
            "put FinslerTransform before it (or remove it and let evaluate add both)."
        )
    if not transforms:
        return env
    return TransformedEnv(
        env, Compose(*transforms), auto_unwrap=True
    )  # the default, said (no warning)


def _policy_step(policy: Callable | None, env: EnvBase, td: TensorDictBase) -> TensorDictBase:
    if policy is None:
        return env.rand_action(td)
    out = policy(td)
    return td if out is None else out


def run_episodes(
    env: EnvBase,
    policy: Callable | None,
    episodes: int,
    *,
    success_key: NestedKey | None = TASK_SUCCESS,
    fall_key: NestedKey | None = TASK_FALL,
    max_steps: int | None = None,
) -> TensorDict:
    """Run ``env`` with ``policy`` until ``episodes`` episodes are done; return them ``[E]``.

    ``env`` must carry an EnergyMeter with ``finsler_cost`` (see :func:`prepare_env`).
    ``policy=None`` takes random actions. Episodes are ordered by env slot, then by time.

    Raises:
        RuntimeError: when the episodes do not finish within ``max_steps`` env steps
            (default ``1000 * episodes`` plus a margin): an env without a horizon.
    """
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ValueError(f"episodes must be an int >= 1, got episodes={episodes!r}.")
    have = _obs_keys(env)
    for key in (EPISODE_ENERGY, EPISODE_FINSLER):
        if key not in have:
            raise KeyError(
                f"run_episodes needs {key!r} in the env's observations: wrap the env with "
                "prepare_env(env) (FinslerTransform, then EnergyMeter)."
            )
    keys_to_check = [k for k in (success_key, fall_key) if k is not None]
    for key in keys_to_check:
        if key not in have:
            raise KeyError(
                f"the env has no {key!r} entry; pass success_key=/fall_key= naming the "
                "task's flags, or None for both to use fall = terminated, success = not fall."
            )
    if (success_key is None) != (fall_key is None):
        raise ValueError("pass both success_key and fall_key, or neither (None for both).")
    slots = max(1, math.prod(env.batch_size))
    quota = torch.full((slots,), episodes // slots, dtype=torch.int64)
    quota[: episodes % slots] += 1
    if max_steps is None:
        max_steps = 1000 * (int(quota.max()) + 1)
    count = torch.zeros(slots, dtype=torch.int64)
    ret = torch.zeros(slots, dtype=torch.float64)
    ever_success = torch.zeros(slots, dtype=torch.bool)
    records: list[dict[str, torch.Tensor]] = []

    def flat(td: TensorDictBase, key: NestedKey) -> torch.Tensor:
        return td.get(key).reshape(slots, -1)[:, 0].cpu()

    td = env.reset()
    steps = 0
    while bool((count < quota).any()):
        if steps >= max_steps:
            raise RuntimeError(
                f"run_episodes: {int(count.sum())}/{episodes} episodes finished after "
                f"{max_steps} env steps; the env needs a horizon (truncation), or raise "
                "max_steps."
            )
        td = _policy_step(policy, env, td)
        td, td_next = env.step_and_maybe_reset(td)
        nxt = td.get("next")
        steps += 1
        done = flat(nxt, "done").bool()
        ret += flat(nxt, "reward").to(torch.float64)
        if success_key is not None:
            ever_success |= flat(nxt, success_key).bool()
        take = done & (count < quota)
        if take.any():
            idx = take.nonzero().squeeze(-1)
            if fall_key is not None:
                fall = flat(nxt, fall_key).bool()[idx]
                success = ever_success[idx] & ~fall
            else:
                fall = flat(nxt, "terminated").bool()[idx]
                success = ~fall
            records.append(
                {
                    "slot": idx,
                    "index": count[idx].clone(),
                    "success": success,
                    "fall": fall,
                    "energy": flat(nxt, EPISODE_ENERGY)[idx],
                    "distance": flat(nxt, EPISODE_DISTANCE)[idx],
                    "peak_contact_force": flat(nxt, EPISODE_PEAK_FORCE)[idx],
                    "finsler_cost": flat(nxt, EPISODE_FINSLER)[idx],
                    "length": flat(nxt, EPISODE_LENGTH)[idx],
                    "return": ret[idx].to(torch.float32),
                }
            )
            count[idx] += 1
        # episodes that ended (taken or beyond quota) start afresh
        ret = torch.where(done, 0.0, ret)
        ever_success &= ~done
        td = td_next
    cat = {k: torch.cat([r[k] for r in records]) for k in records[0]}
    order = torch.argsort(cat["slot"] * (int(quota.max()) + 1) + cat["index"])
    out = {k: v[order] for k, v in cat.items() if k != "index"}
    return TensorDict(out, batch_size=[episodes])


def evaluate(
    policy: Callable | None,
    task_id: str,
    episodes: int = 100,
    seeds: int | Sequence[int] = (0,),
    deterministic: bool | str = "both",
    fall_penalty: float = 10.0,
    *,
    env_factory: Callable[[int], EnvBase] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    num_envs: int | None = None,
    alpha: float = 0.1,
    finsler: Mapping[str, Any] | None = None,
    energy: Mapping[str, Any] | None = None,
    success_key: NestedKey | None = TASK_SUCCESS,
    fall_key: NestedKey | None = TASK_FALL,
    max_steps: int | None = None,
) -> TensorDict:
    r"""Evaluate ``policy`` on ``task_id``: per seed and mode, the FiRL evaluation metrics.

    Args:
        policy: a TensorDict callable (``TensorDictModule``, ``ProbabilisticActor``, ...)
            writing ``"action"``; ``None`` takes uniformly random actions (in every mode).
        task_id: a registered task (``firl_torchrl.envs.list_tasks()``); with
            ``env_factory`` it is only the label stored in the result.
        episodes: episodes per (seed, mode).
        seeds: one seed or several; each seeds the env and torch (policy sampling).
        deterministic: ``True`` (``ExplorationType.DETERMINISTIC``), ``False`` (``RANDOM``)
            or ``"both"``.
        fall_penalty: cost added to a fallen episode's ``sum_t F_t dt`` (``>= 0``).

    Keyword Args:
        env_factory: ``seed -> env`` instead of ``make_env(task_id, seed=seed, ...)``.
        env_kwargs: extra ``make_env`` overrides (slope, wind, noise, ...).
        num_envs: batch size passed to ``make_env`` (runs episodes in parallel slots).
        alpha: CVaR level of ``cvar_cost`` / ``cvar_impact`` (0.1: the worst 10%).
        finsler: FinslerTransform keyword arguments (weights) when evaluate adds it.
        energy: EnergyMeter keyword arguments (``dt``, ``forward``) when evaluate adds it.
        success_key, fall_key: the task's per-step flags (see the module docstring).
        max_steps: safety cap of env steps per (seed, mode).

    Returns:
        A TensorDict of batch size ``[S]`` (``S`` seeds) with ``"seed"``, the non-tensor
        ``"task_id"``, and one sub-TensorDict per mode (``"deterministic"``,
        ``"stochastic"``) holding ``success_rate``, ``fall_rate``, ``energy``,
        ``energy_per_metre``, ``cvar_cost``, ``cvar_impact`` (and ``distance``,
        ``finsler_cost``, ``peak_contact_force``, ``length``, ``return`` means), plus
        ``"episodes"`` (``[S, E]``: the per-episode values, ``cost`` included). See
        :mod:`firl_torchrl.evaluation.metrics` for the definitions and
        :func:`firl_torchrl.evaluation.comparison_table` for tables normalised to a baseline.

    Examples:
        >>> from firl_torchrl.evaluation import evaluate
        >>> res = evaluate(None, "DirectionalTerrain", episodes=8, seeds=[0, 1],
        ...                deterministic=True, num_envs=8)
        >>> res["deterministic", "success_rate"].shape
        torch.Size([2])
        >>> res["deterministic", "episodes"].batch_size
        torch.Size([2, 8])
    """
    modes = _modes(deterministic)
    seed_list = [seeds] if isinstance(seeds, int) else [int(s) for s in seeds]
    if not seed_list:
        raise ValueError("seeds must name at least one seed.")
    if env_factory is None:
        from firl_torchrl.envs import make_env

        overrides = dict(env_kwargs or {})
        if num_envs is not None:
            overrides["num_envs"] = num_envs

        def env_factory(seed: int) -> EnvBase:
            return make_env(task_id, seed=seed, **overrides)

    elif env_kwargs or num_envs is not None:
        raise ValueError(
            "env_kwargs / num_envs apply to make_env; with env_factory, build them in."
        )
    per_mode: dict[str, list[TensorDict]] = {m: [] for m in modes}
    for seed in seed_list:
        env = prepare_env(env_factory(seed), finsler=finsler, energy=energy)
        try:
            for mode in modes:
                env.set_seed(seed)
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(seed)
                    with set_exploration_type(MODES[mode]), torch.no_grad():
                        eps = run_episodes(
                            env,
                            policy,
                            episodes,
                            success_key=success_key,
                            fall_key=fall_key,
                            max_steps=max_steps,
                        )
                per_mode[mode].append(eps)
        finally:
            if not env.is_closed:
                env.close()
    out = TensorDict({"seed": torch.tensor(seed_list)}, batch_size=[len(seed_list)])
    for mode, eps_list in per_mode.items():
        out.set(mode, summarize_episodes(torch.stack(eps_list), fall_penalty, alpha))
    out.set_non_tensor("task_id", task_id)
    return out
