r"""Hydra config dataclasses of the recipes, plugged into TorchRL's own config system.

Two layers:

* **component configs**, subclasses of the base classes of
  :mod:`torchrl.trainers.algorithms.configs` (``TransformConfig``, ``LossConfig``,
  ``EnvConfig``) with a ``_target_``, registered in TorchRL's ConfigStore groups next to
  TorchRL's own entries: ``transform/finsler``, ``transform/energy_meter``, ``env/firl_task``,
  ``loss/risk_premium`` (FiRL, :class:`FiRLLossConfig`), ``loss/firl_nested``,
  ``loss/quantile_critic``, ``loss/cvar_ppo``, ``value/premium_gae``, ``value/nested_cvar``,
  ``value/cvar_gae``. A TorchRL user composes them like any TorchRL node
  (``loss=risk_premium``); our method recipes pull them in the same way
  (``- /loss@loss: risk_premium``) beside TorchRL's ``loss/ppo`` (:class:`PPOLossConfig`)
  and ``value/gae`` (:class:`GAEConfig`);
* the **training schema** :class:`TrainConfig` (stored as ``firl_train_schema``), the
  structured root of ``recipes/config.yaml``: it fixes every key and type, so a misspelt
  override fails at composition, before anything is built.

The defaults follow TorchRL's PPO MuJoCo recipe (2048 frames per batch, 10 epochs, minibatch
64, lr 3e-4, gamma 0.99, lambda 0.95, clip 0.2, critic coefficient 0.25, Adam eps 1e-5, grad
norm 0.5); the risk methods use ``K = 32`` quantiles and ``alpha = 0.1``.

Examples:
    >>> from firl_torchrl.recipes.config import compose
    >>> cfg = compose(["method=firl", "task=DirectionalTerrain"])
    >>> cfg.method.name, cfg.method.critic, cfg.method.loss.alpha, cfg.collector.frames_per_batch
    ('firl', 'premium', 0.1, 2048)
"""

from __future__ import annotations

import difflib
import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ValidationError
from torchrl.trainers.algorithms.configs.envs import EnvConfig
from torchrl.trainers.algorithms.configs.objectives import LossConfig
from torchrl.trainers.algorithms.configs.transforms import TransformConfig

from firl_torchrl._deprecated import renamed

__all__ = [
    "CONF_DIR",
    "CVaRGAEConfig",
    "NestedCVaRConfig",
    "CVaRPPOLossConfig",
    "CheckpointSection",
    "CollectorSection",
    "EnergyMeterConfig",
    "FiRLLossConfig",
    "FiRLNestedLossConfig",
    "FinslerTransformConfig",
    "MethodConfig",
    "OptimSection",
    "PPOSection",
    "QuantileCriticLossConfig",
    "RecipeError",
    "RiskPremiumGAEConfig",
    "TaskConfig",
    "TaskEnvConfig",
    "TrainConfig",
    "compose",
    "group_options",
    "register_configs",
]

#: the hydra recipes shipped in the wheel (top-level ``recipes/`` links here)
CONF_DIR = Path(__file__).resolve().parent / "conf"


class RecipeError(ValueError):
    """A recipe or override that cannot be composed (raised before any training).

    ``RecipeError(*messages)``: one message per bad override (``lines``; ``firl`` prints one
    line each, ``str(err)`` joins them with newlines).
    """

    def __init__(self, *messages: str) -> None:
        super().__init__("\n".join(messages))
        self.lines = tuple(messages)


# ------------------------------------------------------------------ component configs
@dataclass
class FinslerTransformConfig(TransformConfig):
    """:class:`~firl_torchrl.transforms.FinslerTransform` (physics-key mode)."""

    w_energy: float = 1.0
    w_drift: float = 1.0
    w_friction: float = 1.0
    beta: float = 1.0
    lam: float = 1.0
    #: the drift's grade gain (``beta + grade_gain [g]_+``, g the motion's grade; 0: off)
    grade_gain: float = 0.0
    reward_coef: float = 0.0
    _target_: str = "firl_torchrl.transforms.FinslerTransform"


