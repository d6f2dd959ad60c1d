"""benchmarks/reproduce.py: the resumable task x method x seed grid and its report."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest
import torch

from conftest import SHORT, TINY

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("reproduce", ROOT / "benchmarks" / "reproduce.py")
rp = importlib.util.module_from_spec(_spec)
sys.modules["reproduce"] = rp  # (dataclasses resolve the module by name)
_spec.loader.exec_module(rp)

#: 4 iterations of 64 frames, a checkpoint every 2: a run stopped after 2 resumes at 2
EXTRA = [*TINY, SHORT, "checkpoint.every=2", "task.eval_num_envs=4"]
FRAMES, EPISODES = 256, 4


def _runs(*methods: str) -> list:
    return [rp.Run("DirectionalTerrain", "DirectionalTerrain", m, 0) for m in methods]


def test_every_grid_names_recipes_that_compose():
    from firl_torchrl.recipes import compose

    hopper = [r.method for r in rp.GRIDS["hopper"].runs([0])]
    assert sorted(hopper) == sorted(rp.SEVEN) and hopper[:3] == ["ppo", "firl", "cvar_ppo"]
    assert len(rp.GRIDS["hopper"].runs()) == 21
    assert len(rp.GRIDS["walker_cheetah"].runs()) == 18
    assert len(rp.GRIDS["slope"].runs()) == 30 and len(rp.GRIDS["noise"].runs()) == 18
    assert len(rp.GRIDS["spot"].runs()) == 2
    # every method once, and one cell of each sweep (their cells differ in a number; the
    # other grids name plain task recipes, composed by tests/test_recipes.py)
    runs = rp.GRIDS["hopper"].runs([0])
    for name in ("slope", "noise"):
        cells = {r.label: r for r in rp.GRIDS[name].runs([0]) if r.method == "firl"}
        runs.append(list(cells.values())[-1])
    for run in runs:
        cfg = compose(rp.run_overrides(run, Path("/nonexistent"), 1000))
        assert cfg.method.name == run.method and cfg.collector.total_frames == 1000
        for key, value in run.sweep:
            assert cfg.task.env_kwargs[key] == value
    assert {r.sweep for r in rp.GRIDS["slope"].runs([0])} == {
        (("slope_deg", float(a)),) for a in (0, 3, 6, 9, 12)
    }
    # the entropy diagnostic: firl on the walker recipe, its entropy bonus alone set to 0
    (diag,) = rp.GRIDS["walker_entropy"].runs([0])
    cfg = compose(rp.run_overrides(diag, Path("/nonexistent"), 1000))
    base = compose(rp.run_overrides(rp.GRIDS["walker_cheetah"].runs([0])[2], Path("/x"), 1000))
    assert (diag.label, diag.method, cfg.task.id) == (rp.ENTROPY_LABEL, "firl", "SlopedWalker2d-5")
    # since 2026-12-25 the MuJoCo firl recipe has the diagnostic's 0 (task.firl); the calm runs
    # trained with the DirectionalTerrain bonus, which that task keeps
    assert cfg.method.loss.entropy_coeff == 0.0 and base.method.loss.entropy_coeff == 0.0
    terrain = compose(["method=firl", "task=DirectionalTerrain"])
    assert terrain.method.loss.entropy_coeff == 0.03
    assert len(rp.GRIDS["walker_entropy"].runs()) == 3


def test_the_entropy_diagnostic_is_its_own_section_not_a_task_table():
    assert "Not measured" in rp._entropy_section({})[-1]
    metrics = {
        "method": "firl",
        "seed": 0,
        "success_rate": 0.5,
        "fall_rate": 0.25,
        "distance": 8.0,
        f"{rp.STOCHASTIC}success_rate": 0.1,
        f"{rp.STOCHASTIC}fall_rate": 0.9,
    }
    hist = [{"train/entropy": "3.0"}, {"train/entropy": "-1.5"}]
    data = {
        "SlopedWalker2d-5": [{"metrics": metrics, "history": hist}],
        rp.ENTROPY_LABEL: [{"metrics": {**metrics, "success_rate": 0.75}, "history": hist}],
    }
    rows = [ln for ln in rp._entropy_section(data) if ln.startswith("| 0")]
    assert rows == [
        "| 0.03 | 0 | 0.500 | 0.250 | 8.00 | 0.100 | 0.900 | -1.50 |",
        "| 0 | 0 | 0.750 | 0.250 | 8.00 | 0.100 | 0.900 | -1.50 |",
    ]


def test_a_tiny_grid_runs_skips_finished_runs_and_resumes_a_stopped_one(tmp_path):
    root = tmp_path / "results"
    # a run stopped half way: 2 of its 4 iterations and a checkpoint, no metrics.csv
    stopped = rp.Run("DirectionalTerrain", "DirectionalTerrain", "firl", 0)
    folder = stopped.folder(root)
    from firl_torchrl.recipes import compose, train

    train(compose(rp.run_overrides(stopped, folder, FRAMES, [*EXTRA, "max_iterations=2"])))
    ckpt = torch.load(folder / "checkpoint.pt", weights_only=False)
    assert ckpt["iteration"] == 2 and not (folder / rp.FINISHED).exists()
    # the results folder moves to another machine / a fresh clone: only relative layout kept
    moved = tmp_path / "elsewhere" / "results"
    shutil.copytree(root, moved)
    shutil.rmtree(root)

    lines: list[str] = []
    out = rp.run_grid(_runs("ppo", "firl"), moved, FRAMES, EPISODES, extra=EXTRA, log=lines.append)
    assert [r["status"] for r in out] == ["done", "done"]
    rows = {r["row"]["method"]: r["row"] for r in out}
    assert rows["ppo"]["resumed"] == 0 and rows["firl"]["resumed"] == 1
    assert rows["firl"]["frames"] == FRAMES and rows["firl"]["iterations"] == 4
    new = stopped.folder(moved)
    hist = rp._read_csv(new / "history.csv")
    assert [int(h["iteration"]) for h in hist] == [1, 2, 3, 4]  # the first 2 from the checkpoint
    for name in ("metrics.csv", "episodes.csv", "episodes_stochastic.csv", "history.csv"):
        assert (new / name).stat().st_size > 0
    assert len(rp._read_csv(new / "episodes.csv")) == EPISODES
    # both policies evaluated on the same seeds: the stochastic one's metrics beside
    assert len(rp._read_csv(new / "episodes_stochastic.csv")) == EPISODES
    for r in rows.values():
        for k in ("success_rate", "fall_rate", "cvar_cost"):
            assert 0 <= r[rp.STOCHASTIC + k] < float("inf") and 0 <= r[k] < float("inf")
    assert any("(resumed)" in ln for ln in lines)

    # a rerun trains nothing: both runs are finished
    again = rp.run_grid(
        _runs("ppo", "firl"), moved, FRAMES, EPISODES, extra=EXTRA, log=lines.append
    )
    assert [r["status"] for r in again] == []
    assert lines[-1] == "2 of 2 runs finished before: skipped"
    # a grid of a larger budget refuses to skip them as its own
    with pytest.raises(ValueError, match=r"finished at 256 frames, but frames=512"):
        rp.run_grid(_runs("ppo", "firl"), moved, 2 * FRAMES, EPISODES, extra=EXTRA)

    # the report reads them back: the compare table with intervals, verdicts, the missing runs
    md = tmp_path / "results.md"
    rp.report(moved, md, tmp_path / "img", grids=())
    text = md.read_text()
    assert "python benchmarks/reproduce.py --report" in text
    assert "## DirectionalTerrain" in text and "| ppo | " in text and "| firl | " in text
    assert "The stochastic policy (sampled actions" in text and "| firl | 1 | " in text
    assert "not measured" in text  # no SlopedHopper-12 runs here
    assert (tmp_path / "img" / "results_DirectionalTerrain_pareto.png").is_file()
    assert "Robustness of the 12-deg policies (evaluation only)" in text and "Not measured" in text


def test_robustness_pass_evaluates_finished_runs_once(tmp_path, monkeypatch):
    """--robustness: every finished run with a checkpoint evaluated at each slope, both
    policies, resumable; the report's section reads the rows back."""
    monkeypatch.setattr(rp, "ROBUST_TASK", "DirectionalTerrain")
    monkeypatch.setattr(rp, "ROBUST_SLOPES", (0.0, 6.0))
    monkeypatch.setattr(rp, "ROBUST_NOISE", ())
    monkeypatch.setattr(rp, "ROBUST_TILT", (2.0,))
    monkeypatch.setattr(rp, "TILT_BLOCKS", 2)
    root = tmp_path / "results"
    rp.run_grid(_runs("ppo"), root, FRAMES, EPISODES, extra=EXTRA)
    lines: list[str] = []
    assert rp.run_robustness(root, EPISODES, log=lines.append) == 1
    rows = rp.load_robustness(root)
    assert [(r["slope_deg"], r["policy"]) for r in rows] == [
        (0.0, "deterministic"),
        (0.0, "stochastic"),
        (6.0, "deterministic"),
        (6.0, "stochastic"),
    ]
    assert all(r["method"] == "ppo" and r["episodes"] == EPISODES for r in rows)
    assert all(0 <= r["success_rate"] <= 1 and 0 <= r["fall_rate"] <= 1 for r in rows)
    # the tilt pass: the slopes drawn per block, the pooled episodes of both policies
    tilt = rp.load_robustness(root, rp.TILT_FILE)
    assert [(r["tilt_sd_deg"], r["policy"]) for r in tilt] == [
        (2.0, "deterministic"),
        (2.0, "stochastic"),
    ]
    slopes = rp.tilt_slopes(12.0, 2.0, 0)  # training seed 0's draw
    assert tilt[0]["slope_min_deg"] == min(slopes) and tilt[0]["slope_max_deg"] == max(slopes)
    assert len(set(slopes)) == 2 and rp.tilt_slopes(12.0, 2.0, 0) == slopes
    # the same draw at every sigma, scaled
    assert [12.0 + 2.5 * (a - 12.0) for a in slopes] == pytest.approx(rp.tilt_slopes(12.0, 5.0, 0))
    assert all(r["episodes"] == 2 * (EPISODES // 2) for r in tilt)
    assert rp.run_robustness(root, EPISODES) == 0  # resumable: done runs are not redone
    md = tmp_path / "results.md"
    rp.report(root, md, tmp_path / "img", grids=())
    text = md.read_text()
    assert "| ppo | 6 | 0 | 1 | " in text
    assert "Physical noise on the terrain normal" in text and "| ppo | 2 | " in text
    assert (tmp_path / "img" / "results_robustness_eval.png").is_file()


def test_the_report_marks_the_page_claims_from_the_numbers():
    def row(method, cvar, lo, hi, succ, slo, shi, energy, dist):
        return {
            "method": method,
            "cvar_cost_pooled": cvar,
            "cvar_cost_ci_low": lo,
            "cvar_cost_ci_high": hi,
            "success_rate_pooled": succ,
            "success_rate_ci_low": slo,
            "success_rate_ci_high": shi,
            "energy_norm": energy,
            "energy_norm_std": 0.01,
            "distance": dist,
            "fall_rate_pooled": 1.0 - succ,
        }

    rows = [
        row("ppo", 10.0, 9.0, 11.0, 0.82, 0.78, 0.85, 1.0, 5.0),
        row("cvar_ppo", 8.0, 7.0, 8.5, 0.85, 0.8, 0.9, 1.1, 4.0),
        row("firl", 6.0, 5.0, 6.5, 0.97, 0.95, 0.99, 0.85, 5.0),
    ]
    per_seed = [{"method": "firl", "energy_norm": e} for e in (0.84, 0.86, 0.85)]
    verdicts = [v for _, v, _ in rp.claims({"SlopedHopper-12": (rows, per_seed)})]
    assert verdicts == ["reproduced"] * 4
    rows[2] = row("firl", 9.5, 8.5, 10.5, 0.83, 0.8, 0.86, 1.02, 5.0)
    per_seed = [{"method": "firl", "energy_norm": e} for e in (0.99, 1.02, 1.05)]
    verdicts = [v for _, v, _ in rp.claims({"SlopedHopper-12": (rows, per_seed)})]
    assert verdicts == ["not reproduced"] * 3 + ["reproduced"]
    assert [v for _, v, _ in rp.claims({})] == ["not measured"] * 4
    # the success claim quotes docs/reference.md's aggregate (it said 82% / 98%), in the singular
    # for one seed
    assert "88.5% success" in rp.SUCCESS_CLAIM and "97.4%" in rp.SUCCESS_CLAIM
    one = rp.claims({"SlopedHopper-12": (rows, per_seed[:1])})
    assert "over 1 seed (" in one[1][2], one[1][2]


@pytest.mark.parametrize("argv", [["--grid", "nope"], ["--grid", "hopper", "--seeds", "a,b"]])
def test_bad_cli_input_exits_2(argv, capsys):
    with pytest.raises(SystemExit) as err:
        rp.main(argv)
    assert err.value.code == 2


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="ray (extra 'distributed') missing"
)
def test_the_grid_on_a_local_ray_cluster_writes_the_runs_csvs_in_the_driver(tmp_path):
    import ray

    root = tmp_path / "results"
    try:
        out = rp.run_grid(
            _runs("ppo", "firl"), root, 128, EPISODES, ray_address="local", extra=EXTRA
        )
    finally:
        ray.shutdown()
    assert sorted(r["status"] for r in out) == ["done", "done"]
    for run in _runs("ppo", "firl"):
        rows = rp._read_csv(run.folder(root) / rp.FINISHED)
        assert rows[0]["frames"] == 128 and rows[0]["method"] == run.method


def test_shaped_returns_take_off_what_the_shaping_transforms_take_in_training():
    import torch
    from tensordict import TensorDict

    eps = TensorDict(
        {
            "return": torch.tensor([[100.0, 50.0]]),
            "finsler_cost": torch.tensor([[0.8, 0.4]]),
            "fall": torch.tensor([[False, True]]),
        },
        [1, 2],
    )
    # per step cost_coef * F_t: summed, cost_coef / dt * sum F dt
    got = rp.shaped_returns(eps, cost_coef=0.05, dt=0.008)
    torch.testing.assert_close(got, torch.tensor([[95.0, 47.5]], dtype=torch.float64))
    got = rp.shaped_returns(eps, cost_coef=0.05, dt=0.008, fall_penalty=10.0)
    torch.testing.assert_close(got, torch.tensor([[95.0, 47.5 - 62.5]], dtype=torch.float64))


def test_the_objective_table_scores_every_method_on_the_tasks_training_reward():
    import torch
    from tensordict import TensorDict

    def rec(method, seed, ret):
        eps = TensorDict(
            {
                "return": torch.tensor([ret]),
                "finsler_cost": torch.full((1, len(ret)), 0.08),
                "fall": torch.zeros(1, len(ret), dtype=torch.bool),
            },
            [1, len(ret)],
        )
        return {"metrics": {"method": method, "seed": seed}, "episodes": eps}

    ret = [float(x) for x in range(10, 30)]
    recs = [rec("ppo", 0, ret), rec("firl", 1, ret), rec("firl", 0, [r + 10 for r in ret])]
    lines = rp.objective_table(recs, "SlopedHopper-12", ["ppo", "firl"])
    # SlopedHopper-12: cost_coef 0.05, dt 0.008 s: 0.05 / 0.008 * 0.08 = 0.5 off each episode
    assert "cost_coef 0.05 and dt 0.008 s" in " ".join(lines)
    assert lines[-2:] == [
        "| ppo | 19 (s0) | 10 (s0) |",
        "| firl | 29 (s0), 19 (s1) | 20 (s0), 10 (s1) |",
    ]


def test_stress_targets_count_seeds_and_judge_only_complete_methods():
    """stress_claims: "not measured" until every seed of a method is in; then seeds that
    reach the goal (success at least 5%, the tables' count) and pooled success decide."""

    def row(m, succ, lo, hi, cvar=100.0, clo=95.0, chi=105.0, en=1.0):
        return {
            "method": m,
            "success_rate_pooled": succ,
            "success_rate_ci_low": lo,
            "success_rate_ci_high": hi,
            "cvar_cost_pooled": cvar,
            "cvar_cost_ci_low": clo,
            "cvar_cost_ci_high": chi,
            "energy_norm": en,
            "energy_norm_std": 0.1,
        }

    def seeds(m, rates):
        return [{"method": m, "seed": k, "success_rate": r} for k, r in enumerate(rates)]

    tables = {
        "SlopedHopper-12-wind": (
            [row("ppo", 0.2, 0.15, 0.25), row("firl", 0.5, 0.45, 0.55, 60.0, 55.0, 64.0, 0.8)],
            seeds("ppo", [0.1, 0.0, 0.5]) + seeds("firl", [0.4, 0.3, 0.8]),
        ),
        "SlopedWalker2d-5-wind": (
            [row("ppo", 0.6, 0.55, 0.65), row("firl", 0.3, 0.25, 0.35)],
            # 0.04 is under the tables' 5%: that seed does not reach the goal
            seeds("ppo", [0.6, 0.6, 0.6]) + seeds("firl", [0.3, 0.04, 0.6]),
        ),
    }
    got = {t: (v, n) for t, v, n in rp.stress_claims(tables)}
    hop = [v for t, (v, _) in got.items() if t.startswith("SlopedHopper-12-wind")]
    assert hop == ["met", "met", "met"]  # seeds 3 >= 2, success, CVaR 0.60x apart, energy 0.8
    walker = got[
        "SlopedWalker2d-5-wind: firl reaches the goal on at least as many seeds as "
        "ppo, and its pooled success is at least ppo's"
    ]
    assert walker[0] == "not met" and "2 of 3 seeds, ppo on 3 of 3" in walker[1]
    cheetah = [v for t, (v, n) in got.items() if t.startswith("SlopedHalfCheetah-5-wind")]
    assert cheetah == ["not measured"]
    rule = [v for t, (v, n) in got.items() if "shaping rule" in t]
    assert rule == ["not measured"]  # no ppo_finsler seeds
