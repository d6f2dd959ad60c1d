r"""NestedCVaR: the value estimator of the one-step nested (time-consistent) CVaR actor-critic.

The recipes' ``method=firl_nested`` and ``method=dist_ppo`` train with it (with
:class:`~firl_torchrl.objectives.FiRLLoss`); ``method=firl`` is the risk-premium learner of
:mod:`firl_torchrl.objectives.premium`.

The nested CVaR of DESIGN.md, in reward form (the worst tail of a return is its lower tail):

.. math::

    V_\alpha(x) = \mathrm{CVaR}_\alpha\big[\, y \,\big], \qquad
    y = r + \gamma\, (1 - \mathrm{terminated})\, V_\alpha(x'),

where the CVaR is over this step's randomness (the action ``a ~ pi(.|x)`` and the transition
``x' ~ P(.|x, a)``). For a fixed policy it is the fixed point of the policy's nested operator,
and its greedy improvement is the operator ``(TV)(x) = min_u { c(x,u) + gamma
CVaR_alpha[V(X')] }`` of :class:`~firl_torchrl.risk.CVaRBellmanOperator`
(:func:`~firl_torchrl.risk.value_iteration` computes it exactly on a tabular model).

Three choices make a learned critic and actor optimise exactly that:

1. **Scalar bootstrap.** Every sample of the critic's target is the one-step ``y`` above, built
   on the next state's *scalar* risk value ``V_alpha(x')``. (The atom-wise target ``r + gamma
   Z_i(x')`` of :class:`~firl_torchrl.objectives.CVaRGAE` learns the distribution of the
   *return* instead, a different, time-inconsistent objective.)
2. **The tail is resolved where CVaR reads it.** The critic
   (:func:`~firl_torchrl.modules.make_nested_cvar_critic`) has ``K`` atoms at the tail levels
   ``alpha i / K`` (:func:`~firl_torchrl.risk.tail_quantile_levels`; the last one is
   ``VaR_alpha``) and a scalar head ``V_alpha`` regressed by least squares onto the
   Rockafellar-Uryasev target ``g = q_alpha(x) + min(y - q_alpha(x), 0) / alpha``
   (:func:`~firl_torchrl.risk.rockafellar_uryasev`). ``E[g] = CVaR_alpha(y)`` whatever the
   tail mass: a 1%-per-step hazard counts with weight ``1/alpha`` in the samples that hit
   it, at any ``K`` (atoms alone would need ``K > 1/(2 * 0.01)`` midpoint levels).
3. **The actor scores this step's randomness by CVaR.** The advantage is the one-step
   Rockafellar-Uryasev advantage ``A_t = g_t - V_alpha(x_t)``, whose policy gradient
   ``E[grad log pi(a|x) A]`` is the gradient of ``CVaR_alpha(y)`` (Tamar, Glassner & Mannor
   2015), not the gradient of its mean.

**What each setting optimises.** ``alpha=1``: ``g = y``, this is TD(0) actor-critic on the
mean (the quantile atoms then sit at the midpoint levels and are only a diagnostic). There is
no lambda: mixing realised rewards of later steps into the target (TD(lambda), GAE, n-step
returns) replaces the nested CVaR of those steps by their mean, and the objective drifts
towards the static, time-inconsistent CVaR of the return (``lambda -> 1``) or the mean. To
learn over long horizons within a small budget, shorten the horizon in decisions instead: a
coarser control step keeps the nested objective of the coarser MDP exactly (an action repeat
must stop at each env's own termination; TorchRL's ``FrameSkipTransform`` steps a batched env
on past it). On DirectionalTerrain-contour a 4x coarser step did not help at the demo budget
(``docs/recipes.md``); the recipes keep the task's step and the PPO loop's once-per-epoch
targets.

**The policy's own noise counts as risk.** With a state-only critic the CVaR is over
``a ~ pi`` too: it penalises exploration that occasionally picks a bad action (without an
entropy bonus, ``entropy_coeff > 0``, the policy collapses early to a deterministic one), and
the advantage is the same ``q - V`` for every action outside the worst ``alpha`` tail, so the
actor cannot prefer a better action it rarely takes. An action-conditioned critic
(:class:`~firl_torchrl.modules.NestedCVaRQCritic`) reads the VaR atom of ``y`` given the action
instead (``docs/risk.md``).
"""

from __future__ import annotations

from contextlib import nullcontext

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, dispatch
from torchrl.objectives.utils import register_value_estimator

from firl_torchrl.objectives.value import RiskValueEstimators, _check_tail, _next, _RiskEstimator
from firl_torchrl.risk.cvar import Tail, check_alpha

__all__ = ["NestedCVaR", "nested_cvar_advantage"]


