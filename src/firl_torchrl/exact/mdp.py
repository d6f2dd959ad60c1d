r"""Finite MDPs in reward form: exact nested-CVaR solutions and a torch-batched TorchRL env.

:class:`TabularMDP` holds a finite MDP the way TorchRL sees a task (rewards, terminal
states, a start distribution); :meth:`TabularMDP.solve` hands it to the library's exact
solver, :class:`firl_torchrl.exact.CVaRBellmanOperator` + :func:`firl_torchrl.exact.value_iteration`,
which works with **costs** (``cost = -reward``, upper tail of costs = lower tail of returns,
shared/DESIGN.md). :class:`TabularEnv` simulates the same MDP for ``num_envs`` episodes at
once, so a learned agent can be judged against the exact optimum of the very MDP it trains on.

Conventions (one place, every function here follows them):

* ``reward[s, a]`` is paid when ``a`` is taken in ``s``; it is deterministic per pair.
* A **terminal** state is absorbing with value 0; entering it ends the episode
  (``terminated``). ``terminal_reward[s']`` (default 0) is paid on *entering* ``s'`` in the
  same step as ``reward[s, a]`` (a goal bonus, a fall penalty): the step's reward
  ``reward[s, a] + terminal_reward[s']`` is then random given ``(s, a)``, as it is in the
  continuous task, and CVaR sees that randomness. The transitions and rewards stored for
  terminal states are ignored.
* Values are discounted returns ``sum_t gamma^t r_t``. The nested CVaR value is the fixed
  point of ``V(s) = max_a { r(s, a) + gamma CVaR_alpha[ ... ] }`` over the lower tail of the
  next-step value (``alpha = 1``: the expectation).

Cost form used by :meth:`TabularMDP.operator`: ``c(s, a) = -reward[s, a]``; a terminal state
``T`` is a self-loop with cost ``-terminal_reward[T] (1 - gamma) / gamma``, so its cost-form
value is ``V(T) = -terminal_reward[T] / gamma`` and ``gamma V(T) = -terminal_reward[T]`` is
exactly the entry reward of the step that enters it (``V(T) = 0`` when the entry reward is
0). The reward-form nested value of a non-terminal state is ``-result.value[s]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from firl_torchrl.exact.bellman import (
    PROB_ATOL,
    CVaRBellmanOperator,
    ValueIterationResult,
    check_gamma,
    value_iteration,
)
from firl_torchrl.risk.cvar import check_alpha, cvar

__all__ = [
    "TabularMDP",
    "three_state_example",
    "corridor",
    "lattice_fall_mdp",
    "lattice_goal_and_start",
]


def _inverse_cdf(cum: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """One index per row of the cumulative probabilities ``cum [n, B]`` (zero-probability
    atoms are never drawn)."""
    u = torch.rand(cum.shape[0], 1, generator=gen, dtype=cum.dtype, device=cum.device)
    idx = (cum <= u * cum[:, -1:]).sum(-1)
    return idx.clamp_max(cum.shape[-1] - 1)


def _mask(name: str, value: Any, num_states: int) -> torch.Tensor:
    """A ``[S]`` bool mask from a mask or an index list."""
    t = torch.as_tensor(value)
    if t.dtype == torch.bool:
        if t.shape != (num_states,):
            raise ValueError(
                f"{name} must be a bool mask of shape [S] = [{num_states}] or a list of state "
                f"indices, got a bool tensor of shape {tuple(t.shape)}."
            )
        return t.clone()
    if t.dtype.is_floating_point or t.ndim > 1:
        raise ValueError(
            f"{name} must be a bool mask [S] or a 1-D list of state indices, got {value!r}."
        )
    t = t.reshape(-1).long()
    if t.numel() and (t.min() < 0 or t.max() >= num_states):
        raise ValueError(f"{name} indexes states outside [0, {num_states - 1}]: {t.tolist()}.")
    m = torch.zeros(num_states, dtype=torch.bool)
    m[t] = True
    return m


@dataclass
class TabularMDP:
    r"""A finite MDP in reward form (see the module docstring for every convention).

    Args:
        next_states: ``[S, A, B]`` long, the ``B`` stored successors of each pair.
        probs: ``[S, A, B]`` their probabilities (non-negative, each row sums to 1; padding
            successors carry 0).
        reward: ``[S, A]`` reward of taking ``a`` in ``s``.
        terminal: ``[S]`` bool mask (or index list) of the absorbing states.
        start: ``[S]`` start distribution (zero on terminal states).
        terminal_reward: ``[S]`` reward paid on entering a terminal state (default 0; must be
            0 on non-terminal states).
        success_states, fall_states: bool masks or index lists of the terminal states that
            count as a success / a fall (:meth:`evaluate`, the env's ``("task", ...)`` flags).
        features: ``[S, D]`` observation of each state (default: one-hot, built by the env).
        info: free-form metadata (cell coordinates, the discount a model was built for, ...).

    Validation errors name the parameter and the fix. Tensors are stored as ``float64`` /
    ``long`` on the CPU.

    Examples:
        >>> from firl_torchrl.exact import three_state_example
        >>> mdp = three_state_example()
        >>> res = mdp.solve(gamma=0.99, alpha=0.1, tol=1e-10)
        >>> [round(v, 4) for v in (-res.q_values[0]).tolist()]  # risky, safe
        [4.99, 7.99]
    """

    next_states: torch.Tensor
    probs: torch.Tensor
    reward: torch.Tensor
    terminal: torch.Tensor
    start: torch.Tensor
    terminal_reward: torch.Tensor | None = None
    success_states: torch.Tensor | None = None
    fall_states: torch.Tensor | None = None
    features: torch.Tensor | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        ns = torch.as_tensor(self.next_states)
        if ns.dtype.is_floating_point or ns.dtype == torch.bool or ns.ndim != 3:
            raise ValueError(
                "next_states must be an integer tensor [S, A, B] (successor indices), got "
                f"dtype {ns.dtype} and shape {tuple(ns.shape)}; use next_states.long()."
            )
        ns = ns.long().cpu()
        S, A, B = ns.shape
        if S < 1 or A < 1 or B < 1:
            raise ValueError(f"next_states must be non-empty [S, A, B], got {tuple(ns.shape)}.")
        if ns.min() < 0 or ns.max() >= S:
            raise ValueError(
                f"next_states must index states in [0, {S - 1}], got values in "
                f"[{ns.min().item()}, {ns.max().item()}]."
            )
        pr = torch.as_tensor(self.probs, dtype=torch.float64).cpu()
        if pr.shape != ns.shape:
            raise ValueError(
                f"probs must have the shape of next_states {tuple(ns.shape)}, got "
                f"{tuple(pr.shape)}."
            )
        if not torch.isfinite(pr).all() or (pr < 0).any():
            raise ValueError("probs must be finite and non-negative (probabilities).")
        bad = (pr.sum(-1) - 1.0).abs() > PROB_ATOL
        if bad.any():
            s, a = (int(i) for i in bad.nonzero()[0])
            raise ValueError(
                f"probs must sum to 1 over successors for every (state, action); {int(bad.sum())} "
                f"pairs do not, e.g. (s={s}, a={a}) sums to {pr[s, a].sum().item():.6g}. "
                "Normalise: probs = probs / probs.sum(-1, keepdim=True)."
            )
        rw = torch.as_tensor(self.reward, dtype=torch.float64).cpu()
        if rw.shape != (S, A):
            raise ValueError(f"reward must have shape [S, A] = [{S}, {A}], got {tuple(rw.shape)}.")
        if not torch.isfinite(rw).all():
            raise ValueError(
                "reward holds non-finite entries (NaN or inf); rewards must be finite."
            )
        term = _mask("terminal", self.terminal, S)
        st = torch.as_tensor(self.start, dtype=torch.float64).cpu()
        if st.shape != (S,):
            raise ValueError(
                f"start must be a distribution of shape [S] = [{S}], got {tuple(st.shape)}."
            )
        if not torch.isfinite(st).all() or (st < 0).any() or abs(st.sum().item() - 1.0) > PROB_ATOL:
            raise ValueError(
                "start must be a probability vector (non-negative, summing to 1); normalise it: "
                "start = start / start.sum()."
            )
        if (st[term] > 0).any():
            raise ValueError(
                "start puts probability on terminal states "
                f"{term.nonzero().view(-1)[st[term] > 0].tolist()}; episodes must start in a "
                "non-terminal state."
            )
        if self.terminal_reward is None:
            tr = torch.zeros(S, dtype=torch.float64)
        else:
            tr = torch.as_tensor(self.terminal_reward, dtype=torch.float64).cpu()
            if tr.shape != (S,) or not torch.isfinite(tr).all():
                raise ValueError(
                    f"terminal_reward must be a finite [S] = [{S}] tensor, got {tuple(tr.shape)}."
                )
            if (tr[~term] != 0).any():
                raise ValueError(
                    "terminal_reward must be 0 on non-terminal states (it is the reward of "
                    "entering a terminal state); put per-move rewards into reward[s, a]."
                )
        masks = {}
        for name in ("success_states", "fall_states"):
            value = getattr(self, name)
            m = torch.zeros(S, dtype=torch.bool) if value is None else _mask(name, value, S)
            if (m & ~term).any():
                raise ValueError(
                    f"{name} must be terminal states; {(m & ~term).nonzero().view(-1).tolist()} "
                    "are not: add them to terminal."
                )
            masks[name] = m
        if (masks["success_states"] & masks["fall_states"]).any():
            raise ValueError("success_states and fall_states must be disjoint.")
        if self.features is not None:
            ft = torch.as_tensor(self.features, dtype=torch.float32).cpu()
            if ft.ndim != 2 or ft.shape[0] != S or not torch.isfinite(ft).all():
                raise ValueError(
                    f"features must be a finite [S, D] = [{S}, D] tensor, got shape "
                    f"{tuple(ft.shape)}; None gives one-hot features."
                )
            self.features = ft
        if not isinstance(self.info, dict):
            raise ValueError(f"info must be a dict, got {type(self.info).__name__}.")
        self.next_states, self.probs, self.reward = ns.contiguous(), pr.contiguous(), rw
        self.terminal, self.start, self.terminal_reward = term, st, tr
        self.success_states = masks["success_states"]
        self.fall_states = masks["fall_states"]

    # -- sizes -------------------------------------------------------------------------
    @property
    def num_states(self) -> int:
        return self.next_states.shape[0]

    @property
    def num_actions(self) -> int:
        return self.next_states.shape[1]

    def observation(self) -> torch.Tensor:
        """``[S, D]`` float32 features (one-hot ``[S, S]`` when ``features`` is ``None``)."""
        if self.features is None:
            return torch.eye(self.num_states, dtype=torch.float32)
        return self.features

    # -- kernels with the terminal convention ----------------------------------------
    def _absorbing(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(next_states, probs, reward)`` with terminal states as reward-0 self-loops."""
        ns, pr, rw = self.next_states.clone(), self.probs.clone(), self.reward.clone()
        t = self.terminal
        ns[t] = torch.arange(self.num_states)[t].view(-1, 1, 1)
        pr[t] = 0.0
        pr[t, :, 0] = 1.0
        rw[t] = 0.0
        return ns, pr, rw

    def operator(self, gamma: float, alpha: float) -> CVaRBellmanOperator:
        """The cost-form nested-CVaR operator of this MDP (module docstring: the sign and
        the terminal states).

        Args:
            gamma: discount per step of this MDP in ``[0, 1)`` (``> 0`` when a terminal
                reward is non-zero).
            alpha: CVaR level in ``(0, 1]`` (``1``: the expectation).
        """
        gamma, alpha = check_gamma(gamma), check_alpha(alpha)
        ns, pr, rw = self._absorbing()
        cost = -rw
        tr = self.terminal_reward
        if (tr != 0).any():
            if gamma == 0.0:
                raise ValueError(
                    "gamma=0 cannot carry the entry rewards of terminal states (terminal_reward); "
                    "use gamma > 0."
                )
            cost[self.terminal] = (-tr[self.terminal] * (1.0 - gamma) / gamma).view(-1, 1)
        return CVaRBellmanOperator((ns, pr), cost, gamma, alpha)

    def solve(self, gamma: float, alpha: float, **kwargs: Any) -> ValueIterationResult:
        """Exact nested-CVaR optimum by :func:`firl_torchrl.exact.value_iteration`.

        Returns the solver's **cost-form** result: the reward-form nested value of a
        non-terminal state is ``-result.value[s]``, the reward-form action values
        ``-result.q_values``, the optimal (deterministic) policy ``result.policy`` (``[S]``).
        ``kwargs`` go to :func:`~firl_torchrl.exact.value_iteration` (``tol``, ``max_iters``,
        ...).
        """
        return value_iteration(self.operator(gamma, alpha), **kwargs)

    def nested_value(self, gamma: float, alpha: float, **kwargs: Any) -> float:
        """The reward-form optimal nested value at the start distribution (its mean)."""
        res = self.solve(gamma, alpha, **kwargs)
        return float((self.start * -res.value).sum())

    # -- policies ------------------------------------------------------------------------
    def policy_matrix(self, policy: Any) -> torch.Tensor:
        """``[S, A]`` float64 action probabilities of ``policy``: a deterministic ``[S]``
        long tensor, an ``[S, A]`` stochastic matrix, or a :class:`ValueIterationResult`."""
        if isinstance(policy, ValueIterationResult):
            policy = policy.policy
        p = torch.as_tensor(policy)
        S, A = self.num_states, self.num_actions
        if p.shape == (S,) and not p.dtype.is_floating_point:
            p = p.long().cpu()
            if p.min() < 0 or p.max() >= A:
                raise ValueError(
                    f"policy actions must lie in [0, {A - 1}], got {p.tolist()[:8]}..."
                )
            return torch.nn.functional.one_hot(p, A).to(torch.float64)
        if p.shape == (S, A) and p.dtype.is_floating_point:
            p = p.to(torch.float64).cpu()
            if (p < 0).any() or ((p.sum(-1) - 1).abs() > PROB_ATOL).any():
                raise ValueError("a stochastic policy [S, A] must have rows summing to 1.")
            return p
        raise ValueError(
            f"policy must be a long tensor [S] = [{S}] of actions, a float tensor [S, A] = "
            f"[{S}, {A}] of action probabilities or a ValueIterationResult; got dtype "
            f"{p.dtype} and shape {tuple(p.shape)}."
        )

    def _horizon(self, horizon: int | None) -> int:
        h = self.info.get("horizon", 1000) if horizon is None else horizon
        if isinstance(h, bool) or not isinstance(h, int) or h < 1:
            raise ValueError(f"horizon must be an int >= 1, got horizon={h!r}.")
        return h

    def _simulate(
        self, policy: torch.Tensor, episodes: int, seed: int, horizon: int, gamma: float
    ) -> dict[str, torch.Tensor]:
        """Vectorised Monte-Carlo episodes (a Python loop over time only)."""
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"episodes must be an int >= 1, got episodes={episodes!r}.")
        gen = torch.Generator().manual_seed(int(seed))
        ns, pr, rw = self._absorbing()
        n = episodes
        s = torch.multinomial(self.start, n, replacement=True, generator=gen)
        alive = torch.ones(n, dtype=torch.bool)
        ret = torch.zeros(n, dtype=torch.float64)
        disc = torch.ones(n, dtype=torch.float64)
        length = torch.zeros(n, dtype=torch.long)
        states = [s]
        deterministic = bool(((policy == 0) | (policy == 1)).all())
        act = policy.argmax(-1)
        pcum = pr.cumsum(-1)
        for _ in range(horizon):
            if deterministic:
                a = act[s]
            else:
                a = torch.multinomial(policy[s], 1, generator=gen).view(-1)
            j = _inverse_cdf(pcum[s, a], gen)
            s2 = ns[s, a, j]
            r = rw[s, a] + self.terminal_reward[s2] * ~self.terminal[s]
            ret += torch.where(alive, disc * r, 0.0)
            disc *= gamma
            length += alive.long()
            alive = alive & ~self.terminal[s2]
            s = s2
            states.append(s)
            if not alive.any():
                break
        return {
            "return": ret,
            "states": torch.stack(states, 0),
            "length": length,
            "fall": self.fall_states[s],
            "success": self.success_states[s],
        }

    def evaluate(
        self,
        policy: Any,
        gamma: float,
        episodes: int = 20_000,
        seed: int = 0,
        *,
        alpha: float = 0.1,
        horizon: int | None = None,
    ) -> dict[str, float]:
        r"""Exact and Monte-Carlo scores of ``policy`` over episodes of at most ``horizon`` steps.

        Exact (``horizon`` backward recursions of the policy's Markov chain): ``fall`` and
        ``success`` (probability of ending in ``fall_states`` / ``success_states`` within the
        horizon), ``mean_return`` (mean discounted return from ``start``), ``nested_value``
        (the policy's own nested CVaR_alpha value, infinite horizon, deterministic policies
        only, else NaN). Monte-Carlo with ``episodes`` vectorised episodes from ``seed``:
        ``cvar_return`` (the *static* CVaR_alpha of the discounted return, lower tail: the
        mean of the worst ``alpha`` fraction of episodes), and ``mc_mean_return``,
        ``mc_fall``, ``mc_success``, ``mean_length`` as cross-checks.

        Args:
            policy: see :meth:`policy_matrix`.
            gamma: discount per step in ``[0, 1)``.
            episodes, seed: the Monte-Carlo sample.
            alpha: the CVaR level of ``cvar_return`` and ``nested_value``.
            horizon: steps per episode (default ``info["horizon"]``, else 1000).
        """
        gamma, alpha = check_gamma(gamma), check_alpha(alpha)
        pi = self.policy_matrix(policy)
        H = self._horizon(horizon)
        ns, pr, rw = self._absorbing()
        live = ~self.terminal
        r_pi = (pi * rw).sum(-1)  # [S]
        entry = self.terminal_reward
        # columns: discounted return, P(fall), P(success) within the remaining steps
        X = torch.zeros(self.num_states, 3, dtype=torch.float64)
        at_end = torch.stack(
            (entry, self.fall_states.double(), self.success_states.double()), -1
        )  # what entering a terminal state contributes
        scale = torch.tensor([gamma, 1.0, 1.0], dtype=torch.float64)
        w = (pi.unsqueeze(-1) * pr).reshape(self.num_states, -1, 1)  # [S, A*B, 1]
        flat = ns.reshape(self.num_states, -1)
        base = torch.stack((r_pi, torch.zeros_like(r_pi), torch.zeros_like(r_pi)), -1)
        for _ in range(H):
            nxt = torch.where(live.unsqueeze(-1), X * scale, at_end)[flat]  # [S, A*B, 3]
            X = torch.where(live.unsqueeze(-1), base + (w * nxt).sum(1), 0.0)
        V, fall, succ = X.unbind(-1)
        sim = self._simulate(pi, episodes, seed, H, gamma)
        deterministic = bool(((pi == 0) | (pi == 1)).all())
        nested = float("nan")
        if deterministic:  # the policy's own nested value: the operator restricted to it
            op = self.operator(gamma, alpha)
            act = pi.argmax(-1).view(-1, 1, 1).expand(-1, 1, op.num_successors)
            sub = CVaRBellmanOperator(
                (op.next_states.gather(1, act), op.probs.gather(1, act)),
                op.cost.gather(1, act[:, :, 0]),
                gamma,
                alpha,
            )
            Vn = value_iteration(sub, tol=1e-10, max_iters=100_000).value
            nested = float((self.start * -Vn).sum())
        ret = sim["return"]
        return {
            "fall": float((self.start * fall).sum()),
            "success": float((self.start * succ).sum()),
            "mean_return": float((self.start * V).sum()),
            "cvar_return": float(cvar(ret, alpha, tail="lower")),
            "nested_value": nested,
            "mc_mean_return": float(ret.mean()),
            "mc_fall": float(sim["fall"].double().mean()),
            "mc_success": float(sim["success"].double().mean()),
            "mean_length": float(sim["length"].double().mean()),
            "episodes": float(episodes),
            "horizon": float(H),
        }

    def rollout_paths(
        self, policy: Any, episodes: int = 16, seed: int = 0, horizon: int | None = None
    ) -> list[list[int]]:
        """Sampled state sequences (start to the terminal state or the horizon) of ``policy``."""
        pi = self.policy_matrix(policy)
        H = self._horizon(horizon)
        sim = self._simulate(pi, episodes, seed, H, 0.0)
        states, length = sim["states"], sim["length"]
        return [states[: int(length[i]) + 1, i].tolist() for i in range(episodes)]

    def most_likely_path(self, policy: Any, horizon: int | None = None) -> list[int]:
        """From the most likely start state, follow the most likely action and the most likely
        successor (first on ties) until a terminal state, a repeated state or the horizon."""
        pi = self.policy_matrix(policy)
        H = self._horizon(horizon)
        s = int(self.start.argmax())
        path, seen = [s], {s}
        for _ in range(H):
            if self.terminal[s]:
                break
            a = int(pi[s].argmax())
            s = int(self.next_states[s, a, int(self.probs[s, a].argmax())])
            path.append(s)
            if s in seen:
                break
            seen.add(s)
        return path


