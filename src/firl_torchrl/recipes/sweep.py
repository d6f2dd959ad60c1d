r"""``sweep_slope``: success and CVaR_0.1 against slope angle, per method (robustness scaling).

For each slope ``a`` (degrees) every method is trained and evaluated on the task with the
override ``task.env_kwargs.slope_deg=a`` (``make_env``'s ``slope_deg``, which every task
family accepts), through :func:`~firl_torchrl.recipes.compare.compare`. Writes
``sweep_slope.csv``, ``sweep_slope.md`` and ``robustness.png`` under ``out_dir``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from firl_torchrl.recipes.compare import CompareResult, _write_csv, compare, make_out_dir

__all__ = ["sweep_slope"]


def sweep_slope(
    task: str = "DirectionalTerrain",
    methods: Sequence[str] = ("ppo", "firl"),
    slopes: Sequence[float] = (0.0, 3.0, 6.0, 9.0, 12.0),
    seeds: Sequence[int] = (0,),
    episodes: int = 100,
    out_dir: str | Path | None = None,
    overrides: Sequence[str] = (),
    jobs: int = 1,
) -> CompareResult:
    """Train + evaluate ``methods x seeds`` at every slope; one row per (method, slope)."""
    from firl_torchrl import plots

    out = make_out_dir(out_dir or f"results/sweep-slope-{task.replace('/', '_')}")
    rows, per_seed = [], []
    for a in slopes:
        res = compare(
            task,
            methods,
            seeds,
            episodes,
            out / f"slope{a:g}",
            [*overrides, f"+task.env_kwargs.slope_deg={float(a)}"],
            jobs,
            methods[0],
            figures=False,
        )
        rows += [{**r, "slope_deg": float(a)} for r in res.rows]
        per_seed += [{**r, "slope_deg": float(a)} for r in res.per_seed]
    lines = ["| method | slope (deg) | success | CVaR_0.1 cost |", "| --- | --- | --- | --- |"]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['slope_deg']:g} | {r['success_rate']:.3f} ± {r['success_rate_std']:.3f} "
            f"| {r['cvar_cost']:.3f} ± {r['cvar_cost_std']:.3f} |"
        )
    md = "\n".join(lines)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "sweep_slope.md", out / "sweep_slope.csv"]
    files[0].write_text(md + "\n", encoding="utf-8")
    _write_csv(files[1], rows)
    files.append(
        plots.robustness(rows, out / "robustness.png", title=f"{task}: robustness to slope")
    )
    return CompareResult(rows, per_seed, md, files)
