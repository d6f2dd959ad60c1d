r"""The risk-premium learner (FiRL, :class:`FiRLLoss`, the recipes' ``method=firl``): nested
CVaR as GAE on ``r~ = r + kappa(x, a)``. (The one-step nested learner, ``method=firl_nested``,
is :class:`~firl_torchrl.objectives.FiRLNestedLoss`, :mod:`firl_torchrl.objectives.nested`.)

**The identity.** For each pair, ``CVaR_alpha[y | x, a] = E[y | x, a] + kappa(x, a)`` with
``kappa <= 0`` and ``y = r + gamma (1 - terminated) V(x')``. So the nested value of a policy
(mean over its own action, CVaR over the transition) is the ordinary value of the same MDP with
the reward ``r~ = r + kappa(x, a)`` (:mod:`firl_torchrl.risk.premium`; policy iteration on
``r~`` reaches value iteration's nested optimum, ``tests/test_risk_premium.py``). Hence:

* :class:`RiskPremiumGAE` (value estimator): reads ``kappa`` from an action-conditioned head at
  every transition, forms ``r~`` and runs TorchRL's GAE(lambda) on it with a scalar ``V``. It
  is called once per epoch (the recipes' loop), so ``kappa`` is refreshed with ``V``. It also
  writes the head's regression target ``y`` (bootstrapped on the target critic when given).
* :class:`FiRLLoss` (LossModule): TorchRL's ``ClipPPOLoss`` on that advantage, its
  critic loss for ``V`` on the lambda-return of ``r~``, and ``loss_premium`` for the head.

**Why lambda does not bias the objective here.** ``r~`` is an ordinary reward of a fixed
(given ``V``) MDP, so every TD(lambda) / GAE(lambda) target of it has the same fixed point, the
value of ``r~``, which is the nested value. (Mixing lambda into the Rockafellar-Uryasev target
of :class:`~firl_torchrl.objectives.NestedCVaR` instead drifts towards the static CVaR of the
return: the risk there sits in the target, here it sits in the reward.)

**What is risk and what is not.** ``kappa`` is a property of ``(x, a)``: the transition's
randomness given the action. The policy's own action noise is averaged by the value, as in
PPO, so exploration is not counted as risk. At ``alpha = 1`` or on deterministic transitions
``kappa = 0`` and this is PPO with GAE on ``r``.

**The kappa estimator** (termination-event premium, :class:`~firl_torchrl.modules.RiskPremiumCritic`):
a classifier ``p(event | x, a)`` (BCE on the event flag, by default the task's fall flag
``("task", "fall")``), ``E[y | x, a, no event]`` and ``E[y | x, a, event]`` by least squares
on the samples of each branch, and ``kappa`` in closed form
(:func:`~firl_torchrl.risk.premium.two_point_kappa`). Its error at a deterministic pair is
``(1/alpha - 1) p_hat (y_other - y_event)``: the classifier's leak, not the jitter of ``y``
(a Rockafellar-Uryasev head multiplies that jitter by ``1/alpha - 1``). **What it misses:**
randomness of ``y`` within a branch (wind gusts, continuous slip, a random successor state
that feeds ``V(x')``, a random step reward): each branch is treated as a point mass at its
mean, so the premium counts only the event's tail (``docs/risk.md``).
"""

from __future__ import annotations

import math
import warnings
from contextlib import nullcontext
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    ProbabilisticTensorDictSequential,
    TensorDictModuleBase,
    dispatch,
)
from tensordict.utils import NestedKey
from torchrl.data import RoundRobinWriter
from torchrl.objectives import ClipPPOLoss

from firl_torchrl import keys as _keys
from firl_torchrl._deprecated import renamed
from firl_torchrl.keys import (
    PREMIUM_EVENT_LOGIT,
    PREMIUM_KAPPA,
    PREMIUM_TARGET,
    PREMIUM_Y_EVENT,
    PREMIUM_Y_OTHER,
)
from firl_torchrl.objectives.losses import FiRLNestedLoss
from firl_torchrl.objectives.ppo import RiskClipPPOLoss
from firl_torchrl.objectives.value import (
    _HEAD_KEYS,
    RiskPremiumGAE,
    RiskValueEstimators,
    _next,
)
from firl_torchrl.risk.cvar import check_alpha

__all__ = [
    "PREMIUM_KAPPA",
    "PREMIUM_TARGET",
    "EVENT_MEMORY_WRITERS",
    "EventReplayHook",
    "ForeachSoftUpdate",
    "HeadEpochsHook",
    "ReservoirWriter",
    "RiskPremiumGAE",
    "FiRLLoss",
    "event_bce",
    "premium_head_loss",
]