def lattice_goal_and_start(
    xy: torch.Tensor, goal: tuple[float, float], goal_radius: float, start: tuple[float, float]
) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Plan distance to the goal ``[C]``, the goal cells ``[C]`` bool, the start cell of a lattice.

    ``xy`` ``[C, 2]`` are the cell centres; a cell is a goal cell when its centre lies within
    ``goal_radius`` of ``goal``; the start cell is the cell nearest ``start``.

    Raises:
        ValueError: no cell centre lies within ``goal_radius``, or the start cell is a goal cell.
    """
    gx, gy = goal
    dist = torch.hypot(xy[:, 0] - gx, xy[:, 1] - gy)
    is_goal = dist < goal_radius
    if not is_goal.any():
        raise ValueError(
            f"no cell centre lies within goal_radius={goal_radius} of goal={goal}; use a "
            "smaller cell or a larger goal_radius."
        )
    sx, sy = start
    start_cell = int(torch.hypot(xy[:, 0] - sx, xy[:, 1] - sy).argmin())
    if is_goal[start_cell]:
        raise ValueError("the start cell lies inside the goal radius; move start or goal.")
    return dist, is_goal, start_cell


def lattice_fall_mdp(
    xy: torch.Tensor,
    target: torch.Tensor,
    p_fall: torch.Tensor,
    reward: torch.Tensor,
    is_goal: torch.Tensor,
    start_cell: int,
    goal: tuple[float, float],
    *,
    goal_bonus: float,
    fall_penalty: float,
    info: dict[str, Any],
    pad_fill: dict[str, float] | None = None,
) -> TabularMDP:
    """The :class:`TabularMDP` of a lattice where every move either arrives or falls.

    ``C`` cells plus one absorbing *fallen* state ``C``: action ``a`` in cell ``c`` goes to
    ``target[c, a]`` with probability ``1 - p_fall[c, a]`` and to the fallen state otherwise,
    earning ``reward[c, a]``. Goal cells and the fallen state are terminal, with entry rewards
    ``goal_bonus`` and ``-fall_penalty``. Features are ``(x, y, gx - x, gy - y)``.
    ``info`` entries that are ``[C, A]`` tensors are padded to ``[C + 1, A]`` (fill ``0``, or
    ``pad_fill[name]``); ``info`` also gets ``"xy"`` (``[C + 1, 2]``, NaN for the fallen state)
    and ``"start_cell"``.

    Args:
        xy: ``[C, 2]`` cell centres; target: ``[C, A]`` long; p_fall, reward: ``[C, A]``;
        is_goal: ``[C]`` bool; start_cell: the start; goal: the goal point.
    """
    C, A = target.shape
    S, fallen, f64 = C + 1, C, torch.float64
    ns = torch.empty(S, A, 2, dtype=torch.long)
    pr = torch.zeros(S, A, 2, dtype=f64)
    ns[:C, :, 0], ns[:C, :, 1] = target, fallen
    pr[:C, :, 0], pr[:C, :, 1] = 1.0 - p_fall, p_fall
    ns[C] = fallen
    pr[C, :, 0] = 1.0
    rew = torch.zeros(S, A, dtype=f64)
    rew[:C] = reward
    terminal = torch.cat((is_goal, torch.ones(1, dtype=torch.bool)))
    start = torch.zeros(S, dtype=f64)
    start[start_cell] = 1.0
    entry = torch.zeros(S, dtype=f64)
    entry[:C] = torch.where(is_goal, float(goal_bonus), 0.0)
    entry[C] = -float(fall_penalty)
    full_xy = torch.full((S, 2), float("nan"), dtype=f64)
    full_xy[:C] = xy
    gx, gy = goal
    x0, y0 = xy[:, 0], xy[:, 1]
    features = torch.zeros(S, 4, dtype=torch.float32)
    features[:C] = torch.stack((x0, y0, gx - x0, gy - y0), -1).float()
    fills = pad_fill or {}

    def pad(name: str, v: Any) -> Any:
        if not (isinstance(v, torch.Tensor) and v.shape == (C, A)):
            return v
        out = torch.full((S, A), fills.get(name, 0.0), dtype=v.dtype)
        out[:C] = v
        return out

    return TabularMDP(
        next_states=ns,
        probs=pr,
        reward=rew,
        terminal=terminal,
        start=start,
        terminal_reward=entry,
        success_states=torch.cat((is_goal, torch.zeros(1, dtype=torch.bool))),
        fall_states=[fallen],
        features=features,
        info={
            "xy": full_xy,
            "start_cell": start_cell,
            **{k: pad(k, v) for k, v in info.items()},
        },
    )


def three_state_example(
    slip: float = 0.05,
    risky_reward: float = 10.0,
    safe_reward: float = 8.0,
    step_reward: float = -0.01,
) -> TabularMDP:
    r"""The one-decision example that separates the nested CVaR from the mean.

    States: ``0`` start, ``1`` = s1 (terminal, success, entry reward ``risky_reward``),
    ``2`` = s2 (terminal, success, entry reward ``safe_reward``), ``3`` = slipped (terminal,
    fall, entry reward 0). At ``s0`` both actions pay ``step_reward`` (a small control cost);
    action ``0`` (*risky*) reaches s1 with probability ``1 - slip``, else slips;
    action ``1`` (*safe*) reaches s2. Every episode lasts one step, so the values do not
    depend on ``gamma``: with the defaults

    ==========  ===================  ==================================
    action      mean (alpha = 1)     nested CVaR_0.1 (alpha = 0.1)
    ==========  ===================  ==================================
    risky       9.49                 4.99 (= -0.01 + (0.05*0 + 0.05*10) / 0.1)
    safe        7.99                 7.99
    ==========  ===================  ==================================

    (``mdp.solve(gamma, alpha).q_values[0]`` negated, any ``gamma`` in ``(0, 1)``).
    Features are one-hot. ``info["actions"] = ("risky", "safe")``.
    """
    if not (0.0 <= slip <= 1.0):
        raise ValueError(f"slip must be a probability in [0, 1], got slip={slip!r}.")
    ns = torch.tensor([[[1, 3], [2, 2]], [[1, 1]] * 2, [[2, 2]] * 2, [[3, 3]] * 2])
    pr = torch.tensor(
        [[[1.0 - slip, slip], [1.0, 0.0]], [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2],
        dtype=torch.float64,
    )
    reward = torch.zeros(4, 2, dtype=torch.float64)
    reward[0] = step_reward
    return TabularMDP(
        next_states=ns,
        probs=pr,
        reward=reward,
        terminal=[1, 2, 3],
        start=torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64),
        terminal_reward=torch.tensor([0.0, risky_reward, safe_reward, 0.0], dtype=torch.float64),
        success_states=[1, 2],
        fall_states=[3],
        info={"actions": ("risky", "safe"), "horizon": 1},
    )


def corridor(
    length: int = 10,
    hazard: float = 0.01,
    side_penalty: float = 0.5,
    step_reward: float = 1.0,
    goal_bonus: float = 0.0,
) -> TabularMDP:
    r"""A hazardous corridor against a safe side path worth ``side_penalty`` less.

    States: ``0`` the fork; ``1..length`` the corridor cells (``1`` is its entry);
    ``length+1..2 length`` the side-path cells; ``2 length + 1`` the goal (terminal, success,
    entry reward ``goal_bonus``); ``2 length + 2`` fallen (terminal, fall, entry reward 0).
    At the fork action ``0`` enters the corridor, action ``1`` the side path, and pays
    ``-side_penalty`` (both pay ``step_reward``). In a corridor cell either action moves on
    with ``step_reward`` and falls with probability ``hazard`` (the move's reward is paid,
    then the episode ends); side cells move on safely. Both paths take ``length + 1`` steps
    to the goal. Features are one-hot; ``info["actions"] = ("corridor", "side")``.

    Exact values with the defaults (``gamma = 0.99``; ``mdp.solve``; the fork's action
    values; the entry is state 1):

    ===================  ============  ============  ==============
    alpha                corridor      side          V(entry)
    ===================  ============  ============  ==============
    1 (mean)             10.0589       9.9662        9.1504
    0.1 (nested CVaR)    7.2185        9.9662        6.2813
    ===================  ============  ============  ==============

    so the mean optimum takes the corridor and the nested CVaR_0.1 optimum the side path.
    Without the hazard ``V(entry)`` is 9.5618: each corridor step multiplies the nested
    CVaR_0.1 of the continuation by 0.9 (``CVaR_0.1`` of ``{0 w.p. 0.01, V w.p. 0.99}`` is
    ``0.9 V``), so the hazard takes 34% off the entry value. P(fall) of the corridor is
    ``1 - 0.99^10 = 0.0956``.
    """
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise ValueError(f"length must be an int >= 1, got length={length!r}.")
    if not (0.0 <= hazard <= 1.0):
        raise ValueError(f"hazard must be a probability in [0, 1], got hazard={hazard!r}.")
    L = length
    S = 2 * L + 3
    goal, fallen = 2 * L + 1, 2 * L + 2
    ns = torch.zeros(S, 2, 2, dtype=torch.long)
    pr = torch.zeros(S, 2, 2, dtype=torch.float64)
    reward = torch.full((S, 2), float(step_reward), dtype=torch.float64)
    ns[0, 0, :], ns[0, 1, :] = 1, L + 1
    pr[0, :, 0] = 1.0
    reward[0, 1] -= side_penalty
    for i in range(1, L + 1):
        nxt = i + 1 if i < L else goal
        ns[i, :, 0], ns[i, :, 1] = nxt, fallen
        pr[i, :, 0], pr[i, :, 1] = 1.0 - hazard, hazard
        j = L + i
        ns[j, :, :] = j + 1 if i < L else goal
        pr[j, :, 0] = 1.0
    for t in (goal, fallen):
        ns[t] = t
        pr[t, :, 0] = 1.0
        reward[t] = 0.0
    start = torch.zeros(S, dtype=torch.float64)
    start[0] = 1.0
    entry = torch.zeros(S, dtype=torch.float64)
    entry[goal] = goal_bonus
    return TabularMDP(
        next_states=ns,
        probs=pr,
        reward=reward,
        terminal=[goal, fallen],
        start=start,
        terminal_reward=entry,
        success_states=[goal],
        fall_states=[fallen],
        info={"actions": ("corridor", "side"), "entry": 1, "horizon": 4 * L},
    )
