r"""``EnergyMeter``: per-episode energy, distance, peak impact, Finsler cost and length.

The same definitions for every task (shared/DESIGN.md, "Definitions the evaluation uses"),
computed from the ``("physics", ...)`` keys that
:class:`~firl_torchrl.transforms.MujocoKinematics` (``extras=True``) or
:class:`~firl_torchrl.envs.directional.DirectionalTerrain` write. With ``t = 1..T`` the steps
of the episode so far (values read from the post-step ``"next"`` data), ``dt`` the control
step:

* ``("episode", "energy")`` ``= sum_t POWER_t * dt`` (J), ``POWER = sum_j |tau_j qvel_j|``;
* ``("episode", "distance")`` ``= (p_T - p_0) . f`` (m): the displacement of ``ROOT_POS``
  since the reset, projected onto the unit "forward along the slope" vector ``f``. With
  ``forward="slope"`` (default) ``f = unit(e_x - (e_x . n_0) n_0)``, the world ``+x`` axis
  projected into the terrain's tangent plane at the reset (``n_0`` = ``NORMAL`` at reset): up
  the slope for the sloped MuJoCo walkers (floor tilted about ``y``), across it for
  DirectionalTerrain. A 3-vector ``forward`` fixes ``f`` (normalised) instead, which is what
  to use when the reported normal carries perception noise;
* ``("episode", "peak_contact_force")`` ``= max(0, max_t CONTACT_FORCE_t)`` (N);
* ``("episode", "finsler_cost")`` ``= sum_t finsler_cost_t * dt``, when ``"finsler_cost"`` is
  present (put :class:`~firl_torchrl.transforms.FinslerTransform` before the meter);
* ``("episode", "length")`` ``= T`` (int64).

All are ``[..., 1]`` and zero at reset; ``quantities=`` picks a subset (a training loop that
logs only the cost and the impact meters only those). The meter is stateless: the running
values travel in the TensorDict (declared in the observation *and* state specs, like
TorchRL's :class:`~torchrl.envs.transforms.RewardSum`), so per-env partial resets
(``"_reset"`` masks), :class:`~torchrl.envs.SerialEnv` / :class:`~torchrl.envs.ParallelEnv`
(inside or around them) and collectors all work; ``("episode", "start_pos")`` and
``("episode", "forward")`` (``[..., 3]``) carry ``p_0`` and ``f``. ``forward()`` on stored
data recomputes every quantity offline along the last (time) dimension.

``dt`` is a constructor argument, or (``dt=None``) read from the env the meter is appended
to: ``base_env.dt`` (DirectionalTerrain, our batched MuJoCo envs), a gymnasium env's
``unwrapped.dt`` (``GymEnv``), or dm_control's ``control_timestep()`` (``DMControlEnv``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, Transform

from firl_torchrl import keys
from firl_torchrl._compat import wrapped_env
from firl_torchrl.keys import (  # re-exported here
    EPISODE,
    EPISODE_DISTANCE,
    EPISODE_ENERGY,
    EPISODE_FINSLER,
    EPISODE_LENGTH,
    EPISODE_PEAK_FORCE,
)

__all__ = [
    "EnergyMeter",
    "EPISODE",
    "EPISODE_ENERGY",
    "EPISODE_DISTANCE",
    "EPISODE_PEAK_FORCE",
    "EPISODE_FINSLER",
    "EPISODE_LENGTH",
    "env_dt",
]

_START_POS = keys.EPISODE_START_POS
_FORWARD = keys.EPISODE_FORWARD
#: what the meter can accumulate besides the Finsler cost, and their keys
QUANTITIES = ("energy", "distance", "peak_contact_force", "length")
_QUANTITY_KEYS = dict(
    zip(QUANTITIES, (EPISODE_ENERGY, EPISODE_DISTANCE, EPISODE_PEAK_FORCE, EPISODE_LENGTH))
)


def env_dt(env: EnvBase) -> float:
    """The control step (s) of ``env``'s base env.

    Looks for, in order: a numeric ``dt`` attribute (DirectionalTerrain, envs of this
    package), a gymnasium env's ``unwrapped.dt`` (torchrl ``GymEnv``), dm_control's
    ``control_timestep()`` (torchrl ``DMControlEnv``).

    Raises:
        ValueError: when none is found, asking for ``dt=`` explicitly.
    """
    base = getattr(env, "base_env", env)
    dt = getattr(base, "dt", None)
    if isinstance(dt, (int, float)) and not isinstance(dt, bool):
        return float(dt)
    inner = wrapped_env(base)
    unwrapped = getattr(inner, "unwrapped", None)
    dt = getattr(unwrapped, "dt", None)
    if isinstance(dt, (int, float)):
        return float(dt)
    control_timestep = getattr(inner, "control_timestep", None)
    if callable(control_timestep):
        return float(control_timestep())
    raise ValueError(
        f"could not read the control step dt from {type(base).__name__} (no `dt` attribute, "
        "no gymnasium `unwrapped.dt`, no dm_control `control_timestep()`); pass "
        "EnergyMeter(dt=<seconds per env step>)."
    )


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp_min(1e-12)


def slope_forward(normal: torch.Tensor) -> torch.Tensor:
    """``unit(e_x - (e_x . n) n)``: world ``+x`` projected into the tangent plane, ``[..., 3]``."""
    e_x = torch.zeros_like(normal)
    e_x[..., 0] = 1.0
    f = e_x - normal[..., :1] * normal
    norm = torch.linalg.vector_norm(f, dim=-1, keepdim=True)
    if (norm < 1e-6).any():
        raise ValueError(
            "the terrain normal is parallel to the world x axis, so 'forward along the slope' "
            "is undefined: pass EnergyMeter(forward=<a world-frame 3-vector>)."
        )
    return f / norm


class EnergyMeter(Transform):
    r"""Accumulates the per-episode evaluation quantities (see the module docstring).

    Args:
        dt: control step in seconds; ``None`` reads it from the parent env (:func:`env_dt`).
        forward: ``"slope"`` or a world-frame 3-vector (see ``("episode", "distance")``).
        finsler: accumulate ``finsler_cost``: ``True``, ``False``, or ``None`` (auto: when the
            env's observation spec, or the data for a parentless meter, holds it).
        quantities: which of ``"energy"``, ``"distance"``, ``"peak_contact_force"`` and
            ``"length"`` to accumulate (default: all). Each costs a few TensorDict leaves per
            step, so a training loop that logs only some of them should ask for those only;
            the in-keys shrink with them (``POWER`` for energy, ``CONTACT_FORCE`` for the peak,
            ``ROOT_POS`` / ``NORMAL`` for the distance).
        power_key, contact_key, root_pos_key, normal_key, finsler_key: the in-keys.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from firl_torchrl.envs.directional import DirectionalTerrain
        >>> from firl_torchrl.transforms.energy import EnergyMeter
        >>> env = TransformedEnv(DirectionalTerrain(num_envs=4, seed=0), EnergyMeter())
        >>> td = env.rollout(10)
        >>> td["next", "episode", "length"][:, -1].squeeze(-1)
        tensor([10, 10, 10, 10])
        >>> bool((td["next", "episode", "energy"] >= 0).all())
        True
    """

    def __init__(
        self,
        dt: float | None = None,
        forward: str | Sequence[float] = "slope",
        finsler: bool | None = None,
        *,
        quantities: Sequence[str] = QUANTITIES,
        power_key: NestedKey = keys.POWER,
        contact_key: NestedKey = keys.CONTACT_FORCE,
        root_pos_key: NestedKey = keys.ROOT_POS,
        normal_key: NestedKey = keys.NORMAL,
        finsler_key: NestedKey = keys.FINSLER_COST,
    ) -> None:
        if dt is not None and not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds or None, got dt={dt!r}.")
        if isinstance(forward, str):
            if forward != "slope":
                raise ValueError(
                    f"forward must be 'slope' or a world-frame 3-vector, got forward={forward!r}."
                )
            forward_vec = None
        else:
            forward_vec = torch.as_tensor(forward, dtype=torch.float32)
            if forward_vec.shape != (3,) or not torch.isfinite(forward_vec).all():
                raise ValueError(
                    f"forward must be a finite 3-vector (world frame), got forward={forward!r}."
                )
            if forward_vec.norm() < 1e-6:
                raise ValueError("forward must be a non-zero 3-vector, got a zero vector.")
            forward_vec = forward_vec / forward_vec.norm()
        if finsler not in (True, False, None):
            raise ValueError(f"finsler must be True, False or None (auto), got {finsler!r}.")
        if isinstance(quantities, str) or not set(quantities) <= set(QUANTITIES):
            raise ValueError(
                f"quantities must be a sequence of names from {QUANTITIES}, got "
                f"quantities={quantities!r}."
            )
        self.quantities = tuple(q for q in QUANTITIES if q in quantities)
        self.power_key, self.contact_key = power_key, contact_key
        self.root_pos_key, self.normal_key = root_pos_key, normal_key
        self.finsler_key = finsler_key
        wanted = set(self.quantities)
        in_keys = [power_key] if "energy" in wanted else []
        in_keys += [contact_key] if "peak_contact_force" in wanted else []
        if "distance" in wanted:
            in_keys += [root_pos_key] if forward_vec is not None else [root_pos_key, normal_key]
        super().__init__(
            in_keys=in_keys,
            out_keys=self._out_keys_for(bool(finsler)),
        )
        self._dt = None if dt is None else float(dt)
        self.forward_mode = "slope" if forward_vec is None else "fixed"
        self.register_buffer(
            "forward_vector", forward_vec if forward_vec is not None else torch.zeros(3)
        )
        self.finsler = finsler

    # -- configuration -------------------------------------------------------------------
    def _out_keys_for(self, with_finsler: bool) -> list:
        out = [_QUANTITY_KEYS[q] for q in self.quantities]
        return [*out, EPISODE_FINSLER] if with_finsler else out

    @property
    def dt(self) -> float:
        """The control step (s): the constructor's, else read from the parent env."""
        if self._dt is None:
            parent = self.parent
            if parent is None:
                raise ValueError(
                    "EnergyMeter(dt=None) reads dt from the env it is appended to, but it has "
                    "no parent env: pass EnergyMeter(dt=<seconds per env step>)."
                )
            self._dt = env_dt(parent)
        return self._dt

    def _with_finsler(self, td: TensorDictBase | None = None) -> bool:
        if self.finsler is not None:
            return self.finsler
        cached = self.__dict__.get("_finsler_auto")
        if cached is not None:
            return cached
        if td is not None:
            return td.get(self.finsler_key, None) is not None
        return False

    def _require(self, td: TensorDictBase, key: NestedKey) -> torch.Tensor:
        value = td.get(key, None)
        if value is None:
            raise KeyError(
                f"EnergyMeter needs {key!r}, missing from the data. The physics keys come from "
                "firl_torchrl.MujocoKinematics(extras=True) (inside each worker env) or from an "
                "env that writes them (DirectionalTerrain); finsler_cost from FinslerTransform "
                "placed before the meter (or pass finsler=False)."
            )
        return value

    def _forward_dir(self, td: TensorDictBase) -> torch.Tensor:
        pos = self._require(td, self.root_pos_key)
        if self.forward_mode == "fixed":
            return self.forward_vector.to(pos).expand_as(pos).clone()
        return slope_forward(self._require(td, self.normal_key).to(pos.dtype))

    # -- TorchRL API --------------------------------------------------------------------
    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        reset = None if tensordict is None else tensordict.get("_reset", None)
        device = tensordict_reset.device
        zeros = torch.zeros((*batch, 1), dtype=torch.float32, device=device)
        values = {_QUANTITY_KEYS[q]: zeros for q in self.quantities}
        if "length" in self.quantities:
            values[EPISODE_LENGTH] = torch.zeros((*batch, 1), dtype=torch.int64, device=device)
        if "distance" in self.quantities:
            pos = self._require(tensordict_reset, self.root_pos_key).to(torch.float32)
            values[_START_POS] = pos
            values[_FORWARD] = self._forward_dir(tensordict_reset).to(torch.float32)
        if self._with_finsler(tensordict_reset):
            values[EPISODE_FINSLER] = zeros
        if reset is not None and not reset.all():
            # keep the running values of the envs that are not reset (when given)
            mask = reset.reshape(*batch, 1)
            for key, fresh in values.items():
                prev = tensordict.get(key, None)
                if prev is not None:
                    values[key] = torch.where(mask, fresh, prev)
        for key, value in values.items():
            tensordict_reset.set(key, value.clone() if value is zeros else value)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        dt = self.dt
        prev = tensordict.get(EPISODE, None)
        if prev is None:
            raise KeyError(
                "EnergyMeter found no ('episode', ...) running values in the step's input: "
                "reset the env (env.reset()) before stepping it."
            )
        wanted = self.quantities
        if "energy" in wanted:
            power = self._require(next_tensordict, self.power_key).to(torch.float32)
            next_tensordict.set(EPISODE_ENERGY, tensordict.get(EPISODE_ENERGY) + power * dt)
        if "distance" in wanted:
            pos = self._require(next_tensordict, self.root_pos_key).to(torch.float32)
            start, fwd = tensordict.get(_START_POS), tensordict.get(_FORWARD)
            next_tensordict.set(EPISODE_DISTANCE, ((pos - start) * fwd).sum(-1, keepdim=True))
            next_tensordict.set(_START_POS, start)
            next_tensordict.set(_FORWARD, fwd)
        if "peak_contact_force" in wanted:
            contact = self._require(next_tensordict, self.contact_key).to(torch.float32)
            next_tensordict.set(
                EPISODE_PEAK_FORCE, torch.maximum(tensordict.get(EPISODE_PEAK_FORCE), contact)
            )
        if "length" in wanted:
            next_tensordict.set(EPISODE_LENGTH, tensordict.get(EPISODE_LENGTH) + 1)
        if self._with_finsler(next_tensordict):
            cost = self._require(next_tensordict, self.finsler_key).to(torch.float32)
            previous = tensordict.get(EPISODE_FINSLER, None)
            if previous is None:
                previous = torch.zeros_like(cost)
            next_tensordict.set(EPISODE_FINSLER, previous + cost * dt)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Recompute the episode quantities offline on a stored trajectory.

        ``tensordict`` is ``[..., T]`` with time last (a rollout or a collector batch): the
        root holds the state at each step's start (``ROOT_POS``, and ``NORMAL`` for
        ``forward="slope"``), ``"next"`` the post-step physics keys and ``("next", "done")``.
        An episode starts at ``t = 0`` and after every ``done``. Writes the ``("next",
        "episode", ...)`` entries the online meter would have written.
        """
        nxt = tensordict.get("next", None)
        if nxt is None or tensordict.ndim == 0:
            raise ValueError(
                "EnergyMeter.forward needs a trajectory: a TensorDict of shape [..., T] (time "
                "last) with a 'next' entry, such as env.rollout(...) or a collector batch."
            )
        dt = self.dt
        wanted = self.quantities
        done = self._require(nxt, "done")
        batch, t_len = tensordict.shape[:-1], tensordict.shape[-1]
        zeros = torch.zeros((*batch, 1), dtype=torch.float32, device=done.device)
        length = torch.zeros((*batch, 1), dtype=torch.int64, device=done.device)
        # per-step increments (added) and per-step values (maxed) of the chosen quantities
        sums, maxes = {}, {}
        if "energy" in wanted:
            sums[EPISODE_ENERGY] = self._require(nxt, self.power_key).to(torch.float32) * dt
        if self._with_finsler(nxt):
            sums[EPISODE_FINSLER] = self._require(nxt, self.finsler_key).to(torch.float32) * dt
        if "peak_contact_force" in wanted:
            maxes[EPISODE_PEAK_FORCE] = self._require(nxt, self.contact_key).to(torch.float32)
        if "distance" in wanted:
            pos_next = self._require(nxt, self.root_pos_key).to(torch.float32)
            pos_root = self._require(tensordict, self.root_pos_key).to(torch.float32)
            fwd_root = self._forward_dir(tensordict).to(torch.float32)
            start, fwd = pos_root[..., 0, :], fwd_root[..., 0, :]
        running = {key: zeros for key in (*sums, *maxes)}
        outs = {key: [] for key in (*running, EPISODE_DISTANCE, EPISODE_LENGTH)}
        for t in range(t_len):
            if t > 0:  # an episode starts after every done
                new = done[..., t - 1, :]
                running = {key: torch.where(new, 0.0, v) for key, v in running.items()}
                length = torch.where(new, 0, length)
                if "distance" in wanted:
                    start = torch.where(new, pos_root[..., t, :], start)
                    fwd = torch.where(new, fwd_root[..., t, :], fwd)
            for key, inc in sums.items():
                running[key] = running[key] + inc[..., t, :]
            for key, value in maxes.items():
                running[key] = torch.maximum(running[key], value[..., t, :])
            length = length + 1
            for key, value in running.items():
                outs[key].append(value)
            if "length" in wanted:
                outs[EPISODE_LENGTH].append(length)
            if "distance" in wanted:
                outs[EPISODE_DISTANCE].append(
                    ((pos_next[..., t, :] - start) * fwd).sum(-1, keepdim=True)
                )
        for key, values in outs.items():
            if values:
                nxt.set(key, torch.stack(values, -2))
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    # -- specs --------------------------------------------------------------------------
    def _episode_spec(self, shape: torch.Size, device, with_finsler: bool) -> Composite:
        def box(n: int, dtype=torch.float32) -> Unbounded:
            return Unbounded(shape=(*shape, n), dtype=dtype, device=device)

        entries = {
            q: box(1, torch.int64 if q == "length" else torch.float32) for q in self.quantities
        }
        if "distance" in self.quantities:
            entries.update(start_pos=box(3), forward=box(3))
        if with_finsler:
            entries["finsler_cost"] = box(1)
        return Composite(entries, shape=shape, device=device)

    def _resolve_finsler(self, observation_spec: Composite | None = None) -> bool:
        """Whether to accumulate the Finsler cost (auto: is it in the env's observations?)."""
        if self.finsler is not None:
            return self.finsler
        if observation_spec is None:
            parent = self.parent  # the env up to (excluding) this transform
            if parent is None:
                return False
            observation_spec = parent.output_spec["full_observation_spec"]
        found = self.finsler_key in observation_spec.keys(True, True)
        self.__dict__["_finsler_auto"] = found
        self.out_keys = self._out_keys_for(found)
        return found

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        with_finsler = self._resolve_finsler(observation_spec)
        observation_spec[EPISODE] = self._episode_spec(
            observation_spec.shape, observation_spec.device, with_finsler
        )
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        # the running values are state: batched envs forward them to their workers
        state_spec = input_spec["full_state_spec"]
        if state_spec is None:
            state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
        state_spec[EPISODE] = self._episode_spec(
            input_spec.shape, input_spec.device, self._resolve_finsler()
        )
        input_spec["full_state_spec"] = state_spec
        return input_spec

    def __repr__(self) -> str:
        fwd = "slope" if self.forward_mode == "slope" else self.forward_vector.tolist()
        extra = "" if self.quantities == QUANTITIES else f", quantities={self.quantities}"
        return (
            f"{type(self).__name__}(dt={self._dt}, forward={fwd!r}, finsler={self.finsler}{extra})"
        )