def event_bce(logit: torch.Tensor, event: torch.Tensor, event_weight: float = 1.0) -> torch.Tensor:
    r"""Prior-corrected, event-weighted binary cross-entropy of an event logit, ``[...]``:

    .. math::

        w\, e \,\mathrm{softplus}(-(\ell + \log w)) + (1 - e)\, \mathrm{softplus}(\ell + \log w),

    minimised (in expectation over ``e ~ Bernoulli(p)``) at ``l = logit p`` for every
    ``w >= 1``: the weight speeds up learning from rare events and the shift ``log w`` keeps
    ``sigmoid(l)`` calibrated (the prior correction of case-control sampling; King & Zeng
    2001). ``w = 1`` is TorchRL's / PyTorch's plain BCE with logits.
    """
    e = event.to(logit.dtype)
    w = float(event_weight)
    if w == 1.0:
        return torch.nn.functional.binary_cross_entropy_with_logits(logit, e, reduction="none")
    z = logit + math.log(w)
    return w * e * torch.nn.functional.softplus(-z) + (1.0 - e) * torch.nn.functional.softplus(z)


def premium_head_loss(
    logit: torch.Tensor,
    y_other: torch.Tensor,
    y_event: torch.Tensor,
    y: torch.Tensor,
    event: torch.Tensor,
    event_weight: float = 1.0,
) -> torch.Tensor:
    r"""Per-sample loss of the event head, ``[..., 1]``:

    .. math::

        w\, e \,\mathrm{softplus}(-(\ell + \log w))
        + (1 - e)\, \mathrm{softplus}(\ell + \log w)
        + \tfrac12 (1 - e)\,(\hat y_\mathrm{other} - y)^2
        + \tfrac12\, e\, (\hat y_\mathrm{event} - y)^2 ,

    ``e`` the event flag, ``y`` the (detached) one-step target: the classifier of ``p(e | x,
    a)`` and the least-squares conditional means of each branch. ``w = event_weight >= 1``
    weights the rare events' cross-entropy by ``w`` with the prior corrected: the weighted
    loss is minimised at ``sigmoid(l + log w) = w p / (w p + 1 - p)``, i.e. at
    ``l = logit p``, so ``sigmoid(l)`` stays a calibrated probability (King & Zeng 2001's
    prior correction of case-control sampling). ``w = 1`` is plain BCE.
    """
    e = event.to(logit.dtype)
    y = y.detach()
    bce = event_bce(logit, e, event_weight)
    return bce + 0.5 * (1.0 - e) * (y_other - y).pow(2) + 0.5 * e * (y_event - y).pow(2)