@dataclass
class EnergyMeterConfig(TransformConfig):
    """:class:`~firl_torchrl.transforms.EnergyMeter` (per-episode energy, cost, impact)."""

    finsler: bool = True
    dt: float | None = None
    _target_: str = "firl_torchrl.transforms.EnergyMeter"


def make_task_env(task_id: str, **overrides: Any):
    """``firl_torchrl.envs.make_env`` for hydra (drops ``None`` overrides)."""
    from firl_torchrl.envs import make_env

    return make_env(task_id, **{k: v for k, v in overrides.items() if v is not None})


@dataclass
class TaskEnvConfig(EnvConfig):
    """A task of :func:`firl_torchrl.envs.make_env` as a TorchRL env node (``env=firl_task``)."""

    task_id: str = "DirectionalTerrain"
    num_envs: int | None = None
    seed: int | None = None
    _target_: str = "firl_torchrl.recipes.config.make_task_env"


@dataclass
class FiRLNestedLossConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.FiRLNestedLoss` (clipped PPO on the one-step CVaR
    advantage; ``loss/firl_nested``, ``method=firl_nested`` and ``dist_ppo``)."""

    actor_network: Any = None
    critic_network: Any = None
    alpha: float = 0.1
    tail: str = "lower"
    kappa: float = 0.0
    quantile_reduction: str = "sum"
    critic_target: str = "nested"
    delay_value: bool = False
    clip_epsilon: float = 0.2
    entropy_bonus: bool = True
    entropy_coeff: float | None = None
    critic_coeff: float | None = None
    normalize_advantage: bool = False
    _target_: str = "firl_torchrl.objectives.FiRLNestedLoss"


@dataclass
class QuantileCriticLossConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.QuantileCriticLoss` (the critic alone)."""

    critic_network: Any = None
    alpha: float = 0.1
    tail: str = "lower"
    kappa: float = 0.0
    quantile_reduction: str = "sum"
    critic_target: str = "nested"
    _target_: str = "firl_torchrl.objectives.QuantileCriticLoss"


@dataclass
class CVaRPPOLossConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.CVaRPPOLoss` (the CPPO baseline).

    Only the fields common to every PPO loss are fixed here; ``extra`` is forwarded
    as keyword arguments (the CPPO constraint parameters).
    """

    actor_network: Any = None
    critic_network: Any = None
    alpha: float = 0.1
    clip_epsilon: float = 0.2
    entropy_bonus: bool = True
    entropy_coeff: float | None = None
    critic_coeff: float | None = None
    normalize_advantage: bool = False
    threshold: float = 0.0
    lr_lagrange: float = 0.01
    lagrange_init: float = 0.0
    lagrange_max: float | None = None
    eta_update: str = "quantile"
    extra: dict[str, Any] = field(default_factory=dict)
    _target_: str = "firl_torchrl.recipes.config.make_cvar_ppo_loss"


def make_cvar_ppo_loss(*, extra: dict | None = None, **kwargs: Any):
    """Build ``firl_torchrl.objectives.CVaRPPOLoss`` (``extra`` flattened into the kwargs)."""
    from firl_torchrl.objectives import CVaRPPOLoss

    return CVaRPPOLoss(**kwargs, **dict(extra or {}))


