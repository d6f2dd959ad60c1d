"""The update's cost of FiRL's learner and its options, against ppo_finsler's, on one batch.

``python benchmarks/premium_update_cost.py [--split] [rounds] [arm ...]`` collects one 4,096-frame batch
of DirectionalTerrain at the demo PRESET's shape (128 robots x 32 steps) per arm. It then times
the recipe's update on that batch: per epoch the value estimator, then the 8 minibatches of 512
(the recipe's own minibatch step: loss, the non-finite check, backward, gradient clip, Adam
step, the target critic's Polyak step where the method has one, the logged scalars), 4
epochs, with the loss's batch hooks between the estimator and the minibatches as in the
recipe (``head_epochs``, the event memory's store). That is the part of an iteration where
FiRL's learner differs from ppo_finsler's; collection is the same for both and is left out.
One torch thread, one process.
The arms run ``rounds`` times in alternating order; each figure is the median. The ratio is the
first arm's seconds over each arm's (above 1: faster).

``--split`` times the two parts of one epoch apart instead (the value estimator on the whole
batch; the minibatch steps), ``rounds`` epochs per arm after one of warm-up, and prints each
arm's extra seconds per epoch over the first arm's: what a cheaper head would have to remove
to reach a given ratio.

An arm is ``method[:override[:override...]]``, e.g. ``firl:method.loss.event_replay=524288``.
With an event memory the memory is first filled with the batch 4 times, so that every
minibatch replays from it (each update then stores the batch once more, as training does).
``arm:compile=true:optim.fused=true`` times the fast path's update (its compile falls in the
warm-up). The default arms are ppo_finsler, firl and firl's head options.
Timings are ratios within one run: take them through ``cpu-guard`` and write the load beside
them.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import torch
from torchrl.modules import MLP

from firl_torchrl.objectives.hooks import batch_hooks, run_batch_hooks
from firl_torchrl.recipes import graph, speed
from firl_torchrl.recipes.train import _update_epoch, build_modules

sys.path.insert(0, str(Path(__file__).resolve().parent))
from risk_premium_throughput import arm_config  # noqa: E402  (the arm syntax, one place)

DEFAULT_ARMS = (
    "ppo_finsler",
    "firl",
    "firl:method.loss.delay_value=false",
    "firl:method.event_head.num_cells=[32,32]",
    "firl:method.event_head.fourier_features=16",
    "firl:method.event_head.net=shared:method.event_head.fourier_features=0",
    "firl:method.loss.event_replay=524288",
    "firl:method.loss.head_epochs=1",
    "firl:method.loss.head_epochs=2",
)


def _update(arm: str, split: bool = False):
    """A closure that runs one iteration's update of ``arm`` on its own batch (with ``split``:
    one epoch, returning the estimator's and the minibatches' seconds)."""
    cfg = speed.resolve_speed(arm_config(arm, 8192))
    actor, _, loss, advantage = build_modules(cfg, 0)
    collector = graph.make_collector(cfg, actor, 0, total_frames=8192)
    data = next(iter(collector))
    collector.shutdown()
    target = graph.make_target_updater(cfg, loss)
    if hasattr(loss, "target_estimator_kwargs"):  # firl: its plain target module
        target_params = loss.target_estimator_kwargs()
    else:
        target_params = (
            {} if target is None else {"target_params": loss.target_critic_network_params}
        )
    optim = graph.make_optimizer(cfg, loss)
    loss_fn = speed.compile_loss(loss) if cfg.compile else speed.loss_and_total(loss)
    if cfg.compile and hasattr(speed, "compile_estimator"):  # as train() does
        advantage = speed.compile_estimator(advantage)
    if getattr(loss, "event_memory", None) is not None:
        for _ in range(4):
            loss.remember_events(data)
    epochs, mbs = int(cfg.ppo.epochs), int(cfg.ppo.mini_batch_size)
    max_norm = float(cfg.optim.max_grad_norm)
    hooks = batch_hooks(loss)

    def epoch_split() -> tuple[float, float]:
        t0 = time.perf_counter()
        with torch.no_grad():
            advantage(data, **target_params)
        run_batch_hooks(hooks, data, 0)
        t1 = time.perf_counter()
        _update_epoch(data, mbs, loss, optim, max_norm, 1, {}, target, loss_fn)
        return t1 - t0, time.perf_counter() - t1

    if split:
        epoch_split()  # warm-up
        critic = loss.critic_network
        if hasattr(critic, "head"):  # the premium critic: the widths its head reads
            width = critic.num_actions or critic.action_dim
            net = critic.value_net
            epoch_split.head_shape = (
                net[0].in_features,
                net[-1].in_features,
                width,
                data.numel(),
                mbs,
            )
        return epoch_split

    def update() -> None:
        for epoch in range(epochs):
            with torch.no_grad():
                advantage(data, **target_params)
            run_batch_hooks(hooks, data, epoch)
            _update_epoch(data, mbs, loss, optim, max_norm, 1, {}, target, loss_fn)

    update()  # warm-up
    return update


def network_cost(net: torch.nn.Module, width: int, batch: int, mbs: int, rounds: int):
    """Seconds per epoch of one network alone at the recipe's shapes: its forward over the
    ``batch`` (the estimator's pass) and ``batch // mbs`` minibatch steps (forward, a squared
    loss, backward, Adam), medians of ``rounds`` epochs after three of warm-up."""
    optim = torch.optim.Adam(net.parameters(), lr=1e-4)
    x = torch.randn(batch, width)

    def epoch() -> tuple[float, float]:
        t0 = time.perf_counter()
        with torch.no_grad():
            net(x)
        t1 = time.perf_counter()
        for i in range(batch // mbs):
            out = net(x[i * mbs : (i + 1) * mbs])
            optim.zero_grad()
            out.pow(2).mean().backward()
            optim.step()
        return t1 - t0, time.perf_counter() - t1

    for _ in range(3):
        epoch()
    times = [epoch() for _ in range(rounds)]
    return tuple(statistics.median(t[i] for t in times) for i in (0, 1))


def split(rounds: int, arms: tuple[str, ...]) -> None:
    """Print the estimator's and the minibatches' seconds per epoch (medians of ``rounds``)."""
    torch.set_num_threads(1)
    epochs = {arm: _update(arm, split=True) for arm in arms}
    parts: dict[str, list[tuple[float, float]]] = {arm: [] for arm in arms}
    for r in range(rounds):
        for arm in arms if r % 2 == 0 else arms[::-1]:
            parts[arm].append(epochs[arm]())
    med = {arm: tuple(statistics.median(p[i] for p in parts[arm]) for i in (0, 1)) for arm in arms}
    base = sum(med[arms[0]])
    print(
        f"| arm | estimator s/epoch | minibatches s/epoch | total | extra over {arms[0]} | ratio |"
    )
    print("|---|---|---|---|---|---|")
    for arm in arms:
        e, m = med[arm]
        print(
            f"| `{arm}` | {e:.4f} | {m:.4f} | {e + m:.4f} | {e + m - base:+.4f} | {base / (e + m):.2f} |"
        )
    print(f"(0.9x would allow {base / 0.9 - base:.4f} s of extra work per epoch)")
    shape = next((f.head_shape for f in epochs.values() if hasattr(f, "head_shape")), None)
    if shape is None:
        return
    obs, hidden, act, batch, mbs = shape

    nets = {
        f"an MLP [{obs + act} -> {hidden} -> {hidden} -> 3] (one shared head)": (
            MLP(
                in_features=obs + act,
                out_features=3,
                num_cells=[hidden, hidden],
                activation_class=torch.nn.Tanh,
            ),
            obs + act,
        ),
        f"a linear layer [{hidden} + {act} -> 3] (a head on V's features)": (
            torch.nn.Linear(hidden + act, 3),
            hidden + act,
        ),
    }
    print("\n| the network alone, same shapes | estimator s/epoch | minibatches s/epoch | total |")
    print("|---|---|---|---|")
    for name, (net, width) in nets.items():
        e, m = network_cost(net, width, batch, mbs, max(rounds, 15))
        print(f"| {name} | {e:.4f} | {m:.4f} | {e + m:.4f} |")


def main(rounds: int = 5, arms: tuple[str, ...] = DEFAULT_ARMS) -> None:
    torch.set_num_threads(1)
    updates = {arm: _update(arm) for arm in arms}
    times: dict[str, list[float]] = {arm: [] for arm in arms}
    for r in range(rounds):
        for arm in arms if r % 2 == 0 else arms[::-1]:
            t0 = time.perf_counter()
            updates[arm]()
            times[arm].append(time.perf_counter() - t0)
    base = statistics.median(times[arms[0]])
    print(f"| arm | s per update (median of {rounds}) | {arms[0]}'s / this |")
    print("|---|---|---|")
    for arm in arms:
        m = statistics.median(times[arm])
        print(f"| `{arm}` | {m:.3f} | {base / m:.2f} |")


if __name__ == "__main__":
    args = sys.argv[1:]
    do_split = "--split" in args
    args = [a for a in args if a != "--split"]
    n = int(args.pop(0)) if args and args[0].isdigit() else 5
    (split if do_split else main)(n, tuple(args) or DEFAULT_ARMS)