def nested_cvar_advantage(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    value: torch.Tensor,
    var: torch.Tensor,
    next_value: torch.Tensor,
    gamma: float | torch.Tensor,
    alpha: float,
    tail: Tail = "lower",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    r"""One-step nested-CVaR target, Rockafellar-Uryasev target and advantage.

    .. math::

        y_t = r_t + \gamma (1 - \mathrm{terminated}_t) V_\alpha(x_{t+1}), \qquad
        g_t = q_\alpha(x_t) + \tfrac{1}{\alpha} \min\big(y_t - q_\alpha(x_t), 0\big), \qquad
        A_t = g_t - V_\alpha(x_t)

    (``max`` instead of ``min`` for ``tail="upper"``, a critic of costs; ``alpha = 1``:
    ``g = y``, the TD(0) target and TD error). Pure function, all shapes ``[..., 1]``
    (broadcastable); ``terminated`` boolean. The outputs are detached from nothing: pass
    detached values for targets.

    Returns:
        ``(y, g, A)``.

    Examples:
        >>> import torch
        >>> from firl_torchrl.objectives.nested import nested_cvar_advantage
        >>> r = torch.tensor([[0.0], [0.0]])  # a fall (terminal, 0) and a success (+10)
        >>> term = torch.tensor([[True], [False]])
        >>> y, g, a = nested_cvar_advantage(
        ...     r, term, value=torch.full((2, 1), 9.0), var=torch.full((2, 1), 10.0),
        ...     next_value=torch.tensor([[0.0], [10.0]]), gamma=1.0, alpha=0.1)
        >>> y.squeeze(-1), g.squeeze(-1), a.squeeze(-1)
        (tensor([ 0., 10.]), tensor([-90.,  10.]), tensor([-99.,   1.]))
    """
    not_term = (~terminated.bool()).to(next_value.dtype)
    y = reward + gamma * not_term * next_value
    if alpha == 1.0:
        g = y
    elif tail == "lower":
        g = var + (y - var).clamp_max(0.0) / alpha
    else:
        g = var + (y - var).clamp_min(0.0) / alpha
    return y, g, g - value


@register_value_estimator(RiskValueEstimators.NestedCVaR, default_kwargs={"gamma": 0.99})
class NestedCVaR(_RiskEstimator):
    r"""Value estimator of the nested-CVaR actor-critic (see the module docstring).

    Reads the nested critic's ``V_alpha(x)`` (``value``, ``"state_value"`` ``[..., 1]``) and
    tail atoms (``value_quantiles`` ``[..., K]``, the last one read as ``VaR_alpha``) at
    ``x_t``, and ``V_alpha(x_{t+1})`` (from ``target_params`` when given: a target network),
    and writes

    * ``value_target_quantiles`` ``[..., 1]``: the one-step target ``y_t`` (one sample; the
      atoms regress onto it by the quantile loss at the tail levels),
    * ``value_target`` ``[..., 1]``: the Rockafellar-Uryasev target ``g_t`` (the ``V_alpha``
      head regresses onto it by least squares),
    * ``advantage`` ``[..., 1]``: ``A_t = g_t - V_alpha(x_t)``.

    With an action-conditioned critic (:class:`~firl_torchrl.modules.NestedCVaRQCritic`,
    which also writes the mean ``m(x_t, a_t)`` of ``y`` given the action) the VaR atom is
    read at ``(x_t, a_t)`` and clipped at ``m``: ``q = min(q_alpha(x_t, a_t), m(x_t, a_t))``.

    Everything is computed without gradients (targets and advantages are constants for the
    losses). Truncated steps bootstrap on the stored final observation, terminated ones do
    not. No time dimension is needed: each transition is scored on its own, so the input may
    be ``[*B, T]`` or a flat ``[N]`` batch of transitions (a replay buffer's sample).

    Args:
        (all keyword-only)
        gamma: discount in ``[0, 1]``.
        value_network: the nested critic (:func:`~firl_torchrl.modules.make_nested_cvar_critic`).
            ``None``: read ``value``, ``value_quantiles`` and ``("next", value)`` from the input.
        alpha: CVaR level in ``(0, 1]``. Defaults to ``0.1``.
        tail: ``"lower"`` (default, returns) or ``"upper"`` (a critic of costs).
        average_gae: standardise the advantage (TorchRL's name).
        skip_existing, device, deactivate_vmap: TorchRL's.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from firl_torchrl.modules import make_nested_cvar_critic
        >>> from firl_torchrl.objectives import NestedCVaR
        >>> critic = make_nested_cvar_critic(8, in_features=3)
        >>> est = NestedCVaR(gamma=0.99, value_network=critic, alpha=0.1)
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.randn(4, 5, 3),
        ...         "next": {
        ...             "observation": torch.randn(4, 5, 3),
        ...             "reward": torch.randn(4, 5, 1),
        ...             "done": torch.zeros(4, 5, 1, dtype=torch.bool),
        ...             "terminated": torch.zeros(4, 5, 1, dtype=torch.bool),
        ...         },
        ...     },
        ...     [4, 5],
        ... )
        >>> td = est(td)
        >>> td["advantage"].shape, td["value_target"].shape, td["value_target_quantiles"].shape
        (torch.Size([4, 5, 1]), torch.Size([4, 5, 1]), torch.Size([4, 5, 1]))
    """

    def __init__(
        self,
        *,
        gamma: float | torch.Tensor,
        value_network: TensorDictModule | None,
        alpha: float = 0.1,
        tail: Tail = "lower",
        average_gae: bool = False,
        skip_existing: bool | None = None,
        device: torch.device | None = None,
        deactivate_vmap: bool = False,
    ):
        super().__init__(
            value_network=value_network,
            differentiable=False,
            skip_existing=skip_existing,
            device=device,
            deactivate_vmap=deactivate_vmap,
        )
        self.alpha = check_alpha(alpha)
        self.tail = _check_tail(tail)
        t = torch.as_tensor(gamma, dtype=torch.get_default_dtype(), device=self._device)
        if t.numel() != 1 or not (0.0 <= float(t) <= 1.0):
            raise ValueError(f"gamma must be a scalar in [0, 1], got gamma={gamma!r}.")
        self.register_buffer("gamma", t.clone())
        self.average_gae = average_gae

    def _network_free_keys(self) -> list:
        return [self.tensor_keys.value, self.tensor_keys.value_quantiles]

    def _critic(self, td: TensorDictBase, params) -> TensorDictBase:
        net = self.value_network
        ctx = (
            params.to_module(net, preserve_module_state=False)
            if params is not None
            else nullcontext()
        )
        with ctx:
            return net(td.select(*net.in_keys, strict=False))

    def _values(self, tensordict, params, target_params):
        keys = self.tensor_keys
        if self.value_network is None:
            got = {
                k: tensordict.get(k, None)
                for k in (keys.value, keys.value_quantiles, _next(keys.value))
            }
            missing = [k for k, v in got.items() if v is None]
            if missing:
                raise KeyError(
                    f"NestedCVaR has no value_network and the input lacks {missing}: pass the "
                    "nested critic (make_nested_cvar_critic) as value_network or write "
                    "V_alpha and its tail atoms under these keys."
                )
            return got[keys.value], got[keys.value_quantiles], got[_next(keys.value)], None
        if params is not None:
            params = params.detach()
            if target_params is None:
                target_params = params
        cur = self._critic(tensordict, params)
        nxt = self._critic(tensordict.get("next"), target_params)
        out = []
        for src, key in ((cur, keys.value), (cur, keys.value_quantiles), (nxt, keys.value)):
            val = src.get(key, None)
            if val is None:
                raise KeyError(
                    f"the critic did not write {key!r}; its out_keys are "
                    f"{self.value_network.out_keys}. NestedCVaR needs V_alpha and the tail "
                    "atoms: use make_nested_cvar_critic, or set_keys(value=..., "
                    "value_quantiles=...)."
                )
            out.append(val)
        mean_key = getattr(self.value_network, "mean_key", None)  # NestedCVaRQCritic
        return (*out, None if mean_key is None else cur.get(mean_key, None))

    @dispatch
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
    ) -> TensorDictBase:
        """Write ``advantage``, ``value_target``, ``value`` and ``value_target_quantiles``.

        Args:
            tensordict: transitions with the critic's inputs at the root and under ``"next"``,
                and ``("next", "reward")``, ``("next", "done")``, ``("next", "terminated")``
                (``terminated`` defaults to ``done``).

        Keyword Args:
            params: functional critic parameters for ``x_t`` (detached here).
            target_params: parameters for ``V_alpha(x_{t+1})`` (a target network); default
                ``params``.
            time_dim: accepted for TorchRL compatibility and unused (transitions are scored
                one by one).

        Returns:
            the input, updated in place.
        """
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward), None)
        done = tensordict.get(("next", keys.done), None)
        missing = [("next", k) for k, v in ((keys.reward, reward), (keys.done, done)) if v is None]
        if missing:
            raise KeyError(f"NestedCVaR needs {missing} in the input tensordict.")
        terminated = tensordict.get(("next", keys.terminated), default=done)
        if self.gamma.device != reward.device:
            self.gamma = self.gamma.to(reward.device)
        gamma = self.gamma
        steps_to_next_obs = tensordict.get(keys.steps_to_next_obs, None)
        if steps_to_next_obs is not None:
            gamma = gamma ** steps_to_next_obs.view_as(reward)
        with torch.no_grad():
            value, atoms, next_value, mean = self._values(tensordict, params, target_params)
            if value.shape != reward.shape or atoms.shape[:-1] != reward.shape[:-1]:
                raise RuntimeError(
                    f"critic outputs V {tuple(value.shape)} and atoms {tuple(atoms.shape)} do "
                    f"not match the reward {tuple(reward.shape)}: expected [..., 1] and "
                    "[..., K] against [..., 1]."
                )
            var = atoms[..., -1:]
            if mean is not None:  # an action-conditioned critic: VaR <= m(x, a) here
                var = torch.minimum(var, mean)
            y, g, adv = nested_cvar_advantage(
                reward,
                terminated,
                value,
                var,
                next_value,
                gamma,
                self.alpha,
                self.tail,
            )
            if self.average_gae:
                adv = (adv - adv.mean()) / adv.std().clamp_min(1e-4)
        tensordict.set(keys.advantage, adv)
        tensordict.set(keys.value_target, g)
        tensordict.set(keys.value, value)
        tensordict.set(keys.value_target_quantiles, y)
        return tensordict
