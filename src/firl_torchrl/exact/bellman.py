r"""Exact tabular theory: the nested-CVaR Bellman operator and value iteration.

For a finite MDP with costs ``c(s, a) >= 0`` (any real costs work), transition kernel
``P(s' | s, a)``, discount ``gamma in [0, 1)`` and tail level ``alpha in (0, 1]``,

.. math::

    (TV)(s) = \min_a \Big\{ c(s, a) + \gamma\, \mathrm{CVaR}_\alpha\big[V(S')\big] \Big\},
    \qquad S' \sim P(\cdot \mid s, a),

where ``CVaR_alpha`` is the mean of the worst (here: **upper**, these are costs) ``alpha``
fraction of the next-state value distribution (shared/DESIGN.md, sign convention). This is the
nested, time-consistent CVaR (Ruszczynski 2010, "Risk-averse dynamic programming for Markov
decision processes"; Chow, Tamar, Mannor & Pavone 2015 use the same one-step coherent risk
map). Because ``CVaR_alpha`` is monotone and translation-equivariant
(``CVaR(X + k) = CVaR(X) + k``), ``T`` is monotone and a ``gamma``-contraction in the sup norm
(the FiRL paper's Theorem 4.1): ``||TV_1 - TV_2||_inf <= gamma ||V_1 - V_2||_inf``. ``alpha=1``
is the expected-value Bellman operator.

Everything is vectorised in torch over states, actions and successors; the CVaR itself is
:func:`firl_torchrl.risk.cvar` (one helper owns CVaR in this library).
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import torch

from firl_torchrl.risk.cvar import check_alpha, cvar

__all__ = [
    "CVaRBellmanOperator",
    "ValueIterationResult",
    "value_iteration",
]

#: the tolerance on probabilities summing to one (the one :func:`~firl_torchrl.risk.cvar` uses
#: for weights)
PROB_ATOL = 1e-5

Transitions = torch.Tensor | tuple[torch.Tensor, torch.Tensor]


def check_gamma(gamma: float) -> float:
    """``gamma`` as a float in ``[0, 1)`` (the discount of every exact solver here).

    Raises:
        ValueError: ``gamma`` is not a number (a bool or a string is not), not finite, or
            outside ``[0, 1)``; the message names the fix.
    """
    if isinstance(gamma, (bool, str)):
        raise ValueError(f"gamma must be a number in [0, 1), got gamma={gamma!r}.")
    try:
        value = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"gamma must be a number in [0, 1), got gamma={gamma!r}.") from None
    if not math.isfinite(value) or not (0.0 <= value < 1.0):
        raise ValueError(
            f"gamma must lie in [0, 1) (the operator is a gamma-contraction only for gamma < 1), "
            f"got gamma={gamma!r}. Use a discount such as 0.95."
        )
    return value


def _check_probs(probs: torch.Tensor, name: str) -> None:
    if not torch.isfinite(probs).all():
        raise ValueError(f"{name} holds non-finite entries (NaN or inf); pass probabilities.")
    if (probs < 0).any():
        raise ValueError(
            f"{name} holds negative probabilities (min {probs.min().item():.6g}); transition "
            "probabilities must be non-negative."
        )
    total = probs.sum(-1)
    bad = (total - 1.0).abs() > PROB_ATOL
    if bad.any():
        s, a = (int(i) for i in bad.nonzero()[0])
        raise ValueError(
            f"{name} must sum to 1 over next states for every (state, action) pair; "
            f"{int(bad.sum())} pairs do not, e.g. (s={s}, a={a}) sums to {total[s, a].item():.6g}. "
            "Normalise each row: P = P / P.sum(-1, keepdim=True)."
        )


def _sparse_from_dense(P: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Keep the ``B`` largest entries of each row, ``B`` = the most non-zeros of any row."""
    nnz = int((P > 0).sum(-1).max().item())
    probs, next_states = torch.topk(P, max(nnz, 1), dim=-1)
    return next_states, probs


