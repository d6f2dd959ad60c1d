r"""Comparison tables of :func:`~firl_torchrl.evaluation.evaluate` results.

``comparison_table(results, baseline="PPO")`` turns ``{method: result}`` (a result, or a list
of results on several tasks, per method) into rows, one per (method, task) (or per seed),
with energy normalised to the baseline method *on the same task and seeds*:
``energy_norm = mean_s(energy[method, s] / energy[baseline, s])`` and likewise
``energy_per_metre_norm`` (per-seed ratios, averaged over the seeds; the baseline itself
gets 1.0). ``to_markdown`` / ``to_csv`` print them.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

from tensordict import TensorDictBase

__all__ = ["comparison_table", "to_markdown", "to_csv", "METRICS"]

#: the per-seed metrics copied into each row (means over seeds in aggregated rows)
METRICS = (
    "success_rate",
    "fall_rate",
    "energy",
    "energy_per_metre",
    "cvar_cost",
    "cvar_impact",
)


def _as_list(value: Any) -> list[TensorDictBase]:
    if isinstance(value, TensorDictBase):
        return [value]
    if isinstance(value, Sequence):
        return list(value)
    raise TypeError(
        f"each method maps to an evaluate() result or a list of them, got {type(value).__name__}."
    )


def _index(results: Mapping[str, Any], mode: str) -> dict[tuple[str, str], dict[int, dict]]:
    table: dict[tuple[str, str], dict[int, dict]] = {}
    for method, value in results.items():
        for res in _as_list(value):
            if mode not in res.keys():
                raise KeyError(
                    f"the result of {method!r} has no {mode!r} entry (modes present: "
                    f"{[k for k in res.keys() if k not in ('seed', 'task_id')]}); pass mode=."
                )
            task = res.get_non_tensor("task_id")
            per_seed = table.setdefault((method, task), {})
            sub = res.get(mode)
            for i, seed in enumerate(res.get("seed").tolist()):
                per_seed[seed] = {m: float(sub.get(m)[i]) for m in METRICS}
    return table


def comparison_table(
    results: Mapping[str, Any],
    baseline: str,
    mode: str = "deterministic",
    per_seed: bool = False,
) -> list[dict[str, Any]]:
    """Rows of metrics per (method, task), energy normalised to ``baseline``.

    Args:
        results: ``{method: evaluate(...) result or list of results}``.
        baseline: the method whose energy is 1.0 (it must cover every task and seed of the
            others).
        mode: ``"deterministic"`` or ``"stochastic"``.
        per_seed: one row per seed instead of the mean over seeds.

    Returns:
        A list of dicts with ``method``, ``task``, ``seeds`` (or ``seed``), the
        :data:`METRICS`, ``energy_norm`` and ``energy_per_metre_norm``.

    Raises:
        KeyError: ``baseline`` is not a method, or lacks a task or seed a method was
            evaluated on (normalising across different seeds would be meaningless).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> def result(energy):
        ...     td = TensorDict({"seed": torch.tensor([0, 1]), "deterministic": TensorDict(
        ...         {m: torch.tensor([energy, energy]) for m in METRICS}, [2])}, [2])
        ...     td.set_non_tensor("task_id", "T")
        ...     return td
        >>> rows = comparison_table({"PPO": result(10.0), "FiRL": result(8.0)}, baseline="PPO")
        >>> [(r["method"], r["energy_norm"]) for r in rows]
        [('PPO', 1.0), ('FiRL', 0.8)]
    """
    if baseline not in results:
        raise KeyError(f"baseline {baseline!r} is not among the methods {list(results)}.")
    table = _index(results, mode)
    rows: list[dict[str, Any]] = []
    for (method, task), per_seed_metrics in table.items():
        base = table.get((baseline, task))
        if base is None:
            raise KeyError(f"baseline {baseline!r} was not evaluated on task {task!r}.")
        missing = sorted(set(per_seed_metrics) - set(base))
        if missing:
            raise KeyError(
                f"baseline {baseline!r} lacks seeds {missing} of {method!r} on {task!r}: "
                "evaluate both on the same seeds."
            )
        seed_rows = []
        for seed, metrics in sorted(per_seed_metrics.items()):
            row = {"method": method, "task": task, "seed": seed, **metrics}
            for name in ("energy", "energy_per_metre"):
                ref = base[seed][name]
                row[f"{name}_norm"] = metrics[name] / ref if ref not in (0.0,) else math.nan
            seed_rows.append(row)
        if per_seed:
            rows.extend(seed_rows)
            continue
        agg = {"method": method, "task": task, "seeds": [r["seed"] for r in seed_rows]}
        for name in (*METRICS, "energy_norm", "energy_per_metre_norm"):
            agg[name] = sum(r[name] for r in seed_rows) / len(seed_rows)
        rows.append(agg)
    return rows


def _fmt(value: Any, floatfmt: str) -> str:
    if isinstance(value, float):
        return format(value, floatfmt)
    if isinstance(value, (list, tuple)):
        return " ".join(str(v) for v in value)
    return str(value)


def to_markdown(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None, floatfmt: str = ".3f"
) -> str:
    """A GitHub Markdown table of ``rows`` (columns: ``columns`` or the first row's keys).

    Examples:
        >>> print(to_markdown([{"method": "PPO", "energy_norm": 1.0}]))
        | method | energy_norm |
        | --- | --- |
        | PPO | 1.000 |
    """
    if not rows:
        return ""
    columns = list(columns or rows[0].keys())
    lines = ["| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(c, ""), floatfmt) for c in columns) + " |")
    return "\n".join(lines)


def to_csv(
    rows: Sequence[Mapping[str, Any]],
    path: str | None = None,
    columns: Sequence[str] | None = None,
) -> str:
    """``rows`` as CSV text (also written to ``path`` when given)."""
    if not rows:
        return ""
    columns = list(columns or rows[0].keys())
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_fmt(row.get(c, ""), ".6g") for c in columns])
    text = buf.getvalue()
    if path is not None:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
    return text
