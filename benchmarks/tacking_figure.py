"""Figure ``docs/img/tacking.png``: the Finsler distance field on a slope and the cheapest paths.

Two slopes of the same lattice (31 rows uphill x 11 columns across): a gentle one, where the
cheapest path from the bottom to the top goes straight, and a steep one (above the critical
grade of the grade-dependent drift, ``grade_gain > 0``), where it tacks. Left/right panels show
``d_F(source, .)`` with the path drawn on top; the printed table gives the path cost, the
direct-climb cost and the number of direction changes.

Run: ``python benchmarks/tacking_figure.py``
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from firl_torchrl.geometry.distance import critical_grade, finsler_distance  # noqa: E402

ROWS, COLS, GAIN = 31, 11, 4.0


def lateral_turns(path: list[tuple[int, int]]) -> int:
    """How often the path's across-slope direction changes sign."""
    steps = [b[1] - a[1] for a, b in zip(path, path[1:]) if b[1] != a[1]]
    return sum(1 for s, t in zip(steps, steps[1:]) if (s > 0) != (t > 0))


def main() -> None:
    torch.set_num_threads(1)
    g_star = critical_grade(w_energy=1.0, w_drift=1.0, grade_gain=GAIN)
    fig, axes = plt.subplots(1, 2, figsize=(8, 6), constrained_layout=True)
    print(f"critical grade g* = {g_star:.3f}")
    print("| slope (grade) | path cost | direct climb | lateral turns |")
    print("|---|---:|---:|---:|")
    for ax, factor, label in ((axes[0], 0.4, "gentle"), (axes[1], 3.0, "steep")):
        grade = factor * g_star
        height = grade * torch.arange(ROWS, dtype=torch.float64)[:, None].expand(ROWS, COLS)
        src, dst = (0, COLS // 2), (ROWS - 1, COLS // 2)
        res = finsler_distance(height, source=src, target=dst, grade_gain=GAIN)
        direct = finsler_distance(
            height[:, COLS // 2 : COLS // 2 + 1].contiguous(),
            source=(0, 0),
            target=(ROWS - 1, 0),
            grade_gain=GAIN,
        )
        turns = lateral_turns(res.path)
        print(
            f"| {label} ({grade:.2f}) | {res.distance[dst].item():.1f} | "
            f"{direct.distance[ROWS - 1, 0].item():.1f} | {turns} |"
        )
        im = ax.imshow(res.distance.numpy(), origin="lower", cmap="viridis", aspect="auto")
        rows, cols = zip(*res.path)
        ax.plot(cols, rows, color="white", lw=2, marker="o", ms=2)
        ax.set_title(
            f"{label} slope, grade {grade:.2f}\n{turns} tacks, cost {res.distance[dst]:.0f}"
        )
        ax.set_xlabel("across the slope (cells)")
        ax.set_ylabel("uphill (cells)")
        fig.colorbar(im, ax=ax, label="d_F from the bottom cell")
    out = Path("docs/img/tacking.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
