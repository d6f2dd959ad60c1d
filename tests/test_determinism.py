"""Training and comparison are bit-reproducible on one machine (same commit, same packages).

The demo table is the output of one commit: these tests pin what does *not* change it (running
twice, the process pool, the caller's torch thread count, other load on the machine; the
recipe's ``torch_threads`` pins the intra-op threads of every run).
"""

from __future__ import annotations

import torch

from conftest import SHORT, TINY
from firl_torchrl.recipes import compose, train
from firl_torchrl.recipes.compare import compare

#: metrics that measure time, not learning
TIMING = ("fps", "fps_collect")
RUN = [*TINY, "max_iterations=3", "checkpoint.every=2", "method.num_quantiles=8"]


def _same(a: list[dict], b: list[dict]) -> bool:
    """Rows equal key for key, ``NaN`` equal to ``NaN``."""

    def eq(x, y):
        return x == y or (isinstance(x, float) and isinstance(y, float) and x != x and y != y)

    return len(a) == len(b) and all(
        r.keys() == s.keys() and all(eq(r[k], s[k]) for k in r) for r, s in zip(a, b)
    )


def _rows(history: list[dict[str, float]]) -> list[dict[str, float]]:
    return [{k: v for k, v in row.items() if k not in TIMING} for row in history]


def test_a_training_run_repeats_bit_for_bit_whatever_the_callers_thread_count(tmp_path):
    runs = []
    for i, threads in enumerate((1, 2)):
        torch.set_num_threads(threads)  # train() sets cfg.torch_threads (1) itself
        try:
            cfg = compose(["method=firl", "seed=3", f"run_dir={tmp_path}/run{i}", *RUN])
            runs.append(train(cfg))
        finally:
            torch.set_num_threads(1)
    a, b = runs
    assert _rows(a.history) == _rows(b.history) and len(a.history) == 3
    for net in ("actor", "critic"):
        sa, sb = getattr(a, net).state_dict(), getattr(b, net).state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa), net


def test_compare_gives_the_same_per_seed_rows_with_one_job_or_a_pool_of_two(tmp_path):
    kwargs = dict(
        task="DirectionalTerrain",
        methods=["ppo", "firl"],
        seeds=[0],
        episodes=4,
        overrides=[*RUN, SHORT, "max_iterations=2", "task.eval_num_envs=4"],
        figures=False,
        progress=False,
    )
    one = compare(out_dir=tmp_path / "one", jobs=1, **kwargs)
    pool = compare(out_dir=tmp_path / "pool", jobs=2, **kwargs)
    # NaN-aware (energy_per_metre is NaN when an episode makes no progress): the same numbers
    assert _same(one.per_seed, pool.per_seed)
    for m in kwargs["methods"]:
        assert [_rows(h) for h in one.histories[m]] == [_rows(h) for h in pool.histories[m]]
