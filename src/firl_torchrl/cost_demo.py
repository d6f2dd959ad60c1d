"""The smallest real example: a sloped Hopper rollout that prints its Finsler cost.

Run: ``python -m firl_torchrl.cost_demo`` (``make demo`` runs the main job, ``firl compare``).
It builds ``SlopedHopper-12`` (a 12 deg tilted floor, MuJoCo physics read by
``MujocoKinematics`` inside the env), appends ``FinslerTransform``, rolls out a seeded random
policy and prints, per step, the three terms of ``F(x, v)`` and their sum; then the same for a
flat Hopper, so the uphill drift term shows up where it should.
"""

from __future__ import annotations

import argparse

import torch

from firl_torchrl import FinslerTransform, keys
from firl_torchrl.envs import make_env
from firl_torchrl.geometry import drift_cost, energy_cost, friction_cost


def rollout_costs(task_id: str, steps: int, seed: int) -> dict[str, torch.Tensor]:
    env = make_env(task_id, seed=seed)
    env.append_transform(FinslerTransform())
    torch.manual_seed(seed)
    td = env.rollout(steps, break_when_any_done=False)["next"]
    v = td[keys.BODY_LINVEL]
    return {
        "energy": energy_cost(td[keys.QVEL], td[keys.MASS_MATRIX]),
        "drift": drift_cost(v, td[keys.UP]),
        "friction": friction_cost(v, td[keys.HEADING], td[keys.NORMAL]),
        "F": td["finsler_cost"].squeeze(-1),
        "uphill_speed": (v * td[keys.UP]).sum(-1),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="SlopedHopper-12")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for task in (args.task, "SlopedHopper-0"):
        c = rollout_costs(task, args.steps, args.seed)
        print(f"\n{task}: {args.steps} steps, random policy, seed {args.seed}")
        print(f"{'step':>5} {'uphill v':>9} {'energy':>8} {'drift':>8} {'friction':>8} {'F':>8}")
        for t in range(0, args.steps, max(1, args.steps // 10)):
            print(
                f"{t:5d} {c['uphill_speed'][t]:9.3f} {c['energy'][t]:8.3f} {c['drift'][t]:8.3f}"
                f" {c['friction'][t]:8.3f} {c['F'][t]:8.3f}"
            )
        climbing = c["uphill_speed"] > 0
        print(
            f"mean F {c['F'].mean():.3f} | drift paid on {int(climbing.sum())} climbing steps "
            f"(mean {c['drift'][climbing].mean() if climbing.any() else 0.0:.3f}), "
            f"{int((c['drift'][~climbing] > 0).sum())} descending steps pay drift"
        )


if __name__ == "__main__":
    main()
