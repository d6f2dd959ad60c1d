r"""The training graph, built from a composed recipe (:func:`~firl_torchrl.recipes.config.compose`).

One function per node of the graph, in data-flow order::

    make_env_factory -> make_actor / make_critic -> make_collector
    -> make_loss / make_value_estimator -> make_optimizer -> make_logger

(:func:`make_modules`: the probe env, actor, critic, loss and its estimator;
:func:`make_learner`: the optimiser, target updater, clipping groups, compile and entropy
anneal around the loss)

(the minibatches of an epoch: :func:`~firl_torchrl.recipes.train.epoch_minibatches`; seeds and
checkpoints: :mod:`firl_torchrl.recipes.checkpoint`).

Every method of the recipes is built from the same nodes; only the config differs
(``method.finsler``: the reward shaping transform, ``method.critic``: a name of the critic
registry :data:`CRITICS` (``scalar``, ``quantile``, ``nested``, ``nested_q``, ``premium``; more with
:func:`register_critic`), ``method.loss``: an instantiable loss node, ``method.value``: the
type and hyperparameters of the loss's own value estimator).

The training env of every method carries, after the task's own transforms,

1. the method's :class:`~firl_torchrl.transforms.FinslerTransform` when it shapes the reward
   (``reward = task_reward - reward_coef * F``), followed, with ``task.fall_cost: true``, by
   :class:`~firl_torchrl.transforms.FallCost` (``reward -= reward_coef / dt * fall_penalty * fall``), so the shaping
   penalty of an episode is ``reward_coef / dt`` times the evaluation's episode cost
   ``sum F dt + fall_penalty * fall``;
2. a monitoring :class:`~firl_torchrl.transforms.FinslerTransform` with the task's
   evaluation weights (``"finsler_cost"``; merged with 1. when the weights coincide) and an
   :class:`~firl_torchrl.transforms.EnergyMeter`, so every method reports the same
   episode cost ``sum F dt + fall_penalty * fall`` and its CVaR during training.

With ``task.obs_norm: true`` (the MuJoCo task recipes) the observation is first normalised by
TorchRL's :class:`~torchrl.envs.VecNormV2` (running mean and variance pooled over the batch,
as TorchRL's PPO MuJoCo example, CleanRL and rl-zoo normalise). Its statistics live in one
shared-memory TensorDict (:func:`make_obs_norm`) that every collector worker's env updates and
the learner reads: the checkpoint saves them (``"obs_norm"``), and evaluation runs the policy
behind the frozen statistics (:func:`normalized_policy`, an ``ObservationNorm``).
"""

from __future__ import annotations

import functools
import inspect
import math
import os
import sys
import tempfile
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, EnvBase, ObservationNorm, RewardSum, TransformedEnv, VecNormV2

from firl_torchrl._deprecated import moved
from firl_torchrl.recipes.config import RecipeError

__all__ = [
    "CRITICS",
    "CriticSpec",
    "build_train_env",
    "clip_groups",
    "critic_spec",
    "make_actor",
    "make_collector",
    "make_critic",
    "make_env_factory",
    "make_obs_norm",
    "make_shaping_stats",
    "normalized_policy",
    "obs_norm_transform",
    "train_env_kwargs",
    "make_logger",
    "make_loss",
    "make_optimizer",
    "make_value_estimator",
    "register_critic",
    "truncate_csv_logs",
]

_WEIGHT_KEYS = ("w_energy", "w_drift", "w_friction", "beta", "lam", "grade_gain")
#: the task's geometry in ``task.finsler``, given to every FinslerTransform of the task
#: (``up_key: null``: the drift prices the climb rate on the against-gravity ``e_z``, as the
#: lattice models do, instead of the env's tangent-plane uphill vector)
_GEOMETRY_KEYS = ("up_key",)
_DEFAULT_WEIGHT = {k: 0.0 if k == "grade_gain" else 1.0 for k in _WEIGHT_KEYS}


# ------------------------------------------------------------------------------ envs
#: VecNormV2's decay of the running statistics (``task.obs_norm``): a memory of about 1e5
#: frames, as in TorchRL's PPO MuJoCo example
OBS_NORM_DECAY = 0.99999
#: the smallest standard deviation the normalisation divides by (VecNormV2's default)
OBS_NORM_EPS = 1e-4
#: the normalised entry
OBS_NORM_KEY = "observation"
# VecNormV2 warns, each time a batched env (or a parent view of one) takes it, that batched
# containers are "experimental"; here the statistics are pooled over the batch
# (reduce_batch_dims), which tests/test_obs_norm.py checks
warnings.filterwarnings("ignore", "Support of .*VecNorm.* for containers", UserWarning)


def make_obs_norm(cfg: DictConfig) -> TensorDictBase | None:
    """The shared running statistics of ``task.obs_norm`` (``None`` when it is off): a
    shared-memory TensorDict ``{"loc", "var", "count"}`` (each ``{"observation": ...}``:
    the running mean of ``x`` and of ``x**2``, and the frames counted) that
    :func:`obs_norm_transform` updates in every collector worker and the learner saves.

    Raises:
        RecipeError: ``task.obs_norm`` with ``collector.backend=ray`` (the statistics are shared
            memory of one machine).
    """
    if not bool(cfg.task.get("obs_norm", False)):
        return None
    if cfg.collector.backend == "ray":
        raise RecipeError(
            "task.obs_norm=true keeps its statistics in this machine's shared memory; with "
            "collector.backend=ray set task.obs_norm=false."
        )
    probe = make_env_factory(cfg, 0)()
    try:
        spec = probe.observation_spec[OBS_NORM_KEY]
    finally:
        probe.close()
    dim = spec.shape[len(probe.batch_size) :]
    zeros = torch.zeros(dim, dtype=torch.float32)
    stats = TensorDict(
        {
            "loc": {OBS_NORM_KEY: zeros.clone()},
            "var": {OBS_NORM_KEY: zeros.clone()},
            "count": {OBS_NORM_KEY: torch.zeros((), dtype=torch.int64)},
        },
        [],
    )
    return stats.share_memory_()


