"""Exact optima of the seeds' terrain under the four objectives, and their margins over the traps.

(a) task reward, mean (PPO); (b) shaped reward, mean (PPO+Finsler); (c) task reward, nested
CVaR_0.1 (dist_ppo); (d) shaped reward, nested CVaR_0.1 (FiRL): each solved exactly by
``firl_torchrl.exact.value_iteration`` on ``firl_torchrl.exact.terrain_lattice`` (see its
docstring for the model) under the travel-time discount. Every number of the table is exact
(the greedy path is deterministic, only the fall is random). Prints the table and writes
``docs/terrain_exact.md`` and ``docs/img/terrain_exact.png``.

    .venv/bin/python studies/terrain_exact.py [--no-write] [--no-sweep] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch

from firl_torchrl.exact.terrain_lattice import (
    OBJECTIVES,
    TerrainLayout,
    path_report,
    policy_value,
    solve_terrain,
    straight_policy,
    terrain_lattice,
)
from firl_torchrl.plots import EXACT_LABELS as NAMES  # the figures' labels of (a)-(d)

ROOT = Path(__file__).resolve().parents[1]
SWEEP = (
    "grade",
    "knoll_height",
    "knoll_sigma",
    "mu_along",
    "lam_max",
    "slip_width",
    "grade_gain",
    "cost_coef",
    "goal_bonus",
    "fall_penalty",
    "gamma",
    "joule",
)


def solve_all(layout: TerrainLayout, margins: bool = False) -> tuple[dict, dict]:
    """The four exact optima (``path_report`` each, plus ``value`` = V*(start), reward form,
    which is the margin over standing still: standing is worth exactly 0). ``margins``: also
    ``straight`` = the exact value of heading straight for the goal (:func:`straight_policy`)
    under the same objective, the other trap of a shaped learner."""
    mdps = {k: terrain_lattice(layout, k) for k in ("task", "shaped")}
    out = {}
    for tag, (kind, alpha) in OBJECTIVES.items():
        m = mdps[kind]
        s0 = m.info["start_cell"]
        res = solve_terrain(m, alpha)
        out[tag] = path_report(m, res.policy)
        out[tag]["value"] = float(-res.value[s0])
        if margins:
            out[tag]["straight"] = float(policy_value(m, alpha, straight_policy(m))[s0])
    return mdps, out


def margin_table(r: dict) -> str:
    """Each optimum's margin over standing still (V*(start) - 0) and over heading straight
    for the goal; the issue's acceptance ratios b/a and d/c."""
    rows = [
        "| objective | V*(start) = margin over standing | straight for the goal | margin over "
        "straight | margin / (a)'s or (c)'s |",
        "|---|---|---|---|---|",
    ]
    ref = {"a": "a", "b": "a", "c": "c", "d": "c"}
    for tag in "abcd":
        e = r[tag]
        ratio = e["value"] / r[ref[tag]]["value"]
        rows.append(
            f"| {NAMES[tag]} | {e['value']:.2f} | {e['straight']:.2f} | "
            f"{e['value'] - e['straight']:.2f} | {ratio:.2f} |"
        )
    return "\n".join(rows)


def picture(r: dict) -> dict[str, bool]:
    """The seeds' picture, as the test pins it."""
    a, c, d = r["a"], r["c"], r["d"]
    return {
        "a_straight_through_slip": a["enters_slip_region"] and a["max_abs_x"] < 0.5,
        "d_avoids_slip": not d["enters_slip_region"] and d["reached"],
        "d_tacks": d["switchbacks"] >= 2,
        "c_avoids_slip": not c["enters_slip_region"],
        "d_lower_cvar_cost_and_energy": d["cost_cvar"] < a["cost_cvar"]
        and d["energy"] < a["energy"],
    }