class FiRLLoss(RiskClipPPOLoss):
    r"""FiRL's risk-premium learner: clipped PPO on GAE of ``r~ = r + kappa``, the scalar
    critic on its lambda-return, and the event head (module docstring).

    * ``loss_objective``, ``loss_entropy``: TorchRL's :class:`~torchrl.objectives.ClipPPOLoss`
      (this class subclasses it) on the :class:`RiskPremiumGAE` advantage;
    * ``loss_critic``: ClipPPOLoss's critic loss of ``V(x)`` onto ``value_target``;
    * ``loss_premium``: ``premium_coeff`` times :func:`premium_head_loss` of the head at
      ``(x_t, a_t)`` against the estimator's ``premium_target`` and the event flag.

    At ``alpha = 1`` the premium is 0 and this is PPO (the head is still trained; it is then
    only a diagnostic).

    Args:
        actor_network: a probabilistic actor.
        critic_network: a :class:`~firl_torchrl.modules.RiskPremiumCritic`.

    Keyword Args:
        alpha: CVaR level in ``(0, 1]``. Defaults to ``0.1``.
        premium_coeff: weight of ``loss_premium``. Defaults to ``1.0``.
        event_weight: weight ``w >= 1`` of the event samples in the head's cross-entropy,
            prior-corrected so that ``p_hat`` stays calibrated (:func:`premium_head_loss`).
            Defaults to ``1.0``.
        event_replay: capacity (transitions) of the **event memory**, 0 for none. The
            classifier's target ``p(event | x, a)`` is a property of the dynamics, not of the
            policy, so past batches stay valid data for it: with a memory, :meth:`batch_hooks`
            stores each new batch's ``(x, a, event)`` (a TorchRL ``ReplayBuffer`` on a
            ``LazyTensorStorage``, oldest out first) and ``loss_event_replay`` adds the
            cross-entropy of ``event_replay_batch`` pairs sampled from it at every minibatch.
            The branch means ``y_*`` depend on ``V`` and learn from the current batch only.
            The memory is part of ``state_dict`` (a resumed run continues with it).
        event_replay_batch: pairs drawn from the memory per minibatch. Defaults to ``512``.
        event_replay_writer: which pairs the memory keeps once full: ``"fifo"`` the newest
            (TorchRL's ``RoundRobinWriter``; the memory then spans its last ``event_replay``
            frames), ``"reservoir"`` a uniform sample of every pair seen
            (:class:`ReservoirWriter`). Defaults to ``"fifo"``.
        head_epochs: train the event head in the first ``head_epochs`` PPO epochs of each
            batch only, ``None`` (default) for every epoch. In the later epochs the loss
            skips the head (``loss_premium`` and ``loss_event_replay`` are not computed, so
            the head's parameters get no gradient and Adam leaves them as they are) while the
            actor and ``V`` train as before; the estimator still reads ``kappa`` from the head
            each epoch. The switch is :attr:`train_head`, set per epoch by a
            :class:`HeadEpochsHook` from :meth:`batch_hooks`. It cuts the head's share of the
            update (its forward, backward and Adam step) to ``head_epochs / epochs``.
        delay_value: keep a target critic for the head's bootstrap ``V'(x')``:
            :attr:`target_critic_network`, a frozen copy of ``V`` (a plain module, outside
            the functional parameters, so the loss may run ``functional=False``), moved by the
            :class:`ForeachSoftUpdate` of :meth:`make_target_updater` after each optimiser
            step. The estimator reads it as ``target_network=``.
        target_head: the target critic holds the event head as well (what the estimator's
            ``premium_params="target"`` reads kappa from). Defaults to ``False``: only ``V'``,
            which is all the default estimator reads.
        loss_critic_type: ClipPPOLoss's (default ``"l2"``: least squares).
        clip_epsilon, entropy_bonus, entropy_coeff, critic_coeff, normalize_advantage,
        separate_losses, reduction, device, ...: as in ClipPPOLoss.

    Outputs: ``loss_objective``, ``loss_critic``, ``loss_entropy``, ``loss_premium`` (and
    ``loss_event_replay`` with an event memory; neither, nor ``event_prob``, while
    :attr:`train_head` is off);
    diagnostics ``clip_fraction``, ``kl_approx``, ``entropy``, ``ESS``, ``max_ratio``,
    ``mean_ratio``, ``explained_variance``, ``kappa`` (batch mean), ``event_prob`` (mean
    ``p_hat``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_categorical_actor, make_risk_premium_critic
        >>> from firl_torchrl.objectives import FiRLLoss
        >>> actor = make_categorical_actor(2, in_features=3)
        >>> critic = make_risk_premium_critic(in_features=3, num_actions=2)
        >>> loss = FiRLLoss(actor, critic, alpha=0.1)
        >>> loss.make_value_estimator(gamma=0.99, lmbda=0.95)  # RiskPremiumGAE
        >>> B, T = 4, 5
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(B, T, 3),
        ...         "next": {
        ...             "observation": torch.randn(B, T, 3),
        ...             "reward": torch.randn(B, T, 1),
        ...             "done": torch.zeros(B, T, 1, dtype=torch.bool),
        ...             "terminated": torch.zeros(B, T, 1, dtype=torch.bool),
        ...             "task": {"fall": torch.zeros(B, T, 1, dtype=torch.bool)},
        ...         },
        ...     },
        ...     [B, T],
        ... )
        >>> with torch.no_grad():
        ...     td = actor(td)
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_premium']
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """ClipPPOLoss's keys plus the premium keys (see :class:`RiskPremiumGAE`).

        Attributes:
            event: the event flag under ``"next"``. Defaults to ``("task", "fall")``.
            kappa, premium_target: written by the estimator, read here.
            event_logit, y_other, y_event: the head's outputs, read here and by the estimator;
                they start at the critic's head keys, and ``set_keys`` points the critic's head
                (and the target's) at the new ones.
        """

        event: NestedKey = _keys.TASK_FALL
        kappa: NestedKey = PREMIUM_KAPPA
        premium_target: NestedKey = PREMIUM_TARGET
        event_logit: NestedKey = PREMIUM_EVENT_LOGIT
        y_other: NestedKey = PREMIUM_Y_OTHER
        y_event: NestedKey = PREMIUM_Y_EVENT

    default_keys = _AcceptedKeys
    default_value_estimator = RiskValueEstimators.PremiumGAE
    SUPPORTED_VALUE_ESTIMATORS = (RiskValueEstimators.PremiumGAE,)

    def __new__(cls, actor_network=None, critic_network=None, *args, **kwargs):
        # FiRLLoss was the one-step nested learner's name until 2026-12-25: for one release,
        # that usage (a critic without the event head) builds a FiRLNestedLoss, with a warning
        if cls is FiRLLoss and critic_network is not None and not hasattr(critic_network, "head"):
            warnings.warn(
                "FiRLLoss is the risk-premium learner of method=firl (it was RiskPremiumLoss) and "
                "takes a RiskPremiumCritic; the one-step nested learner (method=firl_nested) is "
                "now FiRLNestedLoss. FiRLLoss with this critic "
                f"({type(critic_network).__name__}) builds a FiRLNestedLoss for this release "
                "only: use FiRLNestedLoss.",
                DeprecationWarning,
                stacklevel=2,
            )
            return FiRLNestedLoss(actor_network, critic_network, *args, **kwargs)
        return super().__new__(cls, actor_network, critic_network, *args, **kwargs)

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModuleBase,
        *,
        alpha: float = 0.1,
        premium_coeff: float = 1.0,
        event_weight: float = 1.0,
        event_replay: int = 0,
        event_replay_batch: int = 512,
        event_replay_writer: str = "fifo",
        head_epochs: int | None = None,
        delay_value: bool = False,
        target_head: bool = False,
        loss_critic_type: str = "l2",
        **kwargs,
    ):
        if critic_network is None or not hasattr(critic_network, "head"):
            raise TypeError(
                "FiRLLoss needs a RiskPremiumCritic as critic_network (V(x) and the "
                "event head at (x, a)); build it with "
                f"firl_torchrl.modules.make_risk_premium_critic, got {type(critic_network).__name__}."
            )
        coeff = float(premium_coeff)
        if not (coeff >= 0.0) or coeff != coeff:
            raise ValueError(
                f"premium_coeff must be a non-negative number, got premium_coeff={premium_coeff!r}."
            )
        self._alpha = check_alpha(alpha)
        if target_head and not delay_value:
            raise ValueError(
                "target_head=True keeps the event head in the target critic, which needs "
                "delay_value=True; set delay_value=True or drop target_head."
            )
        super().__init__(actor_network, critic_network, loss_critic_type=loss_critic_type, **kwargs)
        self.premium_coeff = coeff
        w = float(event_weight)
        if not (w >= 1.0) or w == float("inf"):
            raise ValueError(
                f"event_weight must be a finite number >= 1 (the weight of the rare event's "
                f"cross-entropy; 1 is plain BCE), got event_weight={event_weight!r}."
            )
        self.event_weight = w
        for name, v in (("event_replay", event_replay), ("event_replay_batch", event_replay_batch)):
            if (
                isinstance(v, bool)
                or not isinstance(v, int)
                or v < (0 if name == "event_replay" else 1)
            ):
                raise ValueError(
                    f"{name} must be an int >= {0 if name == 'event_replay' else 1}, got "
                    f"{name}={v!r} (event_replay: the memory's capacity in transitions, 0 = off)."
                )
        if event_replay_writer not in EVENT_MEMORY_WRITERS:
            raise ValueError(
                f"event_replay_writer must be one of {EVENT_MEMORY_WRITERS}, got "
                f"event_replay_writer={event_replay_writer!r} ('fifo': the newest pairs, "
                "'reservoir': a uniform sample of every pair seen)."
            )
        if head_epochs is not None and (
            isinstance(head_epochs, bool) or not isinstance(head_epochs, int) or head_epochs < 1
        ):
            raise ValueError(
                f"head_epochs must be None (train the event head in every PPO epoch) or an "
                f"int >= 1 (in the first head_epochs epochs of each batch), got "
                f"head_epochs={head_epochs!r}."
            )
        self.head_epochs = head_epochs
        #: whether this minibatch trains the event head (:class:`HeadEpochsHook` sets it)
        self.train_head = True
        self.event_replay, self.event_replay_batch = event_replay, event_replay_batch
        self.event_replay_writer = event_replay_writer
        self._event_memory = (
            _EventMemory(event_replay, event_replay_batch, event_replay_writer)
            if event_replay
            else None
        )
        self.delay_value, self.target_head = bool(delay_value), bool(target_head)
        #: the target critic (``delay_value``): a frozen copy of ``V`` (and of the head with
        #: ``target_head``), moved by :meth:`make_target_updater`'s updater
        self.target_critic_network = (
            critic_network.target_copy(head=self.target_head) if delay_value else None
        )
        self.register_load_state_dict_pre_hook(_rename_old_premium_keys)
        # the head's outputs are read where the critic writes them
        self.set_keys(**dict(zip(_HEAD_KEYS, critic_network.head_keys)))

    def make_target_updater(self, eps: float) -> ForeachSoftUpdate:
        """The Polyak update of :attr:`target_critic_network` after each optimiser step,
        ``theta' <- eps * theta' + (1 - eps) * theta`` (TorchRL's ``SoftUpdate(eps=...)``
        rule), as one ``torch._foreach_lerp_`` over the target's tensors.

        Raises:
            RuntimeError: the loss has no target critic (``delay_value=False``).
        """
        if self.target_critic_network is None:
            raise RuntimeError(
                "make_target_updater: this FiRLLoss has no target critic; build it "
                "with delay_value=True."
            )
        target = self.target_critic_network
        names = [n for n, _ in target.named_parameters()]
        if self.functional:
            online = [self.critic_network_params.get(tuple(n.split("."))) for n in names]
        else:
            online = dict(self.critic_network.named_parameters())
            online = [online[n] for n in names]
        return ForeachSoftUpdate(online, list(target.parameters()), eps=eps)

    def target_estimator_kwargs(self) -> dict:
        """What the value estimator takes for the target critic: ``{"target_network": ...}``
        with one, else ``{}``."""
        net = self.target_critic_network
        return {} if net is None else {"target_network": net}

    @property
    def alpha(self) -> float:
        """CVaR level in ``(0, 1]``; setting it also sets the value estimator's."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        self._alpha = check_alpha(value)
        if isinstance(getattr(self, "_value_estimator", None), RiskPremiumGAE):
            self._value_estimator.alpha = self._alpha

    def _critic_out_keys(self) -> list[str]:
        keys = ["loss_critic", "explained_variance", "loss_premium", "kappa", "event_prob"]
        return keys + (["loss_event_replay"] if self.event_memory is not None else [])

    _VE_KEYS = (
        "advantage",
        "value_target",
        "value",
        "reward",
        "done",
        "terminated",
        "event",
        "kappa",
        "premium_target",
        "event_logit",
        "y_other",
        "y_event",
    )

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # a new head key: the critic's head (and the target's) writes where the loss reads
        if any(name in kwargs for name in _HEAD_KEYS):
            k = self.tensor_keys
            for net in (self.critic_network, getattr(self, "target_critic_network", None)):
                if net is not None:
                    net.set_head_keys(k.event_logit, k.y_other, k.y_event)
        super()._forward_value_estimator_keys(**kwargs)

    def _set_in_keys(self):
        super()._set_in_keys()
        extra = [_next(self.tensor_keys.event)]
        self._in_keys = list(dict.fromkeys([*self._in_keys, *extra]))

    def _estimator_hyperparams(self, hyperparams: dict) -> dict:
        """:class:`RiskPremiumGAE` with the loss's ``alpha`` (``gamma``, ``lmbda`` from the
        call or TorchRL's defaults 0.99 / 0.95)."""
        hyperparams.setdefault("alpha", self._alpha)
        return hyperparams

    def batch_hooks(self) -> tuple:
        """The per-batch steps for a training loop: a :class:`HeadEpochsHook` when the head
        trains in some epochs only (``head_epochs``), an :class:`EventReplayHook` when the
        loss keeps an event memory (``event_replay > 0``)."""
        hooks = () if self.head_epochs is None else (HeadEpochsHook(self),)
        return hooks + ((EventReplayHook(self),) if self.event_memory is not None else ())

    def _memory_keys(self) -> list:
        return list(self.critic_network.head.in_keys)

    @torch.no_grad()
    def remember_events(self, tensordict: TensorDictBase) -> int:
        """Add the ``(x, a, event)`` pairs of a ``[*B]`` batch to the event memory; returns
        its size. (The event flag is stored at the root as ``"event"``.)"""
        if self.event_memory is None:
            raise RuntimeError(
                "remember_events needs an event memory: build the loss with event_replay > 0."
            )
        k = self.tensor_keys
        event = tensordict.get(_next(k.event), None)
        if event is None:
            raise KeyError(
                f"remember_events needs the event flag {_next(k.event)!r} in the batch "
                "(set_keys(event='terminated') for an env without a fall flag)."
            )
        # (the storage copies what it is given)
        flat = tensordict.select(*self._memory_keys()).reshape(-1)
        flat.set("event", event.reshape(flat.batch_size + event.shape[tensordict.batch_dims :]))
        self.event_memory.extend(flat.to("cpu"))
        return len(self.event_memory)

    def loss_event_replay(self) -> torch.Tensor:
        """``premium_coeff`` times the mean :func:`event_bce` of ``event_replay_batch`` pairs
        drawn from the event memory (0 while it is empty)."""
        if self.event_memory is None or len(self.event_memory) == 0:
            return torch.zeros(())
        sample = self.event_memory.sample()
        with self._critic_params():
            out = self.critic_network.head(sample.select(*self._memory_keys()))
        logit = out.get(self.tensor_keys.event_logit)
        loss = event_bce(logit, sample.get("event").view_as(logit), self.event_weight)
        return self.premium_coeff * loss.mean()

    def _critic_params(self):
        """The context in which ``critic_network`` runs with the loss's (functional) parameters."""
        if not self.functional:
            return nullcontext()
        return self.critic_network_params.to_module(
            self.critic_network, preserve_module_state=False
        )

    @property
    def event_memory(self):
        """The event memory (a TorchRL ``ReplayBuffer``), or ``None`` without one."""
        return None if self._event_memory is None else self._event_memory.buffer

    def loss_premium(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``premium_coeff`` times :func:`premium_head_loss` ``[..., 1]``, and the mean
        ``p_hat`` (detached)."""
        k = self.tensor_keys
        y = tensordict.get(k.premium_target, None)
        event = tensordict.get(_next(k.event), None)
        if y is None or event is None:
            raise KeyError(
                f"loss_premium needs {k.premium_target!r} (written by RiskPremiumGAE: run "
                f"loss.value_estimator on the [B, T] batch before splitting it) and the event "
                f"flag {_next(k.event)!r} (set_keys(event='terminated') for an env without a "
                "fall flag)."
            )
        td = tensordict.select(*self.critic_network.head.in_keys, strict=False)
        if self.separate_losses:
            td = td.detach()
        with self._critic_params():
            out = self.critic_network.head(td)
        logit, y_other, y_event = (out.get(key) for key in (k.event_logit, k.y_other, k.y_event))
        loss = premium_head_loss(logit, y_other, y_event, y, event, self.event_weight)
        return self.premium_coeff * loss, torch.sigmoid(logit.detach()).mean()

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.clone(False)
        k = self.tensor_keys
        if tensordict.get(k.advantage, None) is None:
            self.value_estimator(
                tensordict,
                params=self.critic_network_params.detach() if self.functional else None,
                **self.target_estimator_kwargs(),
            )
        td_out = super().forward(tensordict)
        if self.train_head:
            loss, p_mean = self.loss_premium(tensordict)
            td_out.set("loss_premium", self._reduce_loss(loss, tensordict).squeeze(-1))
            td_out.set("event_prob", p_mean)
            if self.event_memory is not None:
                td_out.set("loss_event_replay", self.loss_event_replay())
        kappa = tensordict.get(k.kappa, None)
        td_out.set("kappa", kappa.detach().mean() if kappa is not None else torch.zeros(()))
        return td_out


class ForeachSoftUpdate:
    r"""Polyak averaging of a target network, TorchRL's ``SoftUpdate`` rule as one call:
    ``step()`` runs ``torch._foreach_lerp_(targets, sources, 1 - eps)``, i.e.
    ``theta' <- eps * theta' + (1 - eps) * theta`` for every pair, the same float operation
    as ``SoftUpdate`` (``lerp_`` with weight ``1 - eps``) without its Python loop over a
    TensorDict. Built by :meth:`FiRLLoss.make_target_updater`.

    Args:
        sources, targets: the online and the target tensors, pairwise (same shapes).
        eps: the Polyak factor in ``(0, 1)``, per call of :meth:`step`.

    Examples:
        >>> import torch
        >>> src, tgt = [torch.ones(2)], [torch.zeros(2)]
        >>> ForeachSoftUpdate(src, tgt, eps=0.75).step()
        >>> tgt[0]
        tensor([0.2500, 0.2500])
    """

    def __init__(self, sources: list, targets: list, eps: float) -> None:
        if len(sources) != len(targets) or any(
            s.shape != t.shape for s, t in zip(sources, targets)
        ):
            raise ValueError("ForeachSoftUpdate: sources and targets must pair up by shape.")
        if not 0.0 < float(eps) < 1.0:
            raise ValueError(f"eps must lie in (0, 1) (the Polyak factor), got eps={eps!r}.")
        self.eps = float(eps)
        self._weight = 1 - self.eps  # (as SoftUpdate: lerp_ by 1 - eps)
        self._sources, self._targets = list(sources), list(targets)

    @torch.no_grad()
    def step(self) -> None:
        """One Polyak step of every target tensor towards its source."""
        torch._foreach_lerp_(self._targets, self._sources, self._weight)

    @torch.no_grad()
    def init_(self) -> None:
        """Copy the sources into the targets."""
        torch._foreach_copy_(self._targets, self._sources)

    def state_dict(self) -> dict:
        """Nothing beyond the target tensors, which the loss's ``state_dict`` holds."""
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        return None

    def __repr__(self) -> str:
        return f"ForeachSoftUpdate(eps={self.eps}, tensors={len(self._targets)})"


def _rename_old_premium_keys(loss, state_dict, prefix, *args) -> None:
    """``load_state_dict`` pre-hook of :class:`FiRLLoss` (called with the loss itself):
    reads the state of a loss saved before the plain target critic (checkpoints of runs before
    2026-12-25, whose loss was functional with TorchRL's ``target_critic_network_params``):
    ``*_network_params.`` keys go to ``*_network.`` when the loss is not functional (and back
    when it is), the target's to ``target_critic_network.``; the old target head's tensors are
    dropped when the target keeps ``V`` only."""
    old_target = prefix + "target_critic_network_params."
    renames = {old_target: prefix + "target_critic_network."}
    for name in ("actor_network", "critic_network"):
        functional, plain = prefix + name + "_params.", prefix + name + "."
        src, dst = (plain, functional) if loss.functional else (functional, plain)
        renames[src] = dst
    for key in list(state_dict):
        for src, dst in renames.items():
            if key.startswith(src):
                value = state_dict.pop(key)
                if src == old_target and not loss.target_head:
                    rest = key[len(src) :]
                    if not rest.startswith("value_net."):
                        break  # the old target head: nothing reads it now
                state_dict[dst + key[len(src) :]] = value
                break


class ReservoirWriter(RoundRobinWriter):
    r"""A replay-buffer writer that keeps a **uniform sample of everything ever written**
    (reservoir sampling, Vitter 1985, Algorithm R), where TorchRL's ``RoundRobinWriter`` keeps
    the newest items.

    The ``n``-th item written (counting from 0) goes to slot ``n`` while the storage has room;
    after that it replaces a uniformly drawn slot with probability ``capacity / (n + 1)`` and is
    dropped otherwise. After ``N >= capacity`` writes every item ever written is in the storage
    with probability ``capacity / N``, whatever the order. ``extend`` draws a batch at once and,
    where two items of one batch draw the same slot, the later one stays, so a batch is written
    as if its items came one by one. The draws use the writer's own ``torch.Generator``
    (``seed``); its state and the count of items seen travel in ``state_dict``.

    For data whose target does not depend on the policy that collected it, such as the event
    head's ``p(event | x, a)``: a round-robin memory forgets a hazard the policy has learnt to
    avoid, a reservoir keeps it in proportion to how often it was ever visited.

    Args:
        seed: seed of the writer's generator. Defaults to ``0``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> from firl_torchrl.objectives import ReservoirWriter
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(100), writer=ReservoirWriter(seed=0))
        >>> for i in range(10):
        ...     _ = rb.extend(TensorDict({"t": torch.arange(100 * i, 100 * (i + 1))}, [100]))
        >>> len(rb), rb.writer.seen
        (100, 1000)
        >>> bool((rb[:]["t"] >= 900).sum() < 40)  # about 10 of the newest 100, not all of them
        True
    """

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self.seed = int(seed)
        self._gen = torch.Generator().manual_seed(self.seed)
        self.seen = 0

    def add(self, data) -> int | torch.Tensor:
        index = self.extend(data.unsqueeze(0) if hasattr(data, "unsqueeze") else [data])
        return index[0] if len(index) else index

    def extend(self, data) -> torch.Tensor:
        n = len(data)
        if n == 0:
            raise RuntimeError("ReservoirWriter.extend got an empty batch.")
        capacity = self._storage._max_size_along_dim0(batched_data=data)
        count = torch.arange(self.seen, self.seen + n)
        slot = count.clone()
        full = count >= capacity
        if bool(full.any()):
            # uniform on {0, ..., count}: kept (slot < capacity) with probability cap/(count+1)
            u = torch.rand(int(full.sum()), generator=self._gen, dtype=torch.float64)
            slot[full] = (u * (count[full] + 1).double()).floor().long()
        self.seen += n
        keep = slot < capacity
        if not bool(keep.any()):
            return torch.zeros(0, dtype=torch.long)
        slots, rows = slot[keep], torch.arange(n)[keep]
        # two items of one batch on one slot: the later one stays (one-by-one semantics)
        uniq, inv = torch.unique(slots, return_inverse=True)
        last = torch.full((len(uniq),), -1, dtype=torch.long).scatter_reduce(
            0, inv, rows, reduce="amax"
        )
        return self.write_at(uniq, data[last])

    def _empty(self, empty_write_count: bool = True) -> None:
        super()._empty(empty_write_count)
        self.seen = 0
        self._gen.manual_seed(self.seed)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "seen": self.seen, "rng": self._gen.get_state()}

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)
        self.seen = int(state_dict["seen"])
        self._gen.set_state(state_dict["rng"])

    def __repr__(self) -> str:
        return f"ReservoirWriter(seed={self.seed}, seen={self.seen})"