def make_shaping_stats(cfg: DictConfig) -> TensorDictBase | None:
    """The shared running state of ``task.cost_rule: auto`` (``None`` for the fixed rule, a
    method that does not shape, or ``collector.backend=ray``, where each worker keeps its
    own): a shared-memory TensorDict of the scalars
    :data:`~firl_torchrl.transforms.finsler.SCALE_KEYS` that the shaping ``FinslerTransform``
    of every collector worker's env updates in place; the learner checkpoints it
    (``"shaping"``) and restores it on resume, as it does the observation statistics."""
    from firl_torchrl.transforms.finsler import SCALE_KEYS

    if cfg.method.finsler is None or cfg.task.get("cost_rule", "fixed") != "auto":
        return None
    if cfg.collector.backend == "ray":
        return None
    return TensorDict({k: torch.zeros(()) for k in SCALE_KEYS}, []).share_memory_()


class _StepVecNorm(VecNormV2):
    """``VecNormV2`` whose statistics learn from the observations of steps only, once they have
    any: a reset normalises its observation without counting it (the very first reset of a
    run, before any statistics exist, is counted: VecNormV2 cannot normalise by empty ones). A
    collector worker resets its envs when it starts, at a time the learner does not control;
    counting those observations would make a resumed run's statistics depend on when its
    worker started."""

    # VecNormV2's own update and normalisation, written per leaf tensor: the same torch ops in
    # the same order (bit-identical: tests/test_obs_norm.py), without a TensorDict operation
    # per arithmetic step, which cost about a fifth of a SlopedHopper-12 collection
    # (docs/bench_train_throughput.md)
    def _stateful_update(self, data: TensorDictBase) -> None:
        if self.frozen:
            return
        data = self._maybe_cast_to_float(data)
        dims = tuple(range(data.ndim))
        n = data.numel() if self.reduce_batch_dims and data.ndim else 1
        for key, x in data.items(True, True):
            loc, var, count = self._loc.get(key), self._var.get(key), self._count.get(key)
            count += n
            if self.reduce_batch_dims and data.ndim:
                x2, mean = x.pow(2).mean(dim=dims), x.mean(dim=dims)
                weight = 1 - self.decay**n if self.decay != 1.0 else n / count
            else:
                x2, mean = x.pow(2), x
                weight = 1 - self.decay if self.decay != 1.0 else 1 / count
            loc.lerp_(end=mean.to(loc.device), weight=weight)
            var.lerp_(end=x2.to(var.device), weight=weight)

    def _stateful_norm(self, data: TensorDictBase) -> TensorDictBase:
        if self.out_keys[: len(self.in_keys)] != self.in_keys:  # (renamed keys: VecNormV2's)
            return super()._stateful_norm(data)
        out = data.empty()
        for key, x in data.items(True, True):
            loc, var = self._loc.get(key).to(x.device), self._var.get(key).to(x.device)
            count = self._count.get(key).to(x.device)
            if self.decay < 1.0:
                bias = (1 - (count * math.log(self.decay)).exp()).to(x.dtype)
            else:
                bias = 1
            var = var - loc.pow(2)
            loc, var = loc / bias, var / bias
            out.set(key, (x - loc) / var.sqrt().clamp_min(self.eps))
        return out

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        if self._count is None or any(int(c) == 0 for c in self._count.values(True, True)):
            return super()._reset(tensordict, tensordict_reset)
        frozen, self.frozen = self.frozen, True
        try:
            return super()._reset(tensordict, tensordict_reset)
        finally:
            self.frozen = frozen


def obs_norm_transform(stats: TensorDictBase) -> VecNormV2:
    """TorchRL's ``VecNormV2`` on ``"observation"`` over the shared ``stats``
    (:func:`make_obs_norm`), pooled over the batch (``reduce_batch_dims``), learning from the
    steps' observations (a reset's is normalised, not counted)."""
    return _StepVecNorm(
        in_keys=[OBS_NORM_KEY],
        decay=OBS_NORM_DECAY,
        eps=OBS_NORM_EPS,
        shared_data=stats,
        reduce_batch_dims=True,
    )


def normalized_policy(actor: nn.Module, stats: TensorDictBase | dict | None) -> nn.Module:
    """``actor`` behind the frozen normalisation of ``stats`` (the training env's, saved in the
    checkpoint as ``"obs_norm"``): ``TensorDictSequential(ObservationNorm, actor)``, so the
    policy reads raw observations as a user's env gives them, and ``env.rollout(n, policy)``
    takes it as it takes the actor. ``stats=None``: ``actor`` itself."""
    if stats is None:
        return actor
    stats = stats if isinstance(stats, TensorDictBase) else TensorDict(stats, [])
    vecnorm = obs_norm_transform(stats.clone())
    norm = vecnorm.to_observation_norm()
    assert isinstance(norm, ObservationNorm)
    return TensorDictSequential(norm, actor)


