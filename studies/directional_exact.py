"""Exact optima of the DirectionalTerrain-contour lattice model under four objectives.

Task reward / Finsler-shaped reward x mean (alpha = 1) / nested CVaR_0.1, solved by
``firl_torchrl.exact.value_iteration`` on ``firl_torchrl.exact.directional_lattice`` (see its
docstring for the model). Prints a table and writes ``docs/contour_exact.md`` and
``docs/img/contour_exact.png``.

    .venv/bin/python studies/directional_exact.py [--cell 0.25] [--speed 2.0]
        [--connectivity 8] [--fall-penalty 0] [--no-write]

P(fall), success and the mean return are exact (finite-horizon recursions over the policy's
Markov chain, horizon = the moves that fit in the env's 200 steps); the static CVaR_0.1 of the
discounted return is Monte-Carlo over 100,000 episodes (seed 0); the nested value is the
solver's value at the start cell.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from firl_torchrl.exact.directional_lattice import directional_lattice

ROOT = Path(__file__).resolve().parents[1]
OBJECTIVES = (("task", 1.0), ("shaped", 1.0), ("task", 0.1), ("shaped", 0.1))


def path_stats(mdp, path):
    offs = mdp.info["offsets"]
    xy = mdp.info["xy"]
    length = finsler = 0.0
    for s, s2 in zip(path[:-1], path[1:]):
        if s2 == mdp.num_states - 1:
            break
        d = (xy[s2] - xy[s]).tolist()
        a = offs.index((round(d[1] / mdp.info["cell"]), round(d[0] / mdp.info["cell"])))
        length += float(mdp.info["length"][s, a])
        finsler += float(mdp.info["finsler"][s, a])
    pts = xy[[p for p in path if p < mdp.num_states - 1]]
    cx, cy = mdp.info["slip_center"]
    dmin = float(torch.hypot(pts[:, 0] - cx, pts[:, 1] - cy).min())
    return length, finsler, dmin, pts


def run(cell, speed, connectivity, fall_penalty, episodes=100_000):
    rows, paths = [], {}
    for kind, alpha in OBJECTIVES:
        mdp = directional_lattice(
            cell=cell,
            speed=speed,
            connectivity=connectivity,
            reward=kind,
            fall_penalty=fall_penalty,
        )
        mdp.info["cell"] = cell
        g = mdp.info["gamma"]
        res = mdp.solve(g, alpha, tol=1e-9)
        ev = mdp.evaluate(res, g, episodes=episodes, seed=0, alpha=0.1)
        path = mdp.most_likely_path(res)
        length, finsler, dmin, pts = path_stats(mdp, path)
        name = f"{kind} reward, " + ("mean" if alpha == 1.0 else "nested CVaR_0.1")
        paths[name] = pts
        rows.append(
            {
                "objective": name,
                "path (m)": length,
                "Finsler int F dt": finsler,
                "crosses disc": "yes" if dmin < mdp.info["slip_radius"] - 1e-9 else "no",
                "P(fall)": ev["fall"],
                "success": ev["success"],
                "mean return": ev["mean_return"],
                "static CVaR_0.1": ev["cvar_return"],
                "nested CVaR_0.1": ev["nested_value"]
                if alpha != 1.0
                else mdp.evaluate(res, g, episodes=1, alpha=0.1)["nested_value"],
                "V(start)": -float(res.value[mdp.info["start_cell"]]),
            }
        )
    return rows, paths, mdp


def markdown(rows, header):
    cols = list(rows[0])
    out = [header, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append(
            "| "
            + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r.values())
            + " |"
        )
    return "\n".join(out)


def plot(paths, mdp, fname):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from firl_torchrl.envs.directional import DirectionalTerrain

    env = DirectionalTerrain(seed=0)
    xs = torch.linspace(-1.0, 9.0, 200)
    ys = torch.linspace(-3.0, 2.0, 120)
    Y, X = torch.meshgrid(ys, xs, indexing="ij")
    fig, ax = plt.subplots(figsize=(9, 5))
    cs = ax.contour(X, Y, env.height(Y), levels=16, colors="k", linewidths=0.4, alpha=0.5)
    ax.clabel(cs, fmt="%.1f", fontsize=6)
    ax.axhspan(
        env.steep_y, 2.0, color="gray", alpha=0.15, label=f"steep band ({env.steep_deg:g} deg)"
    )
    ax.add_patch(
        Circle(env.slip_center, env.slip_radius, color="red", alpha=0.2, label="slip disc")
    )
    ax.add_patch(Circle(env.goal, env.goal_radius, color="gold", ec="k", zorder=5))
    colors = ("tab:blue", "tab:purple", "tab:orange", "tab:green")
    for (name, pts), c, off in zip(paths.items(), colors, (-0.045, -0.015, 0.015, 0.045)):
        ax.plot(pts[:, 0], pts[:, 1] + off, "-", color=c, lw=2, label=name)
    ax.plot(*env.start, "ko")
    ax.set_aspect("equal")
    ax.set_xlim(-1, 9)
    ax.set_ylim(-3, 2)
    ax.set_xlabel("x along the contour (m)")
    ax.set_ylabel("y uphill (m)")
    ax.set_title("DirectionalTerrain-contour: exact most-likely paths on the lattice model")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(fname, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", type=float, default=0.25)
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--connectivity", type=int, default=8)
    ap.add_argument("--fall-penalty", type=float, default=0.0)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.time()
    rows, paths, mdp = run(args.cell, args.speed, args.connectivity, args.fall_penalty)
    header = (
        f"Lattice: cell {args.cell} m, {args.connectivity} moves, speed {args.speed} m/s per "
        f"axis ({mdp.info['steps_per_move']:.2f} env steps per move, discount per move "
        f"{mdp.info['gamma']:.4f} = 0.99^k), horizon {mdp.info['horizon']} moves, "
        f"fall penalty {args.fall_penalty}; shaped = task - 0.02 F per env step."
    )
    table = markdown(rows, header)
    print(table)
    print(f"({time.time() - t0:.1f} s)")
    if not args.no_write:
        (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
        plot(paths, mdp, ROOT / "docs" / "img" / "contour_exact.png")
        doc = [
            "# DirectionalTerrain-contour: exact optima of the lattice model",
            "",
            "Written by `studies/directional_exact.py` (the model: "
            "`firl_torchrl.exact.directional_lattice`). P(fall), success and the mean return "
            "are exact; the static CVaR_0.1 of the discounted return is Monte-Carlo (100,000 "
            "episodes); `nested CVaR_0.1` is each policy's own nested value at the start, "
            "`V(start)` the optimal value of the row's objective.",
            "",
            table,
            "",
            "![exact paths](img/contour_exact.png)",
            "",
            "Notes (measured with this script, 2026-12-16):",
            "",
            "- The issue's claim holds on the shaped reward: the exact mean optimum crosses "
            "the disc (P(fall) 0.182) and the exact nested-CVaR_0.1 optimum detours below it "
            "(P(fall) 0). On the task reward both optima detour (a fall forfeits the rest of "
            "the progress reward), as PPO does at long budgets.",
            "- The same picture at speed 1.5 and 2.1 m/s (P(fall) of the mean crossing 0.235 "
            "and 0.174), at cell 0.2 m, and with 16 moves (the knight moves need twice the "
            "per-axis speed and are infeasible or unused). Above about 2.1 m/s the robot "
            "cannot climb the 12 deg slope at the move's speed, so no lattice detour returns "
            "to the goal's contour.",
            "- With the recipes' `fall_cost: true` (fall penalty 0.02 / 0.05 * 10 = 4, "
            "`--fall-penalty 4`) the shaped mean optimum detours as well.",
            "- The detours run along y = -1, tangent to the disc (the env's zone is the open "
            "disc, so a tangent edge has no slip risk). A continuous robot that tracks the "
            "path less exactly would touch the zone: the lattice detour is a lower bound on "
            "the detour a real policy needs.",
            "",
        ]
        (ROOT / "docs" / "contour_exact.md").write_text("\n".join(doc))


if __name__ == "__main__":
    main()