@dataclass
class CVaRGAEConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.CVaRGAE` (GAE on the CVaR of a quantile critic). The
    recipes build it as the loss's own estimator (:func:`~firl_torchrl.recipes.graph.make_value_estimator`),
    whose ``alpha`` is the loss's."""

    gamma: float = 0.99
    lmbda: float = 0.95
    value_network: Any = None
    tail: str = "lower"
    target: str = "td0"
    average_gae: bool = False
    differentiable: bool = False
    vectorized: bool = True
    _target_: str = "firl_torchrl.objectives.CVaRGAE"


@dataclass
class NestedCVaRConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.NestedCVaR` (the nested-CVaR actor-critic's estimator;
    ``alpha``: the loss's)."""

    gamma: float = 0.99
    value_network: Any = None
    tail: str = "lower"
    average_gae: bool = False
    _target_: str = "firl_torchrl.objectives.NestedCVaR"


@dataclass
class FiRLLossConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.FiRLLoss` (clipped PPO on GAE of ``r + kappa``,
    the scalar critic and the termination-event head; ``loss/risk_premium``, ``method=firl``)."""

    actor_network: Any = None
    critic_network: Any = None
    alpha: float = 0.1
    premium_coeff: float = 1.0
    event_weight: float = 1.0
    event_replay: int = 0
    event_replay_batch: int = 512
    event_replay_writer: str = "fifo"
    head_epochs: int | None = None
    delay_value: bool = False
    target_head: bool = False
    clip_epsilon: float = 0.2
    entropy_bonus: bool = True
    entropy_coeff: float | None = None
    critic_coeff: float | None = None
    loss_critic_type: str = "l2"
    normalize_advantage: bool = False
    functional: bool = True
    _target_: str = "firl_torchrl.objectives.FiRLLoss"


@dataclass
class RiskPremiumGAEConfig(LossConfig):
    """:class:`~firl_torchrl.objectives.RiskPremiumGAE` (GAE(lambda) on ``r + kappa(x, a)``;
    ``alpha``: the loss's)."""

    gamma: float = 0.99
    lmbda: float = 0.95
    value_network: Any = None
    average_gae: bool = False
    vectorized: bool = True
    premium_params: str = "online"
    premium_after_event: bool = False
    _target_: str = "firl_torchrl.objectives.RiskPremiumGAE"


# ---------------------------------------------------------------- training schema
@dataclass
class EventHeadConfig:
    """The premium critic's termination-event head (``method.critic=premium``): the
    ``event_<name>`` arguments of :func:`~firl_torchrl.modules.make_risk_premium_critic`.

    ``net``: ``shared`` (one MLP for the event logit and both branch means) or ``separate``
    (the classifier of ``p(event | x, a)`` has its own weights); ``num_cells`` /
    ``activation``: the separate classifier's hidden sizes and activation (``null``: the
    critic's); ``fourier_features`` / ``fourier_scale``: random Fourier features of the
    observation for the classifier (0: none); ``logit_init``: the event logit's initial bias,
    the prior ``p = sigmoid(logit_init)`` before any event is seen.
    """

    net: str = "shared"
    logit_init: float = -5.0
    num_cells: Optional[list[int]] = None  # noqa: UP045 (omegaconf reads Optional)
    activation: Optional[str] = None  # noqa: UP045
    fourier_features: int = 0
    fourier_scale: float = 1.0


@dataclass
class MethodConfig:
    """One training method: reward shaping, critic kind, loss and value-estimator nodes.

    ``finsler`` (a :class:`FinslerTransformConfig` or ``None``) shapes the training reward
    (``reward = task_reward - reward_coef * F``); ``critic`` names a builder of the critic
    registry :data:`~firl_torchrl.recipes.graph.CRITICS`: ``"scalar"`` (TorchRL
    ``ValueOperator``), ``"nested"`` (:func:`~firl_torchrl.modules.make_nested_cvar_critic`:
    ``num_quantiles`` tail atoms and ``V_alpha``), ``"nested_q"`` (the same conditioned on
    the action) or ``"quantile"`` (:func:`~firl_torchrl.modules.make_quantile_critic`, a
    return-distribution critic with ``num_quantiles`` atoms), or one added with
    :func:`~firl_torchrl.recipes.graph.register_critic`; ``loss`` / ``value`` are
    instantiable nodes (``_target_``) built with the networks they take passed in. ``episode_return``: the training env also
    writes TorchRL's ``RewardSum`` ``"episode_reward"`` (the CPPO trajectory constraint reads
    it; the other methods do not pay for it). ``target_polyak``: the Polyak factor of the
    target critic that a loss with ``delay_value: true`` keeps
    (:func:`~firl_torchrl.recipes.graph.make_target_updater`); unused otherwise.
    ``target_polyak_steps``: the optimiser steps per iteration at which ``target_polyak`` is
    stated; the factor per step is then ``target_polyak ** (target_polyak_steps / steps)``, so
    the target's half-life in iterations does not depend on the minibatch count (``None``: per
    step, whatever their count). ``clip_per_group``: clip the actor's gradient norm and the
    critic's (every other parameter: V, an event head) apart, each at ``optim.max_grad_norm``,
    so that a large critic gradient cannot shrink the actor's step (``False``: one norm over
    all, TorchRL's PPO examples' clipping).
    """

    name: str = MISSING
    critic: str = "scalar"
    num_quantiles: int = 32
    finsler: Any = None
    episode_return: bool = False
    target_polyak: float = 0.995
    target_polyak_steps: Optional[int] = None  # noqa: UP045 (omegaconf reads Optional)
    clip_per_group: bool = False
    #: ``method.critic=quasimetric``: the IQE critic's ``components``, ``dim_per_component``
    quasimetric: dict[str, Any] = field(default_factory=dict)
    #: ``method.critic=premium``: the event head (:class:`EventHeadConfig`)
    event_head: EventHeadConfig = field(default_factory=lambda: EventHeadConfig())
    loss: Any = MISSING
    value: Any = MISSING


@dataclass
class FirlTaskConfig:
    """The keys of FiRL's recipe that belong to the task (``task.firl``; method/firl.yaml
    reads them). The defaults are the MuJoCo recipe: its pilots (docs/notes/2026-12-25_firl-
    mujoco-recipe.md) kept the entropy change and left clipping per group and the premium gate
    off (on, with the target's half-life in iterations, the pilot succeeded less often); the
    DirectionalTerrain tasks set their own.

    Attributes:
        entropy_coeff: the loss's entropy bonus (``method.loss.entropy_coeff``); 0 as ppo's.
        clip_per_group: the actor's gradient norm clipped apart from the critic's and the
            event head's (``method.clip_per_group``).
        premium_after_event: no premium until the head has seen an event
            (``method.value.premium_after_event``).
    """

    entropy_coeff: float = 0.0
    clip_per_group: bool = False
    premium_after_event: bool = False


@dataclass
class TaskConfig:
    """A task id of :func:`~firl_torchrl.envs.list_tasks` and how it is trained/evaluated.

    ``finsler`` holds the evaluation (and shaping) weights of the Finsler cost,
    ``cost_coef`` the ``reward_coef`` of the methods that shape the reward. ``fall_cost``
    (default off) adds the evaluation's fall term to that shaping
    (:class:`~firl_torchrl.transforms.FallCost`): ``reward = task_reward - cost_coef / dt
    * (F dt + fall_penalty * fall)`` per step. ``env_kwargs`` are ``make_env`` overrides of
    every env of the run (training and evaluation); ``train_env_kwargs`` are applied on top of
    them to the training envs only (the collector's), e.g. a wider start distribution, so that
    evaluation stays on the task.
    """

    id: str = MISSING
    num_envs: int = 64
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    train_env_kwargs: dict[str, Any] = field(default_factory=dict)
    #: the discount per env step of every method on this task (``ppo.gamma`` reads it); it
    #: belongs to the task's time scale (DirectionalTerrain: 0.9975, docs/terrain_exact.md)
    gamma: float = 0.99
    cost_coef: float = 0.02
    #: the shaping coefficient's rule: ``fixed`` (``cost_coef``) or ``auto``
    #: (:func:`~firl_torchrl.transforms.auto_reward_coef`: the shaping held at
    #: ``cost_fraction`` of the task reward's running scale, the same for every shaping
    #: method; ``cost_coef`` then weighs only the scoring objective of the reports)
    cost_rule: str = "fixed"
    cost_fraction: float = 0.2
    finsler: dict[str, Any] = field(
        default_factory=lambda: {
            "w_energy": 1.0,
            "w_drift": 1.0,
            "w_friction": 1.0,
            "beta": 1.0,
            "lam": 1.0,
            "grade_gain": 0.0,
        }
    )
    fall_penalty: float = 10.0
    #: the shaping methods also pay ``cost_coef / dt * fall_penalty`` per fall (FallCost)
    fall_cost: bool = False
    eval_num_envs: int = 50
    #: normalise the observation with TorchRL's VecNormV2 (running statistics shared by the
    #: collector workers, saved in the checkpoint, frozen at evaluation); the MuJoCo tasks' recipes
    obs_norm: bool = False
    #: FiRL's recipe on this task (:class:`FirlTaskConfig`): ``method=firl`` reads its
    #: task-dependent keys from here, so a task sets them without a method override
    firl: FirlTaskConfig = field(default_factory=lambda: FirlTaskConfig())
    #: CPPO's lower bound on CVaR_alpha of the episode (task) return
    cvar_return_threshold: float = 0.0


@dataclass
class CollectorSection:
    """TorchRL collection: ``Collector`` (``num_workers=1``, ``backend="direct"``),
    ``MultiSyncCollector`` (``num_workers > 1``) or ``Collector(backend="ray", ...)``;
    ``sync=false``: overlapped with the update in worker processes
    (:class:`~firl_torchrl.recipes.overlap.OverlapCollector`). ``sync`` and ``num_workers``
    take ``auto`` (:func:`~firl_torchrl.recipes.speed.resolve_speed`)."""

    frames_per_batch: int = 2048
    total_frames: int = 1_000_000
    #: an int >= 1 or ``auto`` (follows the cores)
    num_workers: Any = 1
    #: ``true``: collect, then update (exact on-policy, bit-reproducible); ``false``:
    #: collect the next batch during the update (policy lag one); ``auto``
    sync: Any = "auto"
    backend: str = "direct"
    backend_options: dict[str, Any] = field(default_factory=dict)


@dataclass
class PPOSection:
    """The PPO update (shared by every method)."""

    epochs: int = 10
    mini_batch_size: int = 64
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.0
    #: anneal the loss's entropy bonus linearly from its own coefficient to this one over the
    #: first ``entropy_anneal_frac`` of the iterations, then hold it (None: constant)
    entropy_final: Optional[float] = None  # noqa: UP045 (omegaconf reads Optional)
    entropy_anneal_frac: float = 1.0
    critic_coeff: float = 0.25
    normalize_advantage: bool = True


@dataclass
class OptimSection:
    """Adam on actor + critic."""

    lr: float = 3e-4
    eps: float = 1e-5
    weight_decay: float = 0.0
    max_grad_norm: float = 0.5
    anneal_lr: bool = False
    #: the event head's learning rate as a multiple of ``lr`` (``method=firl``'s premium critic;
    #: its own Adam parameter group)
    head_lr_scale: float = 1.0
    #: torch's fused (single-kernel) Adam step on CPU; not bit-equal to the for-loop step
    #: (same update within float32 rounding), see docs/benchmarks.md; true, false or auto
    fused: Any = "auto"


@dataclass
class CheckpointSection:
    """Atomic checkpoints every ``every`` iterations and at exit."""

    every: int = 10


@dataclass
class TrainConfig:
    """The root of ``recipes/config.yaml`` (see the module docstring)."""

    method: MethodConfig = field(default_factory=MethodConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    collector: CollectorSection = field(default_factory=CollectorSection)
    #: a TorchRL logger node (``logger=csv``: ``CSVLoggerConfig``, ``logger=wandb``:
    #: ``WandbLoggerConfig``, ``logger=tensorboard``), from TorchRL's own ConfigStore group
    logger: Any = MISSING
    ppo: PPOSection = field(default_factory=PPOSection)
    optim: OptimSection = field(default_factory=OptimSection)
    checkpoint: CheckpointSection = field(default_factory=CheckpointSection)
    seed: int = 0
    device: str = "cpu"
    torch_threads: int = 1
    #: ``torch.compile`` the minibatch loss (forward + backward),
    #: :func:`~firl_torchrl.recipes.speed.compile_loss`; true, false or auto
    compile: Any = "auto"
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    run_dir: str | None = None
    runs_root: str = "runs"
    resume: str | None = None
    max_iterations: int | None = None
    eval_episodes: int = 100
    log_every: int = 1
    progress: bool = True
    #: modules imported before the run is built (they register its task): ``firl --import``
    #: and the module that registered a plugin task; ``firl evaluate`` / ``resume=`` read it
    imports: list[str] = field(default_factory=list)


@functools.cache
def register_configs() -> None:
    """Register our component configs in TorchRL's ConfigStore groups (idempotent).

    TorchRL's ``PPOLossConfig`` and ``GAEConfig`` are stored under the names TorchRL's own
    registration uses (``loss/ppo``, ``value/gae``), so the method recipes and a TorchRL
    user's configs see the same nodes. TorchRL's full registration
    (``torchrl.trainers.algorithms.configs._register_configs``) is not called here: its
    ``collector/*`` and ``logger/*`` nodes would shadow the YAML groups of the same name in
    ``recipes/``; calling it yourself alongside this function is fine outside our recipes.
    """
    from hydra.core.config_store import ConfigStore
    from torchrl.trainers.algorithms.configs.objectives import GAEConfig, PPOLossConfig

    cs = ConfigStore.instance()
    cs.store(group="loss", name="ppo", node=PPOLossConfig)
    cs.store(group="value", name="gae", node=GAEConfig)
    cs.store(group="transform", name="finsler", node=FinslerTransformConfig)
    cs.store(group="transform", name="energy_meter", node=EnergyMeterConfig)
    cs.store(group="env", name="firl_task", node=TaskEnvConfig)
    cs.store(group="loss", name="firl_nested", node=FiRLNestedLossConfig)
    # the old name of loss/firl_nested, kept for one release (CHANGELOG.md)
    cs.store(group="loss", name="firl", node=FiRLNestedLossConfig)
    cs.store(group="loss", name="quantile_critic", node=QuantileCriticLossConfig)
    cs.store(group="loss", name="cvar_ppo", node=CVaRPPOLossConfig)
    cs.store(group="value", name="cvar_gae", node=CVaRGAEConfig)
    cs.store(group="value", name="nested_cvar", node=NestedCVaRConfig)
    cs.store(group="loss", name="risk_premium", node=FiRLLossConfig)
    cs.store(group="value", name="premium_gae", node=RiskPremiumGAEConfig)
    cs.store(name="firl_train_schema", node=TrainConfig)


def group_options(group: str) -> list[str]:
    """The recipe names of a config group (``method``, ``task``, ``collector``, ``logger``).

    A file whose name starts with ``_`` (``method/_ppo_base.yaml``, the block the method
    recipes share) is a building block, not a choice: it is not listed.

    Examples:
        >>> "ppo" in group_options("method"), "_ppo_base" in group_options("method")
        (True, False)
    """
    if group == "logger":
        return list(LOGGERS)
    root = CONF_DIR / group
    if not root.is_dir():
        raise RecipeError(f"unknown config group {group!r}; groups: {sorted(_GROUPS)}")
    names = (p.relative_to(root).with_suffix("") for p in root.rglob("*.yaml"))
    return sorted(str(n) for n in names if not any(part.startswith("_") for part in n.parts))


_GROUPS = ("method", "task", "collector", "logger")
#: the logger nodes of TorchRL's ConfigStore group ``logger``
LOGGERS = ("csv", "wandb", "tensorboard")


def _valid_keys(cfg: DictConfig, dotted: str) -> tuple[str, list[str]]:
    parts = dotted.lstrip("+~").split(".")
    node: Any = cfg
    for i, part in enumerate(parts[:-1]):
        if not isinstance(node, DictConfig) or part not in node:
            return ".".join(parts[:i]) or "<root>", list(node.keys()) if isinstance(
                node, DictConfig
            ) else []
        node = node[part]
    return ".".join(parts[:-1]) or "<root>", list(node.keys()) if isinstance(
        node, DictConfig
    ) else []


def _unknown_key_message(
    base: DictConfig, key: str, rest: Sequence[str], config_name: str, hydra_compose: Any
) -> str:
    """One line for an override of a key the composed recipe lacks: the level, a close match,
    the methods that do have a ``method.*`` key (``method.loss.alpha`` on the default ppo),
    and the valid keys there (building-block keys ``_target_``, ``_partial_`` left out)."""
    level, valid = _valid_keys(base, key)
    name = key.split(".")[-1]
    if level in ("task.env_kwargs", "task.train_env_kwargs"):  # make_env overrides: + adds one
        from firl_torchrl.envs import task_info

        task = OmegaConf.select(base, "task.id")
        try:
            known = f"; {task}'s make_env overrides: {task_info(task)['overrides']}"
        except ValueError:
            known = ""
        return (
            f"unknown override {key!r}: {level} holds only the overrides given (now "
            f"{valid}); add one with +{key}=...{known}"
        )
    shown = [k for k in valid if not str(k).startswith("_")]
    close = difflib.get_close_matches(name, shown, n=1)
    hint = f" Did you mean {'.'.join([*key.split('.')[:-1], close[0]])!r}?" if close else ""
    if key.startswith("method.") and not close:
        current = OmegaConf.select(base, "method.name")
        chosen = [o.partition("=")[2] for o in rest if o.partition("=")[0] == "method"]
        others = []
        for m in group_options("method"):
            if m == current:
                continue
            cfg = hydra_compose(
                config_name,
                overrides=[o for o in rest if o.partition("=")[0] != "method"] + [f"method={m}"],
            )
            if OmegaConf.select(cfg, key, default="__missing__") != "__missing__":
                others.append(m)
        if others:
            example = "firl" if "firl" in others else others[0]
            which = f"method={current}" + ("" if chosen else " (the default)")
            hint = (
                f" {which} has no {key}; the methods that have it: {', '.join(others)} "
                f"(e.g. firl train method={example} {key}=...)."
            )
    return f"unknown override {key!r}: no such key under {level}.{hint} valid keys there: {shown}"


#: the nodes under which ``+key=value`` may add a key: free-form dicts that are read as a
#: whole (make_env's overrides, the Ray options, the IQE critic's) and the instantiated nodes,
#: whose target gets the key as an argument (a wrong one is the node's one-line error)
FREE_FORM = (
    "task.env_kwargs",
    "task.train_env_kwargs",
    "task.finsler",
    "collector.backend_options",
    "method.quasimetric",
    "method.finsler",
    "method.loss",
    "method.value",
)


def _check_added_keys(overrides: Sequence[str]) -> None:
    """``+key=value`` outside :data:`FREE_FORM` adds a key that nothing reads (the training
    would silently ignore it): a one-line error instead, one line per such key."""
    bad = []
    for ov in overrides:
        key, sep, _ = ov.partition("=")
        if not sep or not key.startswith("+"):
            continue
        dotted = key.lstrip("+")
        parent = dotted.rpartition(".")[0]
        if any(parent == node or parent.startswith(node + ".") for node in FREE_FORM):
            continue
        schema = OmegaConf.structured(TrainConfig)
        if OmegaConf.select(schema, dotted, default="__absent__") != "__absent__":
            continue  # an existing key: hydra's own error says that + cannot add it
        plain = f" (to set an existing key, drop the +: {dotted}=...)"
        bad.append(
            f"{key}: + adds a key, and nothing reads {dotted!r}{plain}; + adds keys only under "
            f"{', '.join(FREE_FORM)}."
        )
    if bad:
        raise RecipeError(*bad)


def _check_group_choices(overrides: Sequence[str]) -> None:
    bad = []
    for ov in overrides:
        key, sep, value = ov.partition("=")
        if not sep or key not in _GROUPS:
            continue
        options = group_options(key)
        if key == "task" and value not in options and _store_registered_task(value):
            continue
        if value not in options:
            close = difflib.get_close_matches(value, options, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            extra = ""
            if key == "task":
                extra = (
                    " Any other id of firl_torchrl.envs (e.g. SlopedHopper-7.5) works as "
                    "task=SlopedHopper-12 task.id=SlopedHopper-7.5."
                )
            bad.append(f"unknown {key} {value!r}; valid {key}s: {options}.{hint}{extra}")
    if bad:
        raise RecipeError(*bad)


def _store_registered_task(task_id: str) -> bool:
    """``task=<id>`` for a task added with :func:`firl_torchrl.envs.register_task` that has no
    YAML under ``recipes/conf/task``: store ``TaskConfig(id=<id>, **its recipe defaults)`` as
    the ConfigStore node ``task/<id>`` and say so; ``False`` for an id that is not registered.
    """
    from hydra.core.config_store import ConfigStore

    from firl_torchrl.envs import list_tasks, task_info

    if task_id not in list_tasks():
        return False
    node = TaskConfig(id=task_id, **task_info(task_id)["recipe"])
    ConfigStore.instance().store(group="task", name=task_id, node=node)
    return True


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """Compose ``recipes/config.yaml`` with hydra overrides, validating them first.

    Raises:
        RecipeError: an unknown ``method``/``task``/``collector``/``logger`` choice, or an
            override of a key that does not exist (the message lists the valid choices or
            keys at that level), or a task id ``make_env`` does not know.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException

    overrides = list(overrides)
    _check_group_choices(overrides)
    _check_added_keys(overrides)
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        # hydra stops at the first override it cannot apply: take that one out and compose
        # again, until the rest composes, so that every bad override gets its line at once
        good, bad = list(overrides), []
        while True:
            try:
                cfg = hydra_compose(config_name, overrides=good)
                break
            except HydraException as err:
                culprit, line = _culprit(err, good)
                if culprit is None:  # hydra names no override: its own message, last
                    known = [x or f"unknown override {o.partition('=')[0]!r}." for o, x in bad]
                    raise RecipeError(*known, line) from None
                good.remove(culprit)
                bad.append((culprit, line))
        lines = [
            line
            or _unknown_key_message(cfg, ov.partition("=")[0], good, config_name, hydra_compose)
            for ov, line in bad
        ]
    try:
        _check_task(cfg)
    except RecipeError as err:
        lines.extend(err.lines)
    if lines:
        raise RecipeError(*lines)
    return cfg


def _culprit(err: Exception, overrides: Sequence[str]) -> tuple[str | None, str]:
    """The override that hydra's ``err`` names, and its line: a value of the wrong type
    (``ppo.epochs=abc``) says so here; an unknown key gets ``""`` (its line needs the recipe
    composed without it: :func:`_unknown_key_message`). ``(None, message)`` when no override
    is named."""
    msg, cause = str(err), err.__cause__
    if isinstance(cause, ValidationError) and getattr(cause, "full_key", None):
        # a value of the wrong type (ppo.epochs=abc): one line naming key and value
        given = next(
            (o for o in overrides if o.lstrip("+~").partition("=")[0] == cause.full_key), None
        )
        first = str(getattr(cause, "msg", cause)).splitlines()[0]
        return given, f"{given or cause.full_key}: {first}."
    for ov in overrides:
        key = ov.partition("=")[0]
        if f"'{key}'" in msg and not key.startswith("+"):
            return ov, ""
    return None, msg


def _check_task(cfg: DictConfig) -> None:
    from firl_torchrl.envs import task_info

    try:
        info = task_info(cfg.task.id)
    except ValueError as err:
        raise RecipeError(str(err)) from None
    for node in ("env_kwargs", "train_env_kwargs"):
        unknown = sorted(set(cfg.task.get(node) or {}) - set(info["overrides"]))
        if unknown:
            raise RecipeError(
                f"unknown task.{node} {unknown} for task {cfg.task.id!r}; valid: "
                f"{info['overrides']}"
            )


def to_yaml(cfg: DictConfig) -> str:
    """The resolved config as YAML (what a run folder stores)."""
    return OmegaConf.to_yaml(cfg, resolve=True)


__getattr__ = renamed(__name__, {"RiskPremiumLossConfig": f"{__name__}.FiRLLossConfig"})