def build_train_env(
    task_id: str,
    num_envs: int | None,
    env_kwargs: dict[str, Any],
    shaping: dict[str, Any] | None,
    monitor: dict[str, Any],
    seed: int | None = None,
    fall_penalty: float | None = None,
    episode_return: bool = False,
    obs_norm: TensorDictBase | None = None,
    shaping_stats: TensorDictBase | None = None,
) -> EnvBase:
    """The training env: ``make_env(task_id)`` + reward shaping + cost/energy monitoring.

    Args:
        task_id: a task of :func:`firl_torchrl.envs.make_env`.
        num_envs: batch size (``None``: the task's default).
        env_kwargs: further ``make_env`` overrides.
        shaping: ``FinslerTransform`` keyword arguments (with ``reward_coef > 0``) or ``None``.
        monitor: the task's evaluation Finsler weights (written to ``"finsler_cost"``).
        seed: env seed.
        fall_penalty: with ``shaping``, also subtract ``reward_coef / dt * fall_penalty`` at a
            fall (:class:`~firl_torchrl.transforms.FallCost`; ``None``: no fall term).
        episode_return: also write TorchRL's ``RewardSum`` ``"episode_reward"`` (what the
            CPPO trajectory constraint reads).
        obs_norm: shared running statistics (:func:`make_obs_norm`): normalise
            ``"observation"`` first (:func:`obs_norm_transform`); ``None``: raw observations.
        shaping_stats: the shared running state of ``reward_coef="auto"``
            (:func:`make_shaping_stats`); ``None``: the shaping transform's own.
    """
    from firl_torchrl.envs import make_env
    from firl_torchrl.transforms import EnergyMeter, FallCost, FinslerTransform
    from firl_torchrl.transforms.energy import env_dt

    kwargs = dict(env_kwargs)
    if num_envs is not None:
        kwargs["num_envs"] = int(num_envs)
    env = make_env(task_id, seed=seed, **kwargs)
    transforms: list = [] if obs_norm is None else [obs_norm_transform(obs_norm)]
    geometry = {k: monitor[k] for k in _GEOMETRY_KEYS if k in monitor}
    monitor = {k: float(monitor[k]) for k in _WEIGHT_KEYS if k in monitor}
    monitor.update(geometry)
    if shaping is not None:
        shaping = {**dict(shaping), **geometry}
        if shaping_stats is not None:
            shaping["scale_state"] = shaping_stats
        same = all(
            float(shaping.get(k, _DEFAULT_WEIGHT[k])) == monitor.get(k, _DEFAULT_WEIGHT[k])
            for k in _WEIGHT_KEYS
        )
        if same:
            transforms.append(FinslerTransform(**shaping))
        else:
            transforms.append(FinslerTransform(**shaping, out_key="shaping_cost"))
            transforms.append(FinslerTransform(**monitor))
        if fall_penalty is not None:
            coef = float(shaping["reward_coef"]) / env_dt(env) * float(fall_penalty)
            transforms.append(FallCost(coef))
    else:
        transforms.append(FinslerTransform(**monitor))
    # the training window logs the episode cost and impact only (train._episode_stats);
    # evaluation meters everything
    transforms.append(EnergyMeter(finsler=True, quantities=("peak_contact_force",)))
    if episode_return:  # the episode return ("episode_reward") the CPPO constraint reads
        transforms.append(RewardSum())
    return TransformedEnv(
        env, Compose(*transforms), auto_unwrap=True
    )  # the default, said (no warning)


def train_env_kwargs(cfg: DictConfig) -> dict[str, Any]:
    """The ``make_env`` overrides of the training envs: ``task.env_kwargs`` updated with
    ``task.train_env_kwargs`` (training only; evaluation reads ``task.env_kwargs`` alone).

    Examples:
        >>> from firl_torchrl.recipes.config import compose
        >>> train_env_kwargs(compose(["task=DirectionalTerrain-contour"]))  # the task's recipe
        {'start_noise': 1.5}
        >>> train_env_kwargs(compose(["task=DirectionalTerrain", "+task.train_env_kwargs.start=[0,1]"]))
        {'start': [0, 1]}
    """
    kwargs = OmegaConf.to_container(cfg.task.env_kwargs, resolve=True)
    train_only = cfg.task.get("train_env_kwargs")
    if train_only:  # (an empty node, or a config saved before the key existed: none)
        kwargs.update(OmegaConf.to_container(train_only, resolve=True))
    return kwargs


def make_env_factory(
    cfg: DictConfig,
    seed: int | None = None,
    obs_norm: TensorDictBase | None = None,
    shaping_stats: TensorDictBase | None = None,
) -> functools.partial:
    """A picklable factory of the training env of ``cfg`` (one per collector worker):
    ``make_env`` with :func:`train_env_kwargs`, normalising the observation over the shared
    ``obs_norm`` statistics when given (:func:`make_obs_norm`)."""
    shaping = None
    if cfg.method.finsler is not None:
        node = OmegaConf.to_container(cfg.method.finsler, resolve=True)
        node.pop("_target_", None)
        rule = cfg.task.get("cost_rule", "fixed")
        if rule not in ("fixed", "auto"):
            raise RecipeError(
                f"task.cost_rule must be 'fixed' (reward = task_reward - task.cost_coef * F) "
                f"or 'auto' (the shaping held at task.cost_fraction of the task reward's "
                f"running scale), got task.cost_rule={rule!r}."
            )
        if rule == "auto":
            if cfg.task.get("fall_cost"):
                raise RecipeError(
                    "task.cost_rule=auto sets the shaping coefficient as the run goes, and "
                    "task.fall_cost=true prices the fall with a fixed task.cost_coef; set "
                    "task.fall_cost=false or task.cost_rule=fixed."
                )
            node["reward_coef"] = "auto"
            node["shaping_fraction"] = float(cfg.task.cost_fraction)
        elif float(node.get("reward_coef", 0.0)) <= 0:
            raise RecipeError(
                f"method {cfg.method.name!r} shapes the reward with the Finsler cost but "
                f"reward_coef={node.get('reward_coef')}; set task.cost_coef > 0."
            )
        shaping = node
    return functools.partial(
        build_train_env,
        cfg.task.id,
        int(cfg.task.num_envs),
        train_env_kwargs(cfg),
        shaping,
        OmegaConf.to_container(cfg.task.finsler, resolve=True),
        seed,
        float(cfg.task.fall_penalty) if shaping is not None and cfg.task.get("fall_cost") else None,
        bool(cfg.method.get("episode_return", False)),
        obs_norm,
        shaping_stats,
    )


# --------------------------------------------------------------------------- modules
def make_actor(env: EnvBase, hidden: list[int]) -> nn.Module:
    """TanhNormal actor on ``"observation"`` (:func:`~firl_torchrl.modules.make_tanh_normal_actor`)."""
    from firl_torchrl.modules import make_tanh_normal_actor

    obs_dim = env.observation_spec["observation"].shape[-1]
    return make_tanh_normal_actor(env.action_spec, in_features=obs_dim, num_cells=list(hidden))


#: a critic builder: ``(probe env, composed recipe) -> critic``; the env gives the sizes
CriticBuilder = Callable[[EnvBase, DictConfig], TensorDictModule]


@dataclass(frozen=True)
class CriticSpec:
    """An entry of :data:`CRITICS`: the builder and the ``method`` keys it reads.

    ``reads`` are named, with their values, in the error of a builder that rejects them
    (``method.critic=nested, method.num_quantiles=0: ...``).
    """

    build: CriticBuilder
    reads: tuple[str, ...] = ()


