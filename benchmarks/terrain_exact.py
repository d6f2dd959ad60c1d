"""Exact optima of the seeds' terrain (issue 10) under the four objectives.

(a) task reward, mean (PPO); (b) shaped reward, mean (PPO+Finsler); (c) task reward, nested
CVaR_0.1 (dist_ppo); (d) shaped reward, nested CVaR_0.1 (FiRL): each solved exactly by
``firl_torchrl.risk.value_iteration`` on ``firl_torchrl.envs.terrain_lattice`` (see its
docstring for the model) under the travel-time discount. Every number of the table is exact
(the greedy path is deterministic, only the fall is random). Prints the table and writes
``docs/terrain_exact.md`` and ``docs/img/terrain_exact.png``.

    .venv/bin/python benchmarks/terrain_exact.py [--no-write] [--no-sweep] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch

from firl_torchrl.envs.terrain_lattice import (
    OBJECTIVES,
    TerrainLayout,
    path_report,
    solve_terrain,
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


def solve_all(layout: TerrainLayout) -> tuple[dict, dict]:
    mdps = {k: terrain_lattice(layout, k) for k in ("task", "shaped")}
    out = {}
    for tag, (kind, alpha) in OBJECTIVES.items():
        res = solve_terrain(mdps[kind], alpha)
        out[tag] = path_report(mdps[kind], res.policy)
        out[tag]["value"] = float(-res.value[mdps[kind].info["start_cell"]])
    return mdps, out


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
        "(d) switchbacks | (d) energy < (a) | picture holds |",
        "|---|---|---|---|---|---|---|",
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
                f" | {d['switchbacks']} | {'yes' if d['energy'] < a['energy'] else 'no'}"
                f" | {'yes' if all(ok.values()) else 'no'} |"
            )
    lines.append(
        f"\nThe whole picture holds in {holds} of {n} changes; (d) tacks and avoids the slip "
        f"region in {d_ok} of {n}; (a) goes straight through it in {a_ok} of {n}."
    )
    return lines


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
    mdps, r = solve_all(layout)
    tab = table(r)
    ok = picture(r)
    print(tab)
    print("picture:", ok, f"({time.time() - t0:.1f} s)")
    lines = [] if args.no_sweep else sweep(layout)
    if lines:
        print("\n".join(lines))
    if args.no_write:
        return
    plot(mdps["shaped"], r, ROOT / "docs" / "img" / "terrain_exact.png")
    fields = "\n".join(
        f"| `{f.name}` | {getattr(layout, f.name)} |" for f in dataclasses.fields(layout)
    )
    doc = TEMPLATE.format(
        table=tab,
        picture="\n".join(f"- `{k}`: {'yes' if v else '**no**'}" for k, v in ok.items()),
        sweep="\n".join(lines),
        fields=fields,
        seconds=f"{time.time() - t0:.0f}",
    )
    (ROOT / "docs" / "terrain_exact.md").write_text(doc)
    print("wrote docs/terrain_exact.md and docs/img/terrain_exact.png")


TEMPLATE = """# The seeds' terrain: exact optima (issue 10)

Written by `benchmarks/terrain_exact.py` ({seconds} s on this machine, one thread). The lattice
model is `firl_torchrl.envs.terrain_lattice` (its docstring gives every modelling choice), the
hazard `firl_torchrl.geometry.hazard`, the solver `firl_torchrl.risk.value_iteration` under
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

## What the exact optima show

- **(a) is the Blind Ascent.** The mean-optimal task policy walks straight up the fall line,
  through the steep crescent on the knoll's near flank (u up to 1.6), and falls with
  probability 5.9%: the detour's time cost (travel-time discount) outweighs the expected
  loss. It pays the largest Finsler cost (245) and the worst CVaR_0.1 cost (245).
- **(d) is the Emergent Tacking.** The FiRL optimum zig-zags (3 switchbacks) at about the
  critical grade of the grade-gain cost, never enters the slip region and reaches the goal
  with P(fall) 1.1e-3 (u stays below 0.85), 53x less often than (a). Its CVaR_0.1 cost is
  2.2x lower than (a)'s (113 vs 245), and its energy lower (69.2 vs 77.4 J/kg: it lowers the
  motors' force; the Joule term rewards that).
- **(c) avoids the slip region too**, with one curve round the crescent: longer and slower
  than (a) (11.1 vs 9.25 m), with a Finsler cost and CVaR_0.1 cost between (a) and (d) and
  P(fall) 5.7e-3, 5x (d)'s.
- **(b) = (d), exactly.** The shaped *mean* optimum is the same path as the nested-CVaR one
  (`tests/test_terrain_exact.py` pins it): the grade-gain cost prices steep ground heavily,
  and the hazard lives on steep ground, so geometry alone does the job here. On this layout
  the risk term adds nothing to the shaping's optimum; a learned FiRL agent can only be told
  apart from PPO+Finsler by how it learns, or where shaping alone is not enough (a hazard
  that geometry does not price, below).

## Why these parameters (chosen against the exact optima and the learners' reach)