def table(r: dict) -> str:
    head = (
        "| policy | Finsler path cost | P(fall) | success | CVaR_0.1 cost | CVaR_0.1 task return "
        "| mean task return | length (m) | time (s) | switchbacks | max u | work (J/kg) "
        "| energy (J/kg) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for tag in "abcd":
        e = r[tag]
        rows.append(
            f"| {NAMES[tag]} | {e['finsler']:.1f} | {e['p_fall']:.2e} | {e['success']:.4f} | "
            f"{e['cost_cvar']:.1f} | {e['task_cvar']:.2f} | {e['task_mean']:.2f} | "
            f"{e['length']:.2f} | {e['length3']:.1f} | {e['switchbacks']} | {e['umax']:.2f} | "
            f"{e['work']:.1f} | {e['energy']:.1f} |"
        )
    return "\n".join(rows)


def sweep(base: TerrainLayout) -> list[str]:
    lines = [
        "| change | (a) P(fall), straight? | (c) P(fall), avoids? | (d) P(fall), avoids? | "
        "(d) switchbacks | (c), (d) length (m) | (d) energy < (a) | picture holds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    n = holds = d_ok = a_ok = 0
    for key in SWEEP:
        for f in (0.7, 1.3):
            v = getattr(base, key)
            new = 1 - (1 - v) * f if key == "gamma" else v * f
            changes = {key: new}
            if key == "mu_along":
                changes["mu_lateral"] = base.mu_lateral * f
            _, r = solve_all(base.replace(**changes))
            ok = picture(r)
            a, c, d = r["a"], r["c"], r["d"]
            label = f"{key} x{f}" if key != "gamma" else f"1-gamma x{f}"
            n += 1
            holds += all(ok.values())
            d_ok += ok["d_avoids_slip"] and ok["d_tacks"]
            a_ok += ok["a_straight_through_slip"]
            lines.append(
                f"| {label} | {a['p_fall']:.3f}, {'yes' if ok['a_straight_through_slip'] else 'no'}"
                f" | {c['p_fall']:.4f}, {'yes' if ok['c_avoids_slip'] else 'no'}"
                f" | {d['p_fall']:.4f}, {'yes' if ok['d_avoids_slip'] else 'no'}"
                f" | {d['switchbacks']} | {c['length']:.2f}, {d['length']:.2f}"
                f" | {'yes' if d['energy'] < a['energy'] else 'no'}"
                f" | {'yes' if all(ok.values()) else 'no'} |"
            )
    lines.append(
        f"\nThe whole picture holds in {holds} of {n} changes; (d) tacks and avoids the slip "
        f"region in {d_ok} of {n}; (a) goes straight through it in {a_ok} of {n}."
    )
    return lines


#: the window scan: parameter -> factors of today's value (``1 - gamma`` for gamma)
WINDOW = {
    "cost_coef": (0.8, 0.85, 0.9, 0.95, 1.05, 1.1, 1.15, 1.2, 1.3),
    "goal_bonus": (0.6, 0.7, 0.8, 0.9, 1.1, 1.2, 1.3),
    "progress_weight": (0.6, 0.7, 0.8, 0.9, 1.1, 1.2, 1.3),
    "gamma": (0.6, 0.8, 0.9, 1.1, 1.2, 1.4),
    "fall_penalty": (0.0, 0.5, 2.0, 5.0, 10.0),
}


def acceptable(r: dict) -> bool:
    """The picture holds and both margin ratios are at least 0.4 (b/a and d/c)."""
    ratios = r["b"]["value"] / r["a"]["value"], r["d"]["value"] / r["c"]["value"]
    return all(picture(r).values()) and min(ratios) >= 0.4


def window(base: TerrainLayout) -> list[str]:
    """For each parameter of :data:`WINDOW`, the factors of today's value at which the
    picture and the margins hold (:func:`acceptable`), one parameter changed at a time."""
    lines = [
        "| parameter | today | factor: holds? (b/a, d/c, (d) switchbacks) | range that holds |",
        "|---|---|---|---|",
    ]
    for key, factors in WINDOW.items():
        v = getattr(base, key)
        cells, ok_f = [], [1.0]
        for f in sorted((*factors, 1.0)):
            if f == 1.0:
                cells.append("x1: yes")
                continue
            new = 1 - (1 - v) * f if key == "gamma" else v * f
            _, r = solve_all(base.replace(**{key: new}))
            ok = acceptable(r)
            ok_f += [f] if ok else []
            b_a = r["b"]["value"] / r["a"]["value"]
            d_c = r["d"]["value"] / r["c"]["value"]
            cells.append(
                f"x{f:g}: {'yes' if ok else 'no'} ({b_a:.2f}, {d_c:.2f}, {r['d']['switchbacks']})"
            )
        # the contiguous run of factors round x1 that holds
        fs = sorted((*factors, 1.0))
        i = j = fs.index(1.0)
        while i > 0 and fs[i - 1] in ok_f:
            i -= 1
        while j < len(fs) - 1 and fs[j + 1] in ok_f:
            j += 1
        lo, hi = fs[i], fs[j]
        if key == "gamma":
            rng = f"1 - gamma x{lo:g} to x{hi:g} (per step {per_step(base, lo):.5f}-{per_step(base, hi):.5f})"
        else:
            rng = f"x{lo:g} to x{hi:g} ({v * lo:.4g}-{v * hi:.4g})"
        today = f"{v:.6g}" if key != "gamma" else f"{v:.6g} ({per_step(base, 1.0):.4f} per step)"
        lines.append(f"| `{key}` | {today} | {'; '.join(cells)} | {rng} |")
    return lines


def per_step(base: TerrainLayout, f: float) -> float:
    """The per-0.05-s-step discount at 1 m/s of the lattice gamma with ``1 - gamma`` x f."""
    g = 1 - (1 - base.gamma) * f
    return g ** (0.05 * base.speed / base.discount_length)


def plot(mdp, r: dict, fname: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from firl_torchrl.plots import draw_exact_paths, draw_terrain

    P: TerrainLayout = mdp.info["layout"]
    fig, ax = plt.subplots(figsize=(7.5, 9))
    im = draw_terrain(ax, P)
    xy = mdp.info["xy"]
    draw_exact_paths(
        ax,
        {
            f"{NAMES[tag]}: F={r[tag]['finsler']:.0f}, P(fall)={r[tag]['p_fall']:.3f}, "
            f"CVaR$_{{0.1}}$ cost={r[tag]['cost_cvar']:.0f}": xy[r[tag]["cells"]]
            for tag in "abcd"
        },
        colors=("tab:blue", "tab:purple", "tab:orange", "tab:green"),
        offsets=(-0.06, -0.02, 0.02, 0.06),
        ls="-",
        lw=2.2,
    )
    fig.colorbar(im, ax=ax, shrink=0.6, label="slip hazard, worst heading (falls / m)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=1)
    ax.set_title(
        "Exact optima on the seeds' terrain (contours: height, m; red line: u = 1)", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(fname, dpi=110)
    plt.close(fig)


def main() -> None:
    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--set", nargs="*", default=[], help="TerrainLayout overrides key=value")
    args = ap.parse_args()
    layout = TerrainLayout()
    for kv in args.set:
        k, v = kv.split("=")
        layout = layout.replace(**{k: type(getattr(layout, k))(float(v))})
    t0 = time.time()
    mdps, r = solve_all(layout, margins=True)
    tab = table(r)
    margins = margin_table(r)
    ok = picture(r)
    print(tab)
    print(margins)
    print("picture:", ok, f"({time.time() - t0:.1f} s)")
    lines = [] if args.no_sweep else sweep(layout)
    if lines:
        print("\n".join(lines))
    win = [] if args.no_sweep else window(layout)
    if win:
        print("\n".join(win))
    if args.no_write:
        return
    plot(mdps["shaped"], r, ROOT / "docs" / "img" / "terrain_exact.png")
    fields = "\n".join(
        f"| `{f.name}` | {getattr(layout, f.name)} |" for f in dataclasses.fields(layout)
    )
    doc = TEMPLATE.format(
        table=tab,
        margins=margins,
        picture="\n".join(f"- `{k}`: {'yes' if v else '**no**'}" for k, v in ok.items()),
        sweep="\n".join(lines),
        window="\n".join(win),
        fields=fields,
        seconds=f"{time.time() - t0:.0f}",
    )
    (ROOT / "docs" / "terrain_exact.md").write_text(doc)
    print("wrote docs/terrain_exact.md and docs/img/terrain_exact.png")


TEMPLATE = """# The seeds' terrain: exact optima

Written by `studies/terrain_exact.py` ({seconds} s on this machine, one thread). The lattice
model is `firl_torchrl.exact.terrain_lattice` (its docstring gives every modelling choice), the
hazard `firl_torchrl.geometry.hazard`, the solver `firl_torchrl.exact.value_iteration` under
the travel-time discount (`TravelTimeOperator`). No learning: these are the exact optima of
the four objectives, the yardstick for trained agents. The layout was chosen against these
optima only.

![exact paths](img/terrain_exact.png)

## The four exact optima

Every entry is exact: the greedy path is deterministic and only the fall is random, so the
episode's distribution has one atom per move. *Finsler path cost*: `sum F_edge` along the path.
*CVaR_0.1 cost*: the static CVaR_0.1 (mean of the worst 10%) of the episode cost
`sum F_edge + fall_penalty * fall`. *CVaR_0.1 task return*: of the discounted task return
(lower tail). *Success*: the goal within the horizon (100 m of travel), no fall. *Time*: 3-D
path length at 1 m/s. *max u*: the largest friction-ellipse use on the path (the slip region
is `u >= 1`). *Work*: `sum |tau qvel| dt` (DESIGN) of a robot walking at constant speed;
*energy*: work plus the motors' Joule heating (module docstring), both per kg.

{table}

The seeds' picture, as `tests/test_terrain_exact.py` pins it:

{picture}

## The margins over the traps

A learner that cannot find the optimum settles in a trap: **standing still**, worth exactly 0
under every objective (no progress, `F(0) = 0`, no hazard at rest), or **heading straight for
the goal** (`straight_policy`: from every cell the move closest to the goal's direction).
`V*(start)` is the optimum's margin over standing still; the exact value of the straight
policy under the same objective is `policy_value(mdp, alpha, straight_policy(mdp))`:

{margins}

Every optimum beats standing still by more than half the task objective's margin (b/a 0.54,
d/c 0.56; the acceptance bound is 0.4), and the shaped optima beat the straight line by
19-26, half the reward scale (a success pays the bonus 30 plus about 27 of progress).
On the previous parameters (`gamma` 0.99 per step, progress weight 1, `cost_coef` 0.1 on
the lattice) the shaped optimum beat standing still by 1.16 only (3% of the scale) and the
straight line was worth -5.3, below standing: only the exact tack was worth moving for, and
PPO+Finsler stood still on 4 of 10 training seeds (docs/stuck_seeds.md has the counts on
both parameter sets). Potential-based shaping cannot widen these margins: it shifts every
policy's start value, standing's included, by the same constant.

## What the exact optima show

- **(a) is the Blind Ascent.** The mean-optimal task policy walks straight up the fall line
  (one cell's sidestep near the goal), through the steep crescent on the knoll's near flank
  (u up to 1.6), and falls with probability 5.9%: the detour's time cost (travel-time
  discount) outweighs the expected loss. It pays the largest Finsler cost (247) and the
  worst CVaR_0.1 cost (247).
- **(d) is the Emergent Tacking.** The FiRL optimum zig-zags (3 switchbacks), never enters
  the slip region and reaches the goal with P(fall) 4.2e-4 (u stays below 0.82), 143x less
  often than (a). Its CVaR_0.1 cost is 2.3x lower than (a)'s (105 vs 247), and its energy
  lower (69.0 vs 78.9 J/kg: it lowers the motors' force; the Joule term rewards that).
- **(b) curves once round the slip region**: the shaped *mean* optimum avoids it too (the
  grade-gain cost prices steep ground, and the hazard lives there), with a shorter path than
  (d) (12.4 vs 13.2 m) that skirts the crescent closer (max u 0.90) and falls 6.8x as often
  as (d) (2.8e-3). This is what the risk term adds to the shaping: FiRL's optimum is the
  safer tack, PPO+Finsler's the quicker curve.
- **(c) avoids the slip region with one curve**, longer and slower than (a) (11.8 vs 9.6 m),
  with a Finsler and CVaR_0.1 cost between (a)'s and (d)'s and P(fall) 1.6e-3, 4x (d)'s.

## Why these parameters, and how narrow the window is

Chosen against the exact optima only (the study `shared/studies/terrain-margin/` found the
setting; this page recomputes it with the project's solver): `gamma` 0.9975 per 0.05 s env
step for every method (0.9876 per 0.25 m on the lattice at 1 m/s), progress weight 3,
`cost_coef` 0.18 per `int F dt` on the lattice (0.009 per step in the recipe), goal bonus
and fall penalty 30, so the shaping's fall costs `cost_coef * fall_penalty` = 5.4, what the
continuous task's `FallCost` pays. Each of gamma, progress weight and goal bonus raises the
margins, but alone it turns the tack into one curve: the tack pays only while the price of
steep ground beats the price of time (about `(1 - gamma) V`), and raising `gamma`, the bonus
or the progress raises `V`. A higher `cost_coef` brings the tack back.

**The window is narrow.** One parameter at a time, the picture and both margin ratios >= 0.4
hold only in these ranges (the scan below; the seeds' tacking exists only in part of this
physics' parameter space):

{window}

No setting tried survives +-30% on every parameter (the sensitivity table below): the tack
turns into one curve at `cost_coef` x0.9, `goal_bonus` x1.2, `progress_weight` x1.3 or
`1 - gamma` x1.4 (0.9965 per step), and at `1 - gamma` x0.7 (0.99825 per step) (a)
detours round the knoll.

## Pitfalls (checked with this code)

- **(c) is not more conservative than (d) here.** The seeds say CVaR-PPO "can become overly
  conservative". On this layout (c) avoids the slip region with a *shorter* path than (d)
  (11.8 vs 13.2 m); it is more conservative than (a) (longer, slower), and it pays more
  Finsler cost and more CVaR_0.1 cost than (d) and falls 4x as often. The sensitivity table
  gives (c)'s and (d)'s path lengths for each change: (c)'s is shorter in 23 of the 24; in
  the 24th (`mu_along` x0.7) both curve once and (c)'s is 0.05 m longer. Without the Finsler cost nothing pushes (c) off the
  short line but the hazard, so it skirts the crescent more tightly than the tack does.
- **Energy needs the Joule term.** Under the DESIGN's mechanical work `sum |tau qvel| dt`
  alone (column *work*), the tack spends more than the straight climb (50.1 vs 48.5 J/kg):
  on a monotone slope the work of any path is the climb plus the cost of transport times its
  length, so a detour never saves work. The *energy* column adds the Joule heating of the
  motors (`joule = 1`: heating equal to the mechanical power at force = weight), which
  falls with the square of the force, and (d) then spends less than (a). The continuous env
  meters the mechanical work (`keys.POWER`), so its energy column is the *work* column here.
- **The CVaR_0.1 cost is mostly path cost, not falls.** With `fall_penalty` 30 against path
  costs of 105-247, a fall *before* the end costs `sum F so far + 30`, which is below the
  finished path's `sum F`, so falls sit in the lower tail of the episode cost. (d)'s lower
  CVaR_0.1 cost is its lower Finsler cost; the fall risk shows in P(fall) and in the CVaR_0.1
  of the return.
- **Discount by travel time.** A fixed time per move makes detours free and even (a) avoids
  the knoll (the study). `TabularMDP.solve(gamma)` takes one scalar discount; use
  `solve_terrain`.
- **Nested CVaR_0.1 multiplies each move's hazard by about 10**: (c) and (d) skirt the
  crescent's edge (max u 0.85 and 0.81) rather than giving it a wide berth; results depend on
  the step size (finer steps compound this).
- **The slope is steeper than the seeds' 12 deg**: the base grade is 0.40 (21.8 deg); at 12 deg
  tacking needs a lower critical grade (a larger `grade_gain`).
- **Zero on flat ground, exactly**: the rate is a shifted, renormalised logistic, exactly 0
  at u = 0.

## Sensitivity (+-30% of one parameter at a time, `1 - gamma` for gamma)

{sweep}

Read with the pitfalls above: most changes that break the picture do so through `d_tacks`
((d) curves once instead of tacking, still outside the slip region) or, at a steeper grade
or lower traction, by (c) and (d) crossing the slip region; (a) detours only with a narrower
knoll (`knoll_sigma` x0.7).

## What a continuous env must match to be judged against these optima

- **Units and terrain**: metres; `TerrainLayout.height` / `.gradient` are the terrain.
- **Hazard**: `firl_torchrl.geometry.hazard` with the layout's `mu_along`, `mu_lateral`,
  `lam_max`, `slip_width`; per env step `p = slip_probability(slip_rate(u), |v_plan| dt,
  dim=None)` with `u = friction_utilisation(*gravity_traction(grad h, heading), ...,
  lateral_speed=v_perp, slip_speed=...)`: the lattice is the `v_perp = 0` case (its
  docstring). A slip is a fall (terminal).
- **Discount**: `gamma ** (|v_3d| dt / discount_length)` per step, i.e. one scalar per step
  only at a fixed speed; `speed` = 1 m/s gives `0.9876 ** (4 dt)` = 0.9975 per 0.05 s step,
  the task's `task.gamma` that every method's `ppo.gamma` reads (a faster robot discounts less
  per metre).
- **Rewards and cost**: progress = decrease of the plan distance to the goal (weight 3),
  `goal_bonus` 30 on reaching the goal disc (radius 1.0 m); shaping `- cost_coef * F` with
  `F` integrated over the step (`int F dt` of a 1-homogeneous F, so `sum F_t dt` per step, not
  `F_t`), `-cost_coef * fall_penalty` = 5.4 on a fall (`FallCost`); Finsler weights
  `w_energy = w_drift = beta = 1`,
  `grade_gain = 80` on the climb grade, no friction term on the lattice.
- **Energy**: per step the work `|F . v| dt` plus the Joule heating `joule |F|^2 |v| dt / (m g)`
  (`F` the actuator force; the lattice docstring), or compare the work column only.

## The layout (`TerrainLayout()` defaults)

| field | value |
|---|---|
{fields}

Units: metres and seconds; `gamma` is the discount per `discount_length` metres of 3-D travel
(per env step of a continuous env at speed v and step dt: `gamma ** (v dt / discount_length)`);
`lam_max` falls per metre; rewards per unit mass where physical.
"""


if __name__ == "__main__":
    main()