#: the critics a method can name in ``method.critic``, by name (:func:`register_critic`)
CRITICS: dict[str, CriticSpec] = {}


def register_critic(
    name: str, *, reads: Sequence[str] = ()
) -> Callable[[CriticBuilder], CriticBuilder]:
    """Decorator: make a critic builder selectable as ``method.critic=<name>``.

    The builder is called as ``build(env, cfg)`` with the probe training env (for the
    observation and action sizes) and the composed recipe; ``reads`` names the ``method``
    keys it uses (quoted in its errors). A name already registered raises.

    Examples:
        >>> from torchrl.modules import MLP, ValueOperator
        >>> @register_critic("linear")
        ... def linear_critic(env, cfg):
        ...     obs = env.observation_spec["observation"].shape[-1]
        ...     return ValueOperator(MLP(in_features=obs, out_features=1, depth=0), ["observation"])
        >>> "linear" in CRITICS
        True
        >>> del CRITICS["linear"]  # (keep the registry as shipped)
    """

    def add(build: CriticBuilder) -> CriticBuilder:
        if name in CRITICS:
            raise ValueError(
                f"a critic named {name!r} is registered already ({CRITICS[name].build!r}); "
                "pick another name."
            )
        CRITICS[name] = CriticSpec(build, tuple(reads))
        return build

    return add


def _obs_dim(env: EnvBase) -> int:
    return env.observation_spec["observation"].shape[-1]


@register_critic("scalar")
def scalar_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """TorchRL ``ValueOperator`` writing ``"state_value"`` (:func:`~firl_torchrl.modules.make_scalar_critic`)."""
    from firl_torchrl.modules import make_scalar_critic

    return make_scalar_critic(in_features=_obs_dim(env), num_cells=list(cfg.hidden))


@register_critic("quantile", reads=("num_quantiles",))
def quantile_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """The return-distribution critic (:func:`~firl_torchrl.modules.make_quantile_critic`)."""
    from firl_torchrl.modules import make_quantile_critic

    return make_quantile_critic(
        int(cfg.method.num_quantiles), in_features=_obs_dim(env), num_cells=list(cfg.hidden)
    )


@register_critic("nested", reads=("num_quantiles",))
def nested_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """The nested-CVaR critic: tail atoms and ``V_alpha``
    (:func:`~firl_torchrl.modules.make_nested_cvar_critic`)."""
    from firl_torchrl.modules import make_nested_cvar_critic

    return make_nested_cvar_critic(
        int(cfg.method.num_quantiles), in_features=_obs_dim(env), num_cells=list(cfg.hidden)
    )


@register_critic("nested_q", reads=("num_quantiles",))
def nested_q_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """The nested-CVaR critic conditioned on the action
    (:class:`~firl_torchrl.modules.NestedCVaRQCritic`)."""
    from firl_torchrl.modules import make_nested_cvar_critic

    return make_nested_cvar_critic(
        int(cfg.method.num_quantiles),
        in_features=_obs_dim(env),
        num_cells=list(cfg.hidden),
        action_dim=env.action_spec.shape[-1],
    )


@register_critic("premium", reads=("event_head",))
def premium_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """The risk-premium learner's critic: a scalar ``V(x)`` and the termination-event head at
    ``(x, a)`` sized from the env's action spec (:func:`~firl_torchrl.modules.make_risk_premium_critic`;
    ``method.event_head``: its ``event_<name>`` keyword arguments without the prefix, e.g.
    ``{net: separate, fourier_features: 64, fourier_scale: 4}``; absent: the shared head)."""
    from firl_torchrl.modules import make_risk_premium_critic

    head = OmegaConf.to_container(cfg.method.get("event_head") or {}, resolve=True)
    return make_risk_premium_critic(
        in_features=_obs_dim(env),
        action_spec=env.action_spec,
        num_cells=list(cfg.hidden),
        seed=int(cfg.get("seed", 0)),
        **{f"event_{k}": v for k, v in head.items()},
    )


# quasimetric_ppo (its own block): the critic V(x) = b - d_IQE(phi(x), g)
@register_critic("quasimetric", reads=("quasimetric",))
def quasimetric_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """The quasimetric critic (:func:`~firl_torchrl.modules.quasimetric.make_quasimetric_critic`;
    ``method.quasimetric``: its ``components`` and ``dim_per_component``)."""
    from firl_torchrl.modules.quasimetric import make_quasimetric_critic

    kwargs = OmegaConf.to_container(cfg.method.quasimetric, resolve=True) or {}
    return make_quasimetric_critic(in_features=_obs_dim(env), num_cells=list(cfg.hidden), **kwargs)


def critic_spec(cfg: DictConfig) -> CriticSpec:
    """The :data:`CRITICS` entry ``method.critic`` names.

    Raises:
        RecipeError: no critic of that name (the message lists the registered ones).
    """
    kind = cfg.method.critic
    spec = CRITICS.get(kind)
    if spec is None:
        names = ", ".join(repr(k) for k in sorted(CRITICS))
        raise RecipeError(
            f"method.critic must be one of {names}, got method.critic={kind!r}; a new one is "
            "added with firl_torchrl.recipes.graph.register_critic."
        )
    return spec


def make_critic(env: EnvBase, cfg: DictConfig) -> TensorDictModule:
    """The critic ``method.critic`` names, built by its :data:`CRITICS` entry."""
    return critic_spec(cfg).build(env, cfg)


# -------------------------------------------------------------------------- collector
def _cause(err: BaseException) -> str:
    """The innermost cause of a (hydra) instantiation error, as one line."""
    from hydra.errors import InstantiationException

    while isinstance(err, InstantiationException) and err.__cause__ is not None:
        err = err.__cause__
    return " ".join(str(err).split()) or type(err).__name__