The first layout (`cost_coef` 0.2, goal radius 0.4 m, `gamma` 0.99 per 0.25 m, a shaped fall
of -30) showed a longer tack (9 switchbacks, (d) P(fall) 1.1e-4), but its shaped optimum was
only 7.96 above standing still: along any path the shaping cost more per metre than the
progress paid, PPO+Finsler and FiRL stood still (one seed, 245,760 frames), and the 0.4 m goal
disc was overshot. Today's values, each checked against the exact optima above:
`cost_coef` 0.1 (the tack's progress, about 0.28 per metre of path, now exceeds its shaping,
about 0.21; the straight climb's shaping, about 1.3 per metre, still exceeds its progress,
0.93); goal radius 1.0 m; `gamma` 0.951 per 0.25 m, which is the recipes' 0.99 per 0.05 s
step at 1 m/s (the first layout's 0.99 per 0.25 m was five times weaker than what the
learners optimise); and the shaped fall `cost_coef * fall_penalty` (3), which is what the
continuous task's `FallCost` pays (the first layout paid the whole `fall_penalty`, 30, in the
shaped reward; with that, (d) was 5x safer than (b), but the continuous learners with a fall
shaping of 30 stood still on the demo's budget: seed 0, PPO+Finsler success 0, FiRL 0.37).

## Pitfalls (checked with this code)

- **(c) is not more conservative than (d) here.** The seeds say CVaR-PPO "can become overly
  conservative". On this layout (c) avoids the slip region with a *shorter* path than (d)
  (11.1 vs 12.6 m); it is more conservative than (a) (longer, slower), and it pays more
  Finsler cost and more CVaR_0.1 cost than (d) and falls 5x as often (5.7e-3 vs 1.1e-3); the
  horizon (100 m) does not bind, and its energy is the lowest of the four. The seeds'
  "overly conservative" is not a property of the exact optimum on this layout, nor on any of
  the 24 one-parameter changes of the sensitivity table: in every one (c)'s path is shorter
  than (d)'s (10.5-12.5 m against 11.1-14.0 m) and its success lower (0.9827-0.9980 against
  0.9934-0.9999), except at the base grade x1.3, where (d) stops 0.5 m from the start
  (success 0) and (c) climbs straight through the slip region (checked 2026-12-16 with
  `solve_all` over the table's layouts). Without the Finsler cost nothing pushes (c) off the
  short line but the hazard, so it skirts the crescent more tightly than the tack does.
- **Energy needs the Joule term.** Under the DESIGN's mechanical work `sum |tau qvel| dt`
  alone (column *work*), the tack spends more than the straight climb (49.5 vs 47.4 J/kg) on
  every layout tried: on a monotone slope the work of any path is the climb plus the cost of
  transport times its length, so a detour never saves work. The *energy* column adds the
  Joule heating of the motors (`joule = 1`: heating equal to the mechanical power at force =
  weight), which falls with the square of the force, and (d) then spends less than (a). The
  continuous env meters the mechanical work (`keys.POWER`), so its energy column is the
  *work* column here.
- **The CVaR_0.1 cost is mostly path cost, not falls.** With `fall_penalty` 30 against path
  costs of 113-245, a fall *before* the end costs `sum F so far + 30`, which is below the
  finished path's `sum F`, so falls sit in the lower tail of the episode cost. (d)'s lower
  CVaR_0.1 cost is its lower Finsler cost; the fall risk shows in P(fall) and in the CVaR_0.1
  of the return. With `fall_penalty` 300 (and the shaping's 30) (a)'s CVaR_0.1 cost is 355
  against (d)'s 114, but then the continuous learners stood still (above).
- **A hazard that geometry does not price** would separate (b) from (d), but not at the
  poster's "lateral slip can be riskier" setting here: with `--set mu_lateral=0.45` (b) and
  (d) both curve once (P(fall) 1.7e-2 and 1.3e-2), and (c) goes straight up like (a); the
  picture's checks then fail (`c_avoids_slip`, `d_tacks`).
- **(a) is robust, (c) and (d) less so** (table below): (a) goes straight in 23 of 24
  one-parameter changes; a steeper base grade (x1.3) or lower forward traction (`mu_along`
  x0.7) makes the slip region too wide to avoid and (c) and (d) cross it; several changes
  (a lower `cost_coef` or `grade_gain`, a higher `goal_bonus`, a higher gamma) turn (d)'s
  tack into one curve (1 switchback), which still avoids the slip region.
- **Discount by travel time.** A fixed time per move makes detours free and even (a) avoids
  the knoll (the study). `TabularMDP.solve(gamma)` takes one scalar discount; use
  `solve_terrain`.
- **Nested CVaR_0.1 multiplies each move's hazard by about 10**: (c) and (d) skirt the
  crescent's edge (max u 0.90 and 0.85) rather than giving it a wide berth; results depend on
  the step size (finer steps compound this).
- **The slope is steeper than the seeds' 12 deg**: the base grade is 0.40 (21.8 deg); at 12 deg
  tacking needs a lower critical grade (a larger `grade_gain`).
- **Zero on flat ground, exactly**: the rate is a shifted, renormalised logistic, exactly 0
  at u = 0 (the study's plain sigmoid differs by `sigmoid(-1/w)` = 1.4e-11 of `lam_max`).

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
  only at a fixed speed; `speed` = 1 m/s gives `0.951 ** (4 dt)` = 0.99 per 0.05 s step, the
  recipes' `ppo.gamma` (a faster robot discounts less per metre).
- **Rewards and cost**: progress = decrease of the plan distance to the goal (weight 1),
  `goal_bonus` 30 on reaching the goal disc (radius 1.0 m); shaping `- cost_coef * F` with
  `F` integrated over the step (`int F dt` of a 1-homogeneous F, so `sum F_t dt` per step, not
  `F_t`), `-cost_coef * fall_penalty` = 3 on a fall (`FallCost`); Finsler weights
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