class CVaRBellmanOperator:
    r"""The nested-CVaR Bellman operator of a finite MDP with costs.

    ``(TV)(s) = min_a Q_V(s, a)``, ``Q_V(s, a) = c(s, a) + gamma * CVaR_alpha[V(S')]`` with
    ``S' ~ P(. | s, a)`` and the CVaR of the **upper** tail (costs: large is bad), computed
    exactly for the discrete next-state distribution by :func:`firl_torchrl.risk.cvar`.

    The transitions are stored sparsely, as ``B`` successors per pair: a dense ``P`` is
    converted once (``B`` = the largest number of non-zero entries in any row; padding atoms
    carry probability zero and change nothing), so both forms run the same code and agree.

    Args:
        P: transition kernel, either dense ``[S, A, S]`` with ``P[s, a, s'] = P(s' | s, a)``,
            or sparse as a pair ``(next_states [S, A, B] long, probs [S, A, B])``. Rows must
            be non-negative and sum to one (to 1e-5).
        c: costs ``[S, A]``, finite.
        gamma: discount in ``[0, 1)``.
        alpha: CVaR level in ``(0, 1]``; ``1`` is the expected-value (risk-neutral) operator,
            small ``alpha`` is risk averse.
        dtype: floating dtype of the computation (default ``torch.float64``: with
            ``gamma = 0.95`` values reach ``max c / (1 - gamma)``, where float32's spacing is
            already ~2e-6, too coarse for a 1e-6 Bellman residual).

    Attributes:
        next_states, probs: the sparse kernel, ``[S, A, B]``.
        cost: ``[S, A]``. gamma, alpha: floats.

    Examples:
        >>> import torch
        >>> from firl_torchrl.exact import CVaRBellmanOperator
        >>> # state 0: action 0 pays 1 and is safe; action 1 is free but reaches the
        >>> # catastrophe state 1 (cost 10) with probability 0.05. State 2 is the goal.
        >>> P = torch.zeros(3, 2, 3)
        >>> P[0, 0, 2] = 1.0
        >>> P[0, 1, 2], P[0, 1, 1] = 0.95, 0.05
        >>> P[1, :, 2] = 1.0
        >>> P[2, :, 2] = 1.0
        >>> c = torch.tensor([[1.0, 0.0], [10.0, 10.0], [0.0, 0.0]])
        >>> V = torch.tensor([1.0, 10.0, 0.0])
        >>> risk_averse = CVaRBellmanOperator(P, c, gamma=0.9, alpha=0.1)
        >>> risk_averse.q_values(V)[0]  # CVaR_0.1 of {10 w.p. 0.05, 0 w.p. 0.95} is 5
        tensor([1.0000, 4.5000], dtype=torch.float64)
        >>> risk_averse.greedy(V)[0].item(), CVaRBellmanOperator(P, c, 0.9, 1.0).greedy(V)[0].item()
        (0, 1)
        >>> risk_averse(V)
        tensor([ 1., 10.,  0.], dtype=torch.float64)
    """

    def __init__(
        self,
        P: Transitions,
        c: torch.Tensor,
        gamma: float,
        alpha: float,
        *,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        if not dtype.is_floating_point:
            raise ValueError(f"dtype must be a floating dtype, got dtype={dtype}.")
        if not isinstance(c, torch.Tensor) or c.ndim != 2:
            got = tuple(c.shape) if isinstance(c, torch.Tensor) else type(c).__name__
            raise ValueError(f"c must be a cost tensor of shape [S, A], got {got}.")
        if not torch.isfinite(c).all():
            raise ValueError("c holds non-finite costs (NaN or inf); costs must be finite.")
        num_states, num_actions = c.shape
        self.gamma = check_gamma(gamma)
        self.alpha = check_alpha(alpha)
        self.dtype = dtype
        self.cost = c.to(dtype)

        if isinstance(P, torch.Tensor):
            if P.shape != (num_states, num_actions, num_states):
                raise ValueError(
                    f"dense P must have shape [S, A, S] = [{num_states}, {num_actions}, "
                    f"{num_states}] to match c of shape {tuple(c.shape)}, got {tuple(P.shape)}. "
                    "For large MDPs pass the sparse pair (next_states, probs) instead."
                )
            P = P.to(dtype=dtype, device=c.device)
            _check_probs(P, "P")
            next_states, probs = _sparse_from_dense(P)
        elif isinstance(P, (tuple, list)) and len(P) == 2:
            next_states, probs = P
            if not (isinstance(next_states, torch.Tensor) and isinstance(probs, torch.Tensor)):
                raise ValueError("sparse P must be a pair of tensors (next_states, probs).")
            if next_states.dtype != torch.long:
                raise ValueError(
                    f"next_states must be a long (int64) index tensor, got {next_states.dtype}; "
                    "use next_states.long()."
                )
            if next_states.ndim != 3 or next_states.shape[:2] != (num_states, num_actions):
                raise ValueError(
                    f"next_states must have shape [S, A, B] = [{num_states}, {num_actions}, B] "
                    f"to match c, got {tuple(next_states.shape)}."
                )
            if probs.shape != next_states.shape:
                raise ValueError(
                    f"probs must have the shape of next_states {tuple(next_states.shape)}, got "
                    f"{tuple(probs.shape)}."
                )
            if next_states.numel() and (next_states.min() < 0 or next_states.max() >= num_states):
                raise ValueError(
                    f"next_states must index states in [0, {num_states - 1}], got values in "
                    f"[{next_states.min().item()}, {next_states.max().item()}]."
                )
            probs = probs.to(dtype=dtype, device=c.device)
            _check_probs(probs, "probs")
            next_states = next_states.to(c.device)
        else:
            raise ValueError(
                "P must be a dense tensor [S, A, S] or a pair (next_states [S, A, B], "
                f"probs [S, A, B]); got {type(P).__name__}."
            )
        self.next_states = next_states.contiguous()
        self.probs = probs.contiguous()

    @property
    def num_states(self) -> int:
        return self.cost.shape[0]

    @property
    def num_actions(self) -> int:
        return self.cost.shape[1]

    @property
    def num_successors(self) -> int:
        """``B``, the successors stored per (state, action) pair."""
        return self.next_states.shape[-1]

    def _check_value(self, V: torch.Tensor) -> torch.Tensor:
        if not isinstance(V, torch.Tensor) or V.shape != (self.num_states,):
            got = tuple(V.shape) if isinstance(V, torch.Tensor) else type(V).__name__
            raise ValueError(
                f"V must be a value vector of shape [S] = [{self.num_states}], got {got}."
            )
        return V.to(self.dtype)

    def next_values(self, V: torch.Tensor) -> torch.Tensor:
        """``V(s')`` for every stored successor, ``[S, A, B]``."""
        V = self._check_value(V)
        return V.index_select(0, self.next_states.view(-1)).view(self.next_states.shape)

    def q_values(self, V: torch.Tensor) -> torch.Tensor:
        """``Q_V(s, a) = c(s, a) + gamma * CVaR_alpha[V(S') | s, a]``, shape ``[S, A]``."""
        risk = cvar(self.next_values(V), self.alpha, tail="upper", dim=-1, weights=self.probs)
        return self.cost + self.gamma * risk

    def backup(self, V: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One Bellman backup: ``(TV [S], greedy policy [S] long)`` from a single pass."""
        values, policy = self.q_values(V).min(dim=-1)
        return values, policy

    def __call__(self, V: torch.Tensor) -> torch.Tensor:
        """``TV``, shape ``[S]``."""
        return self.backup(V)[0]

    def greedy(self, V: torch.Tensor) -> torch.Tensor:
        """The greedy (argmin) policy ``[S]`` (long) with respect to ``V``."""
        return self.backup(V)[1]

    def policy_backup(self, V: torch.Tensor, policy: torch.Tensor) -> torch.Tensor:
        r"""The fixed-policy operator ``(T_pi V)(s) = c(s, pi(s)) + gamma CVaR_alpha[V(S')]``.

        ``T_pi`` is also a monotone ``gamma``-contraction and ``T V = min_pi T_pi V``. It costs
        ``1/A`` of a full backup (only the chosen action's successors are read).

        Args:
            V: ``[S]`` values.
            policy: ``[S]`` long, the action taken in each state.

        Returns:
            ``[S]`` tensor.
        """
        V = self._check_value(V)
        if not isinstance(policy, torch.Tensor) or policy.shape != (self.num_states,):
            raise ValueError(f"policy must be a long tensor of shape [{self.num_states}].")
        policy = policy.long().view(-1, 1)
        rows = torch.arange(self.num_states, device=policy.device)
        ns, pr = self.next_states[rows, policy[:, 0]], self.probs[rows, policy[:, 0]]
        return self._policy_backup(V, self.cost.gather(1, policy)[:, 0], ns, pr)

    def _policy_backup(
        self, V: torch.Tensor, cost: torch.Tensor, ns: torch.Tensor, pr: torch.Tensor
    ) -> torch.Tensor:
        nxt = V.index_select(0, ns.view(-1)).view(ns.shape)
        return cost + self.gamma * cvar(nxt, self.alpha, tail="upper", dim=-1, weights=pr)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_states={self.num_states}, num_actions="
            f"{self.num_actions}, num_successors={self.num_successors}, gamma={self.gamma}, "
            f"alpha={self.alpha}, dtype={self.dtype})"
        )


class ValueIterationResult(NamedTuple):
    """What :func:`value_iteration` returns.

    Attributes:
        value: ``[S]``, ``T V_k`` at the last full backup; ``||value - V*||_inf <=
            gamma / (1 - gamma) * residuals[-1]``.
        policy: ``[S]`` long, greedy (argmin) with respect to ``V_k``.
        q_values: ``[S, A]``, ``Q_{V_k}``.
        residuals: ``[iterations]`` float64, the Bellman residual ``||T V_k - V_k||_inf`` of
            every full backup.
        iterations: number of full Bellman backups ``T``.
        sweeps: total operator applications (full backups plus fixed-policy sweeps).
        converged: whether ``residuals[-1] <= tol``.
    """

    value: torch.Tensor
    policy: torch.Tensor
    q_values: torch.Tensor
    residuals: torch.Tensor
    iterations: int
    sweeps: int
    converged: bool


def value_iteration(
    operator: CVaRBellmanOperator | tuple,
    V0: torch.Tensor | None = None,
    *,
    tol: float = 1e-6,
    max_iters: int = 10_000,
    eval_steps: int = 8,
    extrapolate: bool = True,
) -> ValueIterationResult:
    r"""Iterate the nested-CVaR Bellman operator to its fixed point ``V* = T V*``.

    Modified policy iteration of order ``m = eval_steps`` (Puterman 1994, "Markov Decision
    Processes", Sec. 6.5; Bertsekas 2018, "Abstract Dynamic Programming", Sec. 2.5, optimistic
    policy iteration for monotone contractions) with MacQueen-Porteus extrapolation (Porteus
    1971, "Some bounds for discounted sequential decision processes"; Puterman Sec. 6.6.3):

    .. math::

        r_k = T V_k - V_k, \qquad \pi_k = \arg\min_a Q_{V_k}(\cdot, a), \qquad
        V_{k+1/2} = T V_k + \frac{\gamma}{1-\gamma}\,
            \frac{\max r_k + \min r_k}{2}, \qquad
        V_{k+1} = T_{\pi_k}^{m} V_{k+1/2},

    where ``T_pi`` is the fixed-policy CVaR operator (:meth:`CVaRBellmanOperator.policy_backup`,
    ``1/A`` of the cost of a full backup). ``eval_steps=0, extrapolate=False`` is plain value
    iteration ``V_{k+1} = T V_k``.

    Why this is sound for the CVaR operator: ``T`` and every ``T_pi`` are monotone,
    ``gamma``-contractions, ``T = min_pi T_pi``, and they commute with adding a constant,
    ``T(V + k 1) = TV + gamma k 1`` (CVaR is translation equivariant). Hence

    * the MacQueen bounds hold for every ``V``:
      ``TV + gamma/(1-gamma) min r <= V* <= TV + gamma/(1-gamma) max r`` (sum
      ``gamma^j min r <= T^{j+1}V - T^j V <= gamma^j max r``); the shift moves ``V`` to the
      centre of that box and removes the slow constant mode of the error, which otherwise
      decays only like ``gamma^k``;
    * constant shifts change neither the greedy policies nor the span of ``r``, so the
      shifted iterates are the unshifted ones plus a constant, and the unshifted modified
      policy iteration converges from any ``V0`` (from a start with ``T V0 <= V0`` its
      iterates decrease monotonically to ``V*``; any ``V0`` is such a start up to a
      constant shift).

    It stops at the first full backup whose Bellman residual ``||T V_k - V_k||_inf <= tol``
    and returns ``T V_k``, which satisfies ``||value - V*||_inf <= gamma tol / (1 - gamma)``.

    Args:
        operator: a :class:`CVaRBellmanOperator`, or the tuple ``(P, c, gamma, alpha)`` to
            build one.
        V0: ``[S]`` start (default zeros).
        tol: Bellman-residual tolerance, ``> 0``.
        max_iters: maximum number of full backups; when reached, a ``RuntimeWarning`` is
            issued and ``converged`` is ``False``.
        eval_steps: fixed-policy sweeps between two full backups (``>= 0``).
        extrapolate: apply the MacQueen-Porteus shift after each full backup.

    Returns:
        :class:`ValueIterationResult`.

    Examples:
        >>> import torch
        >>> from firl_torchrl.exact import value_iteration
        >>> P = torch.zeros(3, 2, 3)
        >>> P[0, 0, 2] = 1.0
        >>> P[0, 1, 2], P[0, 1, 1] = 0.95, 0.05
        >>> P[1, :, 2] = 1.0
        >>> P[2, :, 2] = 1.0
        >>> c = torch.tensor([[1.0, 0.0], [10.0, 10.0], [0.0, 0.0]])
        >>> averse = value_iteration((P, c, 0.9, 0.1))
        >>> neutral = value_iteration((P, c, 0.9, 1.0))
        >>> averse.policy[0].item(), round(averse.value[0].item(), 6)
        (0, 1.0)
        >>> neutral.policy[0].item(), round(neutral.value[0].item(), 6)
        (1, 0.45)
    """
    if isinstance(operator, tuple):
        if len(operator) != 4:
            raise ValueError(
                "operator must be a CVaRBellmanOperator or a tuple (P, c, gamma, alpha), got a "
                f"tuple of length {len(operator)}."
            )
        operator = CVaRBellmanOperator(*operator)
    elif not isinstance(operator, CVaRBellmanOperator):
        raise ValueError(
            "operator must be a CVaRBellmanOperator or a tuple (P, c, gamma, alpha), got "
            f"{type(operator).__name__}."
        )
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive finite number, got tol={tol!r}.")
    if not (isinstance(max_iters, int) and max_iters >= 1):
        raise ValueError(f"max_iters must be a positive int, got max_iters={max_iters!r}.")
    if not isinstance(extrapolate, bool):
        raise ValueError(f"extrapolate must be a bool, got extrapolate={extrapolate!r}.")
    if not (isinstance(eval_steps, int) and eval_steps >= 0):
        raise ValueError(
            f"eval_steps must be a non-negative int (0 = plain value iteration), got "
            f"eval_steps={eval_steps!r}."
        )

    op = operator
    if V0 is None:
        V = torch.zeros(op.num_states, dtype=op.dtype, device=op.cost.device)
    else:
        V = op._check_value(V0)
        if not torch.isfinite(V).all():
            raise ValueError("V0 holds non-finite values; start from finite values (e.g. zeros).")
    rows = torch.arange(op.num_states, device=V.device)
    residuals: list[float] = []
    sweeps = 0
    converged = False
    for _ in range(max_iters):
        q = op.q_values(V)
        TV, policy = q.min(dim=-1)
        sweeps += 1
        r = TV - V
        residual = r.abs().max().item()
        residuals.append(residual)
        if residual <= tol:
            converged = True
            break
        V = TV
        if extrapolate:  # centre of the MacQueen box around V*
            V = TV + (op.gamma / (1.0 - op.gamma)) * 0.5 * (r.max() + r.min())
        if eval_steps:
            cost = op.cost[rows, policy]
            ns, pr = op.next_states[rows, policy], op.probs[rows, policy]
            for _ in range(eval_steps):
                V = op._policy_backup(V, cost, ns, pr)
            sweeps += eval_steps
    if not converged:
        warnings.warn(
            f"value_iteration stopped after max_iters={max_iters} backups with Bellman residual "
            f"{residuals[-1]:.3g} > tol={tol:g}; raise max_iters or tol.",
            RuntimeWarning,
            stacklevel=2,
        )
    return ValueIterationResult(
        value=TV,
        policy=policy,
        q_values=q,
        residuals=torch.tensor(residuals, dtype=torch.float64),
        iterations=len(residuals),
        sweeps=sweeps,
        converged=converged,
    )