def make_modules(cfg: DictConfig, seed: int) -> tuple[nn.Module, nn.Module, nn.Module, nn.Module]:
    """The actor, critic, loss module and value estimator of ``cfg`` (seed the global RNGs
    first for reproducible weights: :func:`~firl_torchrl.recipes.train.build_modules`);
    ``seed``: the probe env's.

    The method's config builds them: ``method.critic`` names a builder of the critic
    registry (:data:`CRITICS`), ``method.loss`` is instantiated with the networks it takes
    (:func:`make_loss`) and builds its own value estimator from ``method.value``
    (:func:`make_value_estimator`). A probe env of the task (:func:`make_env_factory`) gives
    the specs.

    Raises:
        RecipeError: a node rejects its config (e.g. ``method.num_quantiles=0`` or a bad
            ``method.loss`` argument), or the task's optional package is missing; the message
            is the node's own, prefixed with the config key, without hydra's instantiation
            traceback.
    """
    from hydra.errors import InstantiationException

    try:
        probe = make_env_factory(cfg, seed)()
    except ImportError as err:  # a task whose optional package is missing (Spot: quadruped)
        raise RecipeError(f"task.id={cfg.task.id}: {_cause(err)}") from None
    where = f"hidden={list(cfg.hidden)}"
    try:
        actor = make_actor(probe, list(cfg.hidden))
        spec = critic_spec(cfg)
        where = ", ".join(
            [f"method.critic={cfg.method.critic}"]
            + [f"method.{key}={cfg.method.get(key)}" for key in spec.reads]
        )
        critic = make_critic(probe, cfg)
        where = "method.loss"
        loss_module = make_loss(cfg, actor, critic)
        where = "method.value"
        advantage = make_value_estimator(cfg, loss_module)
    except RecipeError:
        raise
    except (InstantiationException, ValueError, TypeError) as err:
        raise RecipeError(f"{where}: {_cause(err)}") from err
    finally:
        probe.close()
    return actor, critic, loss_module, advantage


def make_collector(
    cfg: DictConfig,
    policy: nn.Module,
    seed: int,
    total_frames: int = -1,
    obs_norm: TensorDictBase | None = None,
    shaping_stats: TensorDictBase | None = None,
):
    """TorchRL collection of ``collector.frames_per_batch`` frames per iteration (the envs
    normalising their observation over the shared ``obs_norm`` statistics when given, and
    shaping with the shared ``shaping_stats`` of ``task.cost_rule: auto`` when given).

    ``backend="direct"`` and ``num_workers=1``: :class:`~torchrl.collectors.Collector` (the
    batched env steps as one TensorDict in this process); ``backend="process"`` or
    ``num_workers > 1``: :class:`~torchrl.collectors.MultiSyncCollector`;
    ``backend="ray"``: ``Collector(backend="ray", num_collectors=num_workers)`` (TorchRL's
    ``RayCollector``; needs ray, the ``distributed`` extra).

    ``collector.sync=false``: an :class:`~firl_torchrl.recipes.overlap.OverlapCollector` of
    ``num_workers`` processes that share ``task.num_envs`` sims and collect the next batch
    during the update (``backend`` direct or process). The speed keys must be resolved
    (:func:`~firl_torchrl.recipes.speed.resolve_speed`; ``auto`` raises here).
    """
    c = cfg.collector
    if c.sync == "auto" or c.num_workers == "auto":
        raise RecipeError(
            "make_collector needs collector.sync and collector.num_workers resolved; pass "
            "firl_torchrl.recipes.speed.resolve_speed(cfg)."
        )
    fpb = int(c.frames_per_batch)
    num_envs = int(cfg.task.num_envs)
    workers = int(c.num_workers)
    if workers < 1:
        raise RecipeError(f"collector.num_workers must be >= 1, got {workers}.")
    if c.sync:
        return _sync_collector(cfg, policy, seed, total_frames, obs_norm, shaping_stats)
    from firl_torchrl.recipes.overlap import OverlapCollector

    if num_envs % workers or fpb % num_envs:
        raise RecipeError(
            f"collector.sync=false: task.num_envs={num_envs} must be a multiple of "
            f"collector.num_workers={workers}, and collector.frames_per_batch={fpb} of "
            "task.num_envs."
        )
    if c.backend not in ("direct", "process"):
        raise RecipeError(
            f"collector.sync=false runs with backend 'direct' or 'process', got "
            f"{c.backend!r}; set collector.sync=true."
        )
    per = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    per.task.num_envs = num_envs // workers
    env_fns = [make_env_factory(per, seed, obs_norm, shaping_stats)] * workers
    return OverlapCollector(
        env_fns,
        policy,
        fpb,
        envs_per_worker=num_envs // workers,
        device=str(cfg.device),
        torch_threads=int(cfg.torch_threads),
    )


def _sync_collector(
    cfg: DictConfig,
    policy: nn.Module,
    seed: int,
    total_frames: int,
    obs_norm: TensorDictBase | None,
    shaping_stats: TensorDictBase | None = None,
):
    """:func:`make_collector` with ``collector.sync=true``: TorchRL's collector of the
    backend."""
    c = cfg.collector
    fpb = int(c.frames_per_batch)
    num_envs = int(cfg.task.num_envs)
    workers = int(c.num_workers)
    env_fn = make_env_factory(cfg, seed, obs_norm, shaping_stats)
    if fpb % (num_envs * workers):
        raise RecipeError(
            f"collector.frames_per_batch={fpb} must be a multiple of task.num_envs * "
            f"collector.num_workers = {num_envs * workers}."
        )
    common = dict(frames_per_batch=fpb, total_frames=-1, device=cfg.device)
    if c.backend == "ray":  # RayCollector stops at once with total_frames=-1
        common["total_frames"] = int(total_frames) if total_frames > 0 else int(c.total_frames)
    backend = c.backend
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise RecipeError(
                "collector.backend=ray needs ray: pip install 'firl-torchrl[distributed]'."
            ) from None
        options = OmegaConf.to_container(c.backend_options, resolve=True)
        return Collector(
            env_fn,
            policy,
            backend="ray",
            num_collectors=workers,
            sync=True,
            backend_options=options or None,
            **common,
        )
    if backend == "process" or workers > 1:
        return MultiSyncCollector([env_fn] * workers, policy, **common)
    if backend != "direct":
        raise RecipeError(
            f"collector.backend must be 'direct', 'process' or 'ray', got {backend!r}."
        )
    return Collector(env_fn, policy, auto_register_policy_transforms=False, **common)


