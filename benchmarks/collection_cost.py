"""What a 2,048-frame collection of the training env costs, by part (SlopedHopper-12).

The overlapped default path's iteration is bound by its collection
(docs/bench_train_overlapped.md), so this times the collection's parts in one process, one
torch thread, each arm's median over ``rounds`` batches after a warm-up, the arms
interleaved round by round so that the machine's load hits them alike:

* ``collector``: a TorchRL ``Collector`` batch of the recipe's training env (8 sims, the
  transforms of ``graph.make_env_factory``, the task's observation normalisation) with the
  recipe's actor;
* ``collector, VecNormV2's own ops``: the same with the observation normaliser's update and
  normalisation as TorchRL's ``VecNormV2`` writes them (TensorDict operations), the code
  before the per-leaf version of ``graph._StepVecNorm``;
* ``base env``: the batched sims alone (``env.base_env``), random actions, 256 steps;
* ``actor``: the policy's forward alone, 256 calls on a batch of 8.

``python benchmarks/collection_cost.py [rounds] [method]``; writes
docs/bench_collection_cost.md.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def _collector(method: str, vecnorm_ops: bool):
    from torchrl.collectors import Collector
    from torchrl.envs import VecNormV2

    from firl_torchrl.recipes import compose, graph
    from firl_torchrl.recipes.train import build_modules

    cfg = compose([f"method={method}", "task=SlopedHopper-12", "progress=false"])
    env = graph.make_env_factory(cfg, 0, obs_norm=graph.make_obs_norm(cfg))()
    if vecnorm_ops:
        for t in env.transform:
            if isinstance(t, graph._StepVecNorm):
                t._stateful_update = VecNormV2._stateful_update.__get__(t)
                t._stateful_norm = VecNormV2._stateful_norm.__get__(t)
    actor = build_modules(cfg, 0)[0]
    col = Collector(
        env, actor, frames_per_batch=2048, total_frames=-1, auto_register_policy_transforms=False
    )
    it = iter(col)
    next(it)  # warm-up
    return env, actor, it


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main(rounds: int = 5, method: str = "firl") -> None:
    from torchrl.envs.utils import step_mdp

    torch.set_num_threads(1)
    fast_env, actor, fast = _collector(method, vecnorm_ops=False)
    _, _, slow = _collector(method, vecnorm_ops=True)
    base = fast_env.base_env
    n_act = fast_env.action_spec.shape[-1]
    td_actor = fast_env.reset()

    def base_steps():
        td = base.reset()
        for _ in range(256):
            td["action"] = torch.rand(8, n_act) * 2 - 1
            td = step_mdp(base.step(td))

    def actor_calls():
        with torch.no_grad():
            for _ in range(256):
                actor(td_actor)

    arms = {
        "collector (per-leaf VecNorm, the recipe)": lambda: next(fast),
        "collector, VecNormV2's own ops": lambda: next(slow),
        "base env, 256 steps of 8 sims": base_steps,
        "actor, 256 calls of 8": actor_calls,
    }
    times: dict[str, list[float]] = {k: [] for k in arms}
    load0 = os.getloadavg()
    for r in range(rounds):
        order = list(arms) if r % 2 == 0 else list(arms)[::-1]
        for k in order:
            times[k].append(_time(arms[k]))
        print(
            f"round {r + 1}/{rounds}: " + ", ".join(f"{times[k][-1]:.3f}" for k in arms), flush=True
        )
    load1 = os.getloadavg()
    med = {k: statistics.median(v) for k, v in times.items()}
    ref = med["collector, VecNormV2's own ops"]
    rows = [f"| {k} | {1e3 * med[k]:.0f} | {med[k] / ref:.2f} |" for k in arms]
    text = (
        "# What a collection costs, by part (SlopedHopper-12)\n\n"
        f"`python benchmarks/collection_cost.py {rounds} {method}`: the `{method}` recipe's "
        "training env (8 sims and its transforms, observation normalisation on), one process, "
        f"one torch thread; medians of {rounds} rounds, the arms interleaved (order reversed "
        "every other round). Load average (1, 5, 15 min; two shared cores) "
        f"{', '.join(f'{v:.2f}' for v in load0)} at the start and "
        f"{', '.join(f'{v:.2f}' for v in load1)} at the end.\n\n"
        "| part | ms per 2,048 frames | / the collector before |\n| --- | ---: | ---: |\n"
        + "\n".join(rows)
        + "\n\nThe collector's time beyond the sims and the actor is TorchRL's and the "
        "transforms' Python: the kinematics, the Finsler cost, the step counter, the task's "
        "progress, the energy meter, the observation normaliser and the collector's own "
        "TensorDict work.\n"
    )
    print(text)
    (ROOT / "docs" / "bench_collection_cost.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5, sys.argv[2] if len(sys.argv) > 2 else "firl")