#: the event memory's writers: ``"fifo"`` keeps the newest pairs, ``"reservoir"`` a uniform
#: sample of every pair seen (:class:`ReservoirWriter`)
EVENT_MEMORY_WRITERS = ("fifo", "reservoir")


class _EventMemory(torch.nn.Module):
    """Holds the loss's event memory so that it travels in ``state_dict`` (as this child's
    ``_extra_state``) only when there is one."""

    def __init__(self, capacity: int, batch_size: int, writer: str = "fifo") -> None:
        super().__init__()
        from torchrl.data import LazyTensorStorage, ReplayBuffer

        self.buffer = ReplayBuffer(
            storage=LazyTensorStorage(capacity),
            writer=ReservoirWriter() if writer == "reservoir" else RoundRobinWriter(),
            batch_size=batch_size,
        )

    def get_extra_state(self):
        return {"buffer": self.buffer.state_dict()}

    def set_extra_state(self, state) -> None:
        if state and "buffer" in state:
            self.buffer.load_state_dict(state["buffer"])


class HeadEpochsHook:
    """Trains a :class:`FiRLLoss`'s event head in the first ``loss.head_epochs`` PPO
    epochs of each batch only, as a :class:`~firl_torchrl.objectives.hooks.BatchHook`:
    ``on_batch(data, epoch)`` sets ``loss.train_head = epoch < loss.head_epochs`` and reports
    nothing.

    Examples:
        >>> from firl_torchrl.modules import make_categorical_actor, make_risk_premium_critic
        >>> from firl_torchrl.objectives import FiRLLoss
        >>> actor = make_categorical_actor(2, in_features=3)
        >>> critic = make_risk_premium_critic(in_features=3, num_actions=2)
        >>> loss = FiRLLoss(actor, critic, head_epochs=1)
        >>> (hook,) = loss.batch_hooks()
        >>> [(hook.on_batch(None, epoch), loss.train_head) for epoch in range(3)]
        [({}, True), ({}, False), ({}, False)]
    """

    def __init__(self, loss: FiRLLoss) -> None:
        self.loss = loss

    def on_batch(self, data: TensorDictBase | None, epoch: int) -> dict[str, float]:
        self.loss.train_head = epoch < self.loss.head_epochs
        return {}

    def __repr__(self) -> str:
        return f"HeadEpochsHook(head_epochs={self.loss.head_epochs})"