# ------------------------------------------------------------------------------ loss
def _accepted(target: Any, offered: dict[str, Any]) -> dict[str, Any]:
    """The entries of ``offered`` that ``target``'s signature takes (all with ``**kwargs``)."""
    try:
        params = inspect.signature(target).parameters.values()
    except (TypeError, ValueError):  # no signature to read: offer everything
        return offered
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return offered
    names = {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    return {k: v for k, v in offered.items() if k in names}


def make_loss(
    cfg: DictConfig, actor: nn.Module, critic: TensorDictModule, **networks: nn.Module
) -> nn.Module:
    """Instantiate ``method.loss`` with the networks its ``_target_`` takes.

    Offered: ``actor_network=actor``, ``critic_network=critic`` and ``networks``; each is
    passed when the target's signature names it (every one when it takes ``**kwargs``,
    as TorchRL's config factories do), so a critic-only loss
    (:class:`~firl_torchrl.objectives.QuantileCriticLoss`) gets the critic alone.
    """
    from hydra.utils import get_object

    offered = {"actor_network": actor, "critic_network": critic, **networks}
    return instantiate(cfg.method.loss, **_accepted(get_object(cfg.method.loss._target_), offered))


#: ``method.value``'s ``_target_`` -> the value-estimator type the loss builds (TorchRL's
#: ``value/gae`` node names its factory, not the class)
_VALUE_FACTORIES = {"torchrl.trainers.algorithms.configs.objectives._make_gae": "GAE"}


def make_value_estimator(cfg: DictConfig, loss: nn.Module) -> nn.Module:
    """The loss's own value estimator, ``loss.make_value_estimator(type, **method.value)`` as
    TorchRL builds it, and returned: ``method.value`` gives its type (``_target_``) and
    hyperparameters (``gamma``, ``lmbda``, ``premium_after_event``, ...); the loss gives the
    critic, its keys and its risk level ``alpha`` (``method.loss.alpha``, the one place it is
    set), so ``loss.set_keys`` and the ``alpha`` setter reach the estimator the loop calls.

    Raises:
        RecipeError: ``method.value.alpha`` differs from ``method.loss.alpha``.
    """
    from hydra.utils import get_object
    from torchrl.objectives.utils import ValueEstimators
    from torchrl.objectives.value import GAE

    from firl_torchrl.objectives import CVaRGAE, NestedCVaR, RiskPremiumGAE, RiskValueEstimators

    hp = OmegaConf.to_container(cfg.method.value, resolve=True)
    target = hp.pop("_target_")
    hp.pop("_partial_", None), hp.pop("value_network", None)
    estimator = GAE if target in _VALUE_FACTORIES else get_object(target)
    value_type = {
        GAE: ValueEstimators.GAE,
        CVaRGAE: RiskValueEstimators.CVaRGAE,
        NestedCVaR: RiskValueEstimators.NestedCVaR,
        RiskPremiumGAE: RiskValueEstimators.PremiumGAE,
    }.get(estimator, estimator)
    if "alpha" in hp:  # (the saved config of a run from before 2026-12-25 copies the loss's)
        alpha = hp.pop("alpha")
        if alpha != getattr(loss, "alpha", alpha):
            raise RecipeError(
                f"method.value.alpha={alpha} differs from method.loss.alpha={loss.alpha}: the "
                "value estimator takes the loss's CVaR level; set method.loss.alpha only."
            )
    # (TorchRL's value/gae keys: a YAML list is a nested key; valid_key goes through set_keys)
    group_key, valid_key = (_nested_key(hp.pop(name, None)) for name in ("group_key", "valid_key"))
    if group_key is not None:
        hp["group_key"] = group_key
    loss.make_value_estimator(value_type, **hp)
    if valid_key is not None:  # (TorchRL's value/gae node applies it with set_keys)
        loss.value_estimator.set_keys(valid=valid_key)
    return loss.value_estimator


def _nested_key(key: Any) -> Any:
    """A key from YAML: a list is a nested key (one name: that name)."""
    if isinstance(key, list):
        return key[0] if len(key) == 1 else tuple(key)
    return key


def make_target_updater(cfg: DictConfig, loss: nn.Module):
    """The Polyak update of the loss's target critic, or ``None``.

    A loss built with ``delay_value=True`` (``method.loss.delay_value``) keeps a target copy
    of its critic; the value estimator then bootstraps ``V(x')`` from it and after every
    optimiser step the copy moves by Polyak averaging,
    ``theta_target <- eps * theta_target + (1 - eps) * theta`` with
    ``eps = method.target_polyak`` (default 0.995) per step, or, with
    ``method.target_polyak_steps = k``, ``eps = target_polyak ** (k / steps)`` at ``steps``
    optimiser steps per iteration (``ppo.epochs * frames_per_batch / mini_batch_size``): the
    target then moves as far per iteration at any minibatch count. A loss with its own
    ``make_target_updater`` (:class:`~firl_torchrl.objectives.FiRLLoss`: a plain
    ``V``-only target module, one ``torch._foreach_lerp_`` per step) builds it; the others get
    TorchRL's :class:`~torchrl.objectives.SoftUpdate`. Without ``delay_value`` (every GAE
    method) nothing changes and this returns ``None``.
    """
    if not getattr(loss, "delay_value", False):
        return None
    from torchrl.objectives import SoftUpdate

    eps = float(OmegaConf.select(cfg, "method.target_polyak", default=0.995))
    if not 0.0 < eps < 1.0:
        raise RecipeError(
            f"method.target_polyak must lie in (0, 1) (the Polyak factor of the target critic), "
            f"got {eps!r}; e.g. method.target_polyak=0.995."
        )
    ref = OmegaConf.select(cfg, "method.target_polyak_steps", default=None)
    if ref is not None:
        if isinstance(ref, bool) or not isinstance(ref, int) or ref < 1:
            raise RecipeError(
                f"method.target_polyak_steps={ref!r} must be an int >= 1 (the optimiser steps "
                "per iteration at which method.target_polyak is stated) or null."
            )
        steps = int(cfg.ppo.epochs) * (
            int(cfg.collector.frames_per_batch) // int(cfg.ppo.mini_batch_size)
        )
        eps = eps ** (ref / steps)  # (ref == steps: eps itself, bit for bit)
    if hasattr(loss, "make_target_updater"):
        return loss.make_target_updater(eps)
    return SoftUpdate(loss, eps=eps)


def clip_groups(cfg: DictConfig, loss: nn.Module) -> list[list[torch.Tensor]]:
    """The parameter groups whose gradient norms the update clips at ``optim.max_grad_norm``:
    every trainable parameter of the loss in one group, or with ``method.clip_per_group`` the
    actor's apart from the rest (the critic's: V, an event head).

    Examples:
        >>> from firl_torchrl.recipes.config import compose
        >>> from firl_torchrl.recipes.train import build_modules
        >>> cfg = compose(["method=firl", "task=SlopedHopper-12", "task.firl.clip_per_group=true"])
        >>> _, _, loss, _ = build_modules(cfg, 0)
        >>> len(clip_groups(cfg, loss)), cfg.method.clip_per_group
        (2, True)
        >>> len(clip_groups(compose(["method=firl", "task=SlopedHopper-12"]), loss))
        1
    """
    params = [p for p in loss.parameters() if p.requires_grad]
    if not bool(OmegaConf.select(cfg, "method.clip_per_group", default=False)):
        return [params]
    actor = getattr(loss, "actor_network", None)
    if actor is None or getattr(loss, "functional", False):
        raise RecipeError(
            "method.clip_per_group=true clips the actor's gradient apart, but this loss "
            f"({type(loss).__name__}) has no plain actor_network (functional losses keep copies "
            "of their parameters); set method.clip_per_group=false."
        )
    mine = {id(p) for p in actor.parameters()}
    return [[p for p in params if id(p) in mine], [p for p in params if id(p) not in mine]]


def make_optimizer(cfg: DictConfig, loss: nn.Module) -> torch.optim.Optimizer:
    """Adam over the loss module's trainable parameters.

    ``optim.head_lr_scale`` (default 1) gives the event head of the premium critic
    (``method=firl``) its own parameter group at ``head_lr_scale * lr``; every group records
    its ``lr_scale``, which ``optim.anneal_lr`` keeps. ``optim.fused=true`` takes torch's fused
    Adam kernel (one pass over all parameters per step instead of a Python loop over them);
    its update equals the default one within float32 rounding, not bit for bit
    (tests/test_speed_paths.py).

    Raises:
        RecipeError: ``optim.head_lr_scale`` is not a positive number, or is set for a method
            whose critic has no event head.
    """
    params = [p for p in loss.parameters() if p.requires_grad]
    o = cfg.optim
    fused = bool(OmegaConf.select(cfg, "optim.fused", default=False))
    scale = OmegaConf.select(cfg, "optim.head_lr_scale", default=1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale < math.inf:
        raise RecipeError(
            f"optim.head_lr_scale={scale!r} must be a positive number (the event head's "
            "learning rate as a multiple of optim.lr; 1 for the same rate)."
        )
    groups: list[dict] = [{"params": params, "lr_scale": 1.0}]
    if scale != 1.0:
        head = {id(p) for p in _event_head_params(loss)}
        groups = [
            {"params": [p for p in params if id(p) not in head], "lr_scale": 1.0},
            {"params": [p for p in params if id(p) in head], "lr_scale": float(scale)},
        ]
    for g in groups:
        g["lr"] = float(o.lr) * g["lr_scale"]
    return torch.optim.Adam(
        groups,
        lr=float(o.lr),
        eps=float(o.eps),
        weight_decay=float(o.weight_decay),
        **({"fused": True} if fused else {}),
    )


def linear_anneal(
    start: float, final: float, iteration: int, iterations: int, frac: float = 1.0
) -> float:
    """The linear schedule ``start + (final - start) * min(1, i / (frac * N))``.

    ``start`` at iteration ``i = 0``, ``final`` from ``i = frac * N`` on (``N`` iterations in
    the run, ``0 < frac <= 1``), held there. The entropy bonus's anneal
    (``ppo.entropy_final``, ``ppo.entropy_anneal_frac``); a function of the iteration alone,
    so a resumed run continues it exactly.

    Examples:
        >>> [round(linear_anneal(0.1, 0.0, i, 10, frac=0.5), 3) for i in (0, 1, 5, 9)]
        [0.1, 0.08, 0.0, 0.0]
    """
    return start + (final - start) * min(1.0, iteration / (frac * iterations))


def make_entropy_anneal(cfg: DictConfig, loss_module: nn.Module, iterations: int):
    """``iteration -> coefficient`` of the entropy anneal from the loss's own
    ``entropy_coeff`` to ``ppo.entropy_final`` (checked by
    :func:`~firl_torchrl.recipes.train.check_config`) over ``iterations`` iterations
    (:func:`linear_anneal` with ``ppo.entropy_anneal_frac``), or ``None`` when
    ``ppo.entropy_final`` is null.

    Raises:
        RecipeError: a loss without one scalar ``entropy_coeff`` buffer (a per-head mapping
            cannot be annealed as one).
    """
    final = cfg.ppo.get("entropy_final")
    if final is None:
        return None
    final = float(final)
    coeff = getattr(loss_module, "entropy_coeff", None)
    if not isinstance(coeff, torch.Tensor) or getattr(loss_module, "_entropy_coeff_map", None):
        raise RecipeError(
            f"ppo.entropy_final={final:g}: the loss {type(loss_module).__name__} has no scalar "
            "entropy_coeff to anneal; set ppo.entropy_final=null."
        )
    start, frac = float(coeff), float(cfg.ppo.entropy_anneal_frac)
    return lambda it: linear_anneal(start, final, it, iterations, frac)


@dataclass(frozen=True)
class Learner:
    """What updates the modules on a batch (:func:`make_learner`): the loss and its value
    estimator, one minibatch's loss (compiled or eager), the optimiser, the target critic's
    updater and the keyword arguments its target gives the estimator, the gradient-clipping
    groups and the entropy anneal."""

    loss: nn.Module
    advantage: nn.Module
    loss_fn: Any
    optim: torch.optim.Optimizer
    target_updater: Any
    target_params: dict
    groups: list
    entropy_at: Any


def make_learner(
    cfg: DictConfig, loss_module: nn.Module, advantage: nn.Module, compile: bool, iterations: int
) -> Learner:
    """The :class:`Learner` of a run of ``cfg`` (``iterations`` long) around ``loss_module``
    and its value estimator: :func:`make_entropy_anneal`, :func:`make_optimizer`,
    :func:`make_target_updater`, :func:`clip_groups`, and with ``compile`` the loss and the
    estimator's network part compiled (:mod:`~firl_torchrl.recipes.speed`).

    Raises:
        RecipeError: ``ppo.entropy_final`` set for a loss without a scalar entropy_coeff.
    """
    from firl_torchrl.recipes import speed

    entropy_at = make_entropy_anneal(cfg, loss_module, iterations)
    if compile and cfg.progress:  # the first update compiles for tens of seconds
        print(speed.COMPILE_NOTE.format(method=cfg.method.name), file=sys.stderr, flush=True)
    loss_fn = speed.compile_loss(loss_module) if compile else speed.loss_and_total(loss_module)
    optim = make_optimizer(cfg, loss_module)
    target_updater = make_target_updater(cfg, loss_module)
    groups = clip_groups(cfg, loss_module)
    if compile:  # firl: the estimator's network part too
        advantage = speed.compile_estimator(advantage)
    if target_updater is None:
        target_params = {}
    elif hasattr(loss_module, "target_estimator_kwargs"):  # firl: the plain target module
        target_params = loss_module.target_estimator_kwargs()
    else:
        target_params = {"target_params": loss_module.target_critic_network_params}
    return Learner(
        loss_module, advantage, loss_fn, optim, target_updater, target_params, groups, entropy_at
    )


def _event_head_params(loss: nn.Module) -> list[torch.Tensor]:
    """The trainable parameters of the event head of ``loss``'s premium critic (its functional
    copy in ``critic_network_params["head_net"]`` when the loss is functional)."""
    critic = getattr(loss, "critic_network", None)
    if critic is None or not hasattr(critic, "head_net"):
        raise RecipeError(
            "optim.head_lr_scale sets the event head's learning rate, but this method's critic "
            f"has no event head ({type(critic).__name__}); it applies to method.critic=premium "
            "(method=firl). Drop the override."
        )
    fparams = getattr(loss, "critic_network_params", None)
    if getattr(loss, "functional", False) and fparams is not None:
        return [p for p in fparams["head_net"].values(True, True) if p.requires_grad]
    return [p for p in critic.head_net.parameters() if p.requires_grad]


# ---------------------------------------------------------------------------- logger
def _wandb_offline(requested: bool | None) -> bool:
    """Offline when asked, when ``WANDB_MODE`` says so, or when no credentials exist.

    Only ``offline: true`` is an explicit request: TorchRL's ``WandbLoggerConfig`` defaults
    to ``offline: False``, so ``False`` (like ``None``) means "not asked" and falls through
    to ``WANDB_MODE`` (``online`` forces online) and the credentials (``WANDB_API_KEY`` or
    an ``api.wandb.ai`` entry in ``~/.netrc``).
    """
    if requested:
        return True
    mode = os.environ.get("WANDB_MODE", "").lower()
    if mode in ("offline", "dryrun", "disabled"):
        return True
    if mode == "online" or os.environ.get("WANDB_API_KEY"):
        return False
    netrc = Path.home() / ".netrc"
    return not (netrc.is_file() and "api.wandb.ai" in netrc.read_text(errors="ignore"))


def truncate_csv_logs(log_dir: str | os.PathLike, step: int) -> list[Path]:
    """Drop the rows after ``step`` from every ``<log_dir>/*/scalars/*.csv`` (``step,value``).

    Returns the files that were rewritten (each atomically, like the checkpoints).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp()); (d / "run" / "scalars").mkdir(parents=True)
        >>> f = d / "run" / "scalars" / "loss.csv"; _ = f.write_text("64,1.0\\n128,2.0\\n192,3.0\\n")
        >>> [p.name for p in truncate_csv_logs(d, 128)], f.read_text()
        (['loss.csv'], '64,1.0\\n128,2.0\\n')
    """
    changed = []
    for path in sorted(Path(log_dir).glob("*/scalars/*.csv")):
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
        keep = [ln for ln in lines if ln.strip() and float(ln.split(",", 1)[0]) <= step]
        if len(keep) == len(lines):
            continue
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.writelines(keep)
        os.replace(tmp, path)
        changed.append(path)
    return changed


def make_logger(cfg: DictConfig, run_dir: Path, resume_step: int | None = None):
    """Instantiate the TorchRL logger node ``cfg.logger`` writing under ``run_dir``.

    ``CSVLoggerConfig``: ``<run_dir>/logs/<exp_name>/scalars/*.csv``. ``WandbLoggerConfig``:
    ``save_dir=<run_dir>``, offline when ``logger.offline`` is true, ``WANDB_MODE`` is
    offline, or no credentials are found (no network needed).

    ``resume_step``: the run resumes from a checkpoint taken at this step (frames), so the
    CSV rows written after it (by the stopped run; TorchRL's ``CSVLogger`` appends) are cut
    first: every step then appears once in the logs of the resumed run.
    """
    node = cfg.logger
    target = node.get("_target_", "")
    if target.endswith("CSVLogger"):
        if resume_step is not None:
            truncate_csv_logs(run_dir / "logs", resume_step)
        return instantiate(node, log_dir=str(run_dir / "logs"))
    if "wandb" in target:
        offline = _wandb_offline(node.get("offline"))
        if offline:
            os.environ.setdefault("WANDB_MODE", "offline")
        return instantiate(
            node,
            offline=offline,
            save_dir=str(run_dir),
            project=node.get("project") or "firl-torchrl",
            log_env_packages=False,
        )
    if "Tensorboard" in target:
        return instantiate(node, log_dir=str(run_dir / "tb"))
    return instantiate(node)


# moved out of the graph (one release of the old path, with a DeprecationWarning)
__getattr__ = moved(
    __name__,
    {
        "FallCost": "firl_torchrl.transforms",
        **{
            name: "firl_torchrl.recipes.checkpoint"
            for name in (
                "CHECKPOINT",
                "load_checkpoint",
                "load_resume_checkpoint",
                "rng_state",
                "save_checkpoint",
                "seed_everything",
                "set_rng_state",
            )
        },
    },
)