class EventReplayHook:
    """Stores each new batch in a :class:`FiRLLoss`'s event memory, as a
    :class:`~firl_torchrl.objectives.hooks.BatchHook`: ``on_batch(data, epoch)`` calls
    :meth:`FiRLLoss.remember_events` in the first epoch of a batch and reports the
    memory's size as ``event_memory``; later epochs do nothing.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_categorical_actor, make_risk_premium_critic
        >>> from firl_torchrl.objectives import FiRLLoss
        >>> actor = make_categorical_actor(2, in_features=3)
        >>> critic = make_risk_premium_critic(in_features=3, num_actions=2)
        >>> loss = FiRLLoss(actor, critic, event_replay=100, event_replay_batch=8)
        >>> (hook,) = loss.batch_hooks()
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(4, 5, 3),
        ...         "action": torch.randint(2, (4, 5)),
        ...         "next": {"task": {"fall": torch.zeros(4, 5, 1, dtype=torch.bool)}},
        ...     },
        ...     [4, 5],
        ... )
        >>> hook.on_batch(td, epoch=0), hook.on_batch(td, epoch=1)
        ({'event_memory': 20.0}, {})
    """

    def __init__(self, loss: FiRLLoss) -> None:
        self.loss = loss

    def on_batch(self, data: TensorDictBase, epoch: int) -> dict[str, float]:
        if epoch != 0:
            return {}
        return {"event_memory": float(self.loss.remember_events(data))}

    def __repr__(self) -> str:
        return (
            f"EventReplayHook(capacity={self.loss.event_replay}, "
            f"writer={self.loss.event_replay_writer!r})"
        )


__getattr__ = renamed(__name__, {"RiskPremiumLoss": f"{__name__}.FiRLLoss"})
