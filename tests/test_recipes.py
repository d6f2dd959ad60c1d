"""Recipes: composition, validation, every method from the same graph, integration runs."""

from __future__ import annotations

import math

import pytest
import torch

from conftest import SHORT, TINY
from firl_torchrl.envs import list_tasks
from firl_torchrl.recipes import RecipeError, compose, train
from firl_torchrl.recipes.compare import load_actor, summary_rows, to_markdown
from firl_torchrl.recipes.config import CONF_DIR, group_options

METHODS = [
    "ppo",
    "ppo_finsler",
    "riemannian_ppo",
    "dist_ppo",
    "cvar_ppo",
    "quasimetric_ppo",
    "firl",
    "firl_nested",
]


def test_recipe_groups_cover_every_method_and_task():
    assert sorted(group_options("method")) == sorted(METHODS)
    assert set(list_tasks()) <= set(group_options("task"))
    assert (CONF_DIR / "config.yaml").is_file()


def test_every_method_recipe_shares_the_ppo_base_block_which_is_no_method():
    """conf/method/_ppo_base.yaml holds the shared loss/value block; it is not a choice."""
    assert "_ppo_base" not in group_options("method")
    with pytest.raises(RecipeError, match=r"unknown method '_ppo_base'"):
        compose(["method=_ppo_base"])
    for method in METHODS:
        text = (CONF_DIR / "method" / f"{method}.yaml").read_text()
        assert "  - _ppo_base" in text, method
        m = compose([f"method={method}", "ppo.clip_epsilon=0.3", "ppo.gamma=0.9"]).method
        assert (m.loss.clip_epsilon, m.value.gamma) == (0.3, 0.9), method
        assert "clip_epsilon" not in text and "gamma" not in text, method


def test_defaults_follow_the_torchrl_ppo_mujoco_recipe():
    # the discount is the task's (task.gamma): 0.99 on the MuJoCo tasks, 0.9975 on
    # DirectionalTerrain, the default task (docs/terrain_exact.md)
    assert compose(["method=firl"]).ppo.gamma == 0.9975
    cfg = compose(["method=firl", "task=SlopedHopper-12"])
    assert cfg.collector.frames_per_batch == 2048
    assert (cfg.ppo.epochs, cfg.ppo.mini_batch_size) == (10, 64)
    assert (cfg.optim.lr, cfg.ppo.gamma, cfg.ppo.lmbda, cfg.ppo.clip_epsilon) == (
        3e-4,
        0.99,
        0.95,
        0.2,
    )
    # alpha is set once, on the loss (its value estimator is the loss's own)
    assert cfg.method.loss.alpha == 0.1 and "alpha" not in cfg.method.value
    nested = compose(["method=firl_nested", "task=SlopedHopper-12"]).method
    assert (nested.num_quantiles, nested.loss.alpha) == (16, 0.1) and "alpha" not in nested.value
    # firl: the risk-premium learner (GAE on r + kappa, the event-head critic, a target critic)
    firl = compose(["method=firl"]).method
    assert (firl.critic, firl.loss.delay_value) == ("premium", True)
    assert firl.loss._target_ == "firl_torchrl.objectives.FiRLLoss"
    assert firl.value._target_ == "firl_torchrl.objectives.RiskPremiumGAE"
    assert firl.loss.alpha == 0.1 and "alpha" not in firl.value
    # firl_nested and dist_ppo: the nested-CVaR critic and actor (issue 9), with an entropy floor
    for name in ("firl_nested", "dist_ppo"):
        m = compose([f"method={name}"]).method
        assert (m.critic, m.loss.critic_target) == ("nested", "nested")
        assert m.value._target_ == "firl_torchrl.objectives.NestedCVaR"
        assert m.loss.entropy_coeff > 0 and m.loss.kappa == 0.0
    assert cfg.torch_threads == 1
    # the method nodes are TorchRL's own config classes (loss/ppo, value/gae) or ours
    ppo = compose(["method=ppo"])
    assert ppo.method.loss._target_.startswith("torchrl.trainers.algorithms.configs")
    assert ppo.method.value._target_.startswith("torchrl.trainers.algorithms.configs")
    assert ppo.method.finsler is None
    riem = compose(["method=riemannian_ppo"])
    assert (riem.method.finsler.w_drift, riem.method.finsler.w_friction) == (0.0, 0.0)
    assert riem.method.finsler.reward_coef == riem.task.cost_coef > 0


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["method=fril"], r"unknown method 'fril'; valid methods: \[.*'firl'.*Did you mean 'firl'"),
        (
            ["task=SlopedHoper-12"],
            r"unknown task 'SlopedHoper-12'; valid tasks: \[.*'SlopedHopper-12'",
        ),
        (["ppo.epochz=3"], r"unknown override 'ppo.epochz'.*valid keys there: \[.*'epochs'"),
        (
            ["method=firl", "method.loss.alphaa=0.2"],
            r"unknown override 'method.loss.alphaa'.*'alpha'",
        ),
        (["task.id=Nope"], r"unknown task_id 'Nope'"),
        (["torch_threads=-1"], r"torch_threads=-1 must be a positive integer"),
        (["torch_threads=0"], r"torch_threads=0 must be a positive integer"),
        (["+task.env_kwargs.slop_deg=3"], r"unknown task.env_kwargs \['slop_deg'\].*slope_deg"),
        (
            ["+task.train_env_kwargs.start_nois=1"],
            r"unknown task.train_env_kwargs \['start_nois'\].*start_noise",
        ),
        (["ppo.entropy_final=-0.1"], r"ppo.entropy_final=-0.1 must be a number >= 0"),
        (["ppo.entropy_anneal_frac=0"], r"ppo.entropy_anneal_frac=0.0 must be in \(0, 1\]"),
    ],
)
def test_bad_input_fails_before_training_naming_valid_choices(overrides, match, tmp_path):
    with pytest.raises(RecipeError, match=match):
        train(compose([*overrides, f"run_dir={tmp_path / 'run'}"]))
    assert not (tmp_path / "run").exists()


def test_train_env_kwargs_reach_the_training_envs_only(tmp_path):
    """task.train_env_kwargs update task.env_kwargs in the collector's envs; the saved run
    evaluates on task.env_kwargs alone (the task's own starts)."""
    from firl_torchrl.envs import make_env
    from firl_torchrl.recipes import graph
    from firl_torchrl.recipes.compare import evaluate_checkpoint

    overrides = [
        "task=DirectionalTerrain-contour",
        "+task.env_kwargs.horizon=40",
        "task.train_env_kwargs.start_noise=2.0",
    ]
    cfg = compose(overrides)
    assert graph.train_env_kwargs(cfg) == {"horizon": 40, "start_noise": 2.0}
    # the contour task's recipe trains on starts spread +-1.5 m; the main task on its own
    assert graph.train_env_kwargs(compose(overrides[:2])) == {"horizon": 40, "start_noise": 1.5}
    assert graph.train_env_kwargs(compose(["task=DirectionalTerrain"])) == {}
    train_env = graph.make_env_factory(cfg, 0)()
    y_train = train_env.reset()["task", "start_pos"][..., 1]
    train_env.close()
    eval_env = make_env(cfg.task.id, num_envs=64, seed=0, **cfg.task.env_kwargs)
    y_eval = eval_env.reset()["task", "start_pos"][..., 1]
    assert float(y_eval.abs().max()) <= 0.25 < float(y_train.abs().max()) <= 2.0
    res = train(compose([*overrides, *TINY, "max_iterations=1", f"run_dir={tmp_path}"]))
    saved = load_actor(res.run_dir)[1]
    assert dict(saved.task.train_env_kwargs) == {"start_noise": 2.0}
    out = evaluate_checkpoint(res.run_dir, episodes=4, seeds=(10000,))
    assert out["deterministic", "episodes", "cost"].shape == (1, 4)


@pytest.mark.parametrize("method", ["ppo", "firl"])
def test_the_entropy_bonus_anneals_linearly_then_holds(method, tmp_path):
    """ppo.entropy_final: from the loss's own coefficient to entropy_final over the first
    entropy_anneal_frac of the iterations, logged as train/entropy_coeff."""
    res = train(
        compose(
            [
                f"method={method}",
                f"run_dir={tmp_path}",
                "max_iterations=4",
                *TINY,
                "ppo.entropy_coeff=0.1",
                "method.loss.entropy_coeff=0.1",
                "ppo.entropy_final=0.02",
                "ppo.entropy_anneal_frac=0.5",
            ]
        )
    )
    got = [h["train/entropy_coeff"] for h in res.history]
    assert got == pytest.approx([0.1, 0.06, 0.02, 0.02])
    # without it the coefficient is the recipe's and is not logged
    res = train(compose([f"method={method}", f"run_dir={tmp_path}/c", "max_iterations=1", *TINY]))
    assert "train/entropy_coeff" not in res.history[-1]


def test_an_entropy_anneal_needs_a_scalar_coefficient():
    from firl_torchrl.recipes.train import entropy_schedule

    cfg = compose(["method=ppo", "ppo.entropy_final=0.0"])
    with pytest.raises(RecipeError, match=r"has no scalar entropy_coeff to anneal"):
        entropy_schedule(cfg, torch.nn.Linear(1, 1))
    assert entropy_schedule(compose(["method=ppo"]), torch.nn.Linear(1, 1)) is None


@pytest.mark.parametrize("method", METHODS)
def test_every_method_trains_from_the_same_graph(method, tmp_path):
    res = train(compose([f"method={method}", f"run_dir={tmp_path}", "max_iterations=2", *TINY]))
    assert res.iterations == 2 and res.frames == 128
    losses = {k: v for k, v in res.history[-1].items() if k.startswith("train/loss_")}
    assert {"train/loss_objective", "train/loss_critic"} <= set(losses)
    assert all(math.isfinite(v) for v in losses.values())
    quantile = method in ("dist_ppo", "firl_nested")
    out = res.critic.out_keys[0]
    assert out == ("state_value_quantiles" if quantile else "state_value")
    if method == "cvar_ppo":
        assert "train/cppo_lagrange" in res.history[-1]


@pytest.mark.parametrize("method", ["dist_ppo", "firl_nested"])
def test_the_documented_return_distribution_override_trains(method, tmp_path):
    # docs/recipes.md and method/dist_ppo.yaml: "one override away"; read from the yaml so
    # the comment cannot drift from what is tested
    line = next(
        ln
        for ln in (CONF_DIR / "method" / "dist_ppo.yaml").read_text().splitlines()
        if "one override away:" in ln
    )
    overrides = line.split("one override away:")[1].split()
    assert "value@method.value=cvar_gae" in overrides
    cfg = compose(
        [f"method={method}", f"run_dir={tmp_path}", "max_iterations=1", *TINY, *overrides]
    )
    assert cfg.method.value._target_.endswith("CVaRGAE")
    res = train(cfg)
    assert res.iterations == 1
    assert math.isfinite(res.history[-1]["train/loss_objective"])


def test_shaping_methods_train_on_the_finsler_shaped_reward(tmp_path):
    from firl_torchrl.recipes import graph

    for method, shaped in (("ppo", False), ("firl", True), ("riemannian_ppo", True)):
        cfg = compose([f"method={method}", *TINY])
        env = graph.make_env_factory(cfg, 0)()
        td = env.rollout(5)
        nxt = td["next"]
        if shaped:
            cost_key = "finsler_cost" if method == "firl" else "shaping_cost"
            expected = nxt["task_reward"] - cfg.task.cost_coef * nxt[cost_key]
            torch.testing.assert_close(nxt["reward"], expected)
            assert (nxt[cost_key] > 0).any()
        else:
            assert "task_reward" not in nxt.keys()
        assert ("episode", "finsler_cost") in nxt.keys(True)


def test_training_env_meters_what_the_loop_and_the_loss_read():
    """Cost and impact for the training window; the episode return only for CPPO."""
    from firl_torchrl.recipes import graph

    for method in ("firl", "cvar_ppo"):
        env = graph.make_env_factory(compose([f"method={method}", *TINY]), 0)()
        nxt = env.rollout(5)["next"]
        assert set(nxt["episode"].keys()) == {"finsler_cost", "peak_contact_force"}
        assert ("episode_reward" in nxt.keys()) == (method == "cvar_ppo")


@pytest.mark.parametrize("task", ["DirectionalTerrain", "SlopedHopper-12"])
@pytest.mark.parametrize("method", ["ppo", "firl", "firl_nested", "firl_nested+nested_q"])
def test_integration_losses_finite_and_checkpoint_loads(task, method, tmp_path):
    n_envs = 8 if task == "DirectionalTerrain" else 2
    method, _, critic = method.partition("+")
    res = train(
        compose(
            [
                f"method={method}",
                *([f"method.critic={critic}"] if critic else []),
                f"task={task}",
                f"run_dir={tmp_path}",
                "max_iterations=3",
                *TINY,
                f"task.num_envs={n_envs}",
            ]
        )
    )
    for row in res.history:
        for k, v in row.items():
            if k.startswith("train/loss_"):
                assert math.isfinite(v), (k, v)
    actor, cfg = load_actor(tmp_path)
    assert cfg.task.id == task
    for p, q in zip(actor.parameters(), res.actor.parameters()):
        assert torch.equal(p, q)


def test_summary_rows_mean_and_std_over_seeds():
    rows = summary_rows(
        [
            {"method": "ppo", "cvar_cost": 2.0, "success_rate": 1.0},
            {"method": "ppo", "cvar_cost": 4.0, "success_rate": 0.0},
            {"method": "firl", "cvar_cost": 1.0, "success_rate": 1.0},
        ],
        ["ppo", "firl"],
    )
    assert rows[0]["cvar_cost"] == 3.0 and rows[0]["cvar_cost_std"] == pytest.approx(math.sqrt(2))
    assert rows[1]["cvar_cost_std"] == 0.0 and rows[1]["seeds"] == 1


def test_a_cell_that_leaves_out_nan_seeds_says_how_many_it_averages():
    """energy/m is NaN for a seed that never moves forward: the cell's mean and std are over
    the other seeds, and the table says so instead of looking like agreeing seeds."""
    per_seed = [
        {"method": "ppo", "energy_per_metre": 4.0},
        {"method": "ppo", "energy_per_metre": math.nan},
        {"method": "firl", "energy_per_metre": 3.0},
        {"method": "firl", "energy_per_metre": 5.0},
    ]
    rows = summary_rows(per_seed, ["ppo", "firl"])
    assert rows[0]["energy_per_metre_n"] == 1 and rows[1]["energy_per_metre_n"] == 2
    md = to_markdown(rows, "T", [0, 1])
    ppo_line = next(line for line in md.splitlines() if line.startswith("| ppo"))
    firl_line = next(line for line in md.splitlines() if line.startswith("| firl"))
    assert "4.000 ± 0.000 (1 of 2 seeds)" in ppo_line
    assert "4.000 ± 1.414 |" in firl_line and "of 2 seeds" not in firl_line


def test_summary_rows_give_one_row_per_method_even_if_a_method_is_named_twice():
    per_seed = [
        {"method": m, "seed": s, "success_rate": v}
        for m, s, v in [("ppo", 0, 1.0), ("firl", 0, 0.5), ("firl", 1, 0.0)]
    ]
    rows = summary_rows(per_seed, ["ppo", "firl", "firl"])
    assert [r["method"] for r in rows] == ["ppo", "firl"]
    assert rows[1]["seeds"] == 2 and rows[1]["success_rate"] == 0.25


def test_the_table_gives_pooled_intervals_for_success_fall_and_cvar_and_mean_std_otherwise():
    from tensordict import TensorDict

    from firl_torchrl.evaluation import wilson_interval
    from firl_torchrl.recipes.compare import POOLED, pooled_intervals, to_markdown

    def run(method, seed, k):  # 100 episodes, k successes, one fall, costs 0..99
        success = torch.arange(100) < k
        eps = TensorDict(
            {"success": success, "fall": torch.arange(100) == 99, "cost": torch.arange(100.0)},
            [100],
        )
        return {
            "method": method,
            "seed": seed,
            "eval": TensorDict(
                {"deterministic": TensorDict({"episodes": eps.unsqueeze(0)}, [1])}, [1]
            ),
        }

    results = [run("ppo", 0, 90), run("ppo", 1, 80), run("firl", 0, 95)]
    pooled = pooled_intervals(results, ["ppo", "firl"])
    assert pooled["ppo"]["episodes"] == 200 and pooled["ppo"]["success_rate"] == 0.85
    assert (pooled["ppo"]["success_rate_ci_low"], pooled["ppo"]["success_rate_ci_high"]) == (
        wilson_interval(170, 200)
    )
    assert pooled["ppo"]["cvar_cost"] == pytest.approx(94.5)  # worst 10% of 2 x (0..99)
    per_seed = [
        {"method": "ppo", "success_rate": 0.9, "energy_norm": 1.0, "cvar_cost": 94.5},
        {"method": "ppo", "success_rate": 0.8, "energy_norm": 1.0, "cvar_cost": 94.5},
        {"method": "firl", "success_rate": 0.95, "energy_norm": 0.8, "cvar_cost": 94.5},
    ]
    rows = summary_rows(per_seed, ["ppo", "firl"], pooled)
    # the per-seed mean +- std stays (comparison.csv), the pooled values come beside it
    assert rows[0]["success_rate"] == pytest.approx(0.85)
    assert rows[0]["success_rate_std"] == pytest.approx(math.sqrt(0.005))
    for key in POOLED:
        assert rows[0][f"{key}_ci_low"] <= rows[0][f"{key}_pooled"] <= rows[0][f"{key}_ci_high"]
    md = to_markdown(rows, "T", seeds=[0, 1], baseline="ppo")
    lo, hi = wilson_interval(170, 200)
    ppo = next(ln for ln in md.splitlines() if ln.startswith("| ppo |")).split(" | ")
    assert ppo[1] == f"0.850 [{lo:.3f}, {hi:.3f}]"  # success: pooled [Wilson 95%]
    assert ppo[3] == "1.000 ± 0.000"  # energy (norm.): mean ± std over seeds
    assert "[" in ppo[5] and "±" not in ppo[5]  # CVaR_0.1 cost: pooled [bootstrap]
    caption = md.splitlines()[0]
    for words in (
        "Wilson 95% interval",
        "bootstrap 95%",
        "over episodes",
        "the episodes of seeds 0, 1",
        "mean ± std over seeds 0, 1",
    ):
        assert words in caption, words
    assert "energy divided by ppo's on the same task and seed" in md


def test_compare_runs_the_nested_critic_methods_of_the_demo_first():
    # the demo's two slow methods (nested critic) go to the pool first; the order key once
    # compared with the critic's old name ("quantile") and ran them last
    from firl_torchrl.recipes import compose, demo
    from firl_torchrl.recipes.compare import job_order

    critics = [compose([f"method={m}"]).method.critic for m in demo.METHODS for _ in demo.SEEDS]
    slow = [i for i, c in enumerate(critics) if c != "scalar"]
    assert {demo.METHODS[i // len(demo.SEEDS)] for i in slow} == {"dist_ppo", "firl"}
    order = job_order(critics)
    assert order[: len(slow)] == slow and sorted(order) == list(range(len(critics)))


def test_compare_in_parallel_jobs_keeps_method_and_seed_order(tmp_path):
    # jobs=2 runs the nested-critic method first; the results still come back per method
    from firl_torchrl.recipes.compare import compare

    res = compare(
        task="DirectionalTerrain",
        methods=["ppo", "firl"],
        seeds=[0, 1],
        episodes=4,
        out_dir=tmp_path,
        overrides=[
            *TINY,
            SHORT,
            "max_iterations=1",
            "method.num_quantiles=8",
            "task.eval_num_envs=4",
        ],
        jobs=2,
        figures=False,
    )
    assert [(r["method"], r["seed"]) for r in res.per_seed] == [
        ("ppo", 0),
        ("ppo", 1),
        ("firl", 0),
        ("firl", 1),
    ]
    assert [r["method"] for r in res.rows] == ["ppo", "firl"]
    assert all(0.0 <= r["success_rate"] <= 1.0 for r in res.per_seed)
    assert (tmp_path / "runs" / "firl-seed1" / "checkpoint.pt").is_file()


def test_sweep_slope_trains_at_each_angle_and_writes_the_figure(tmp_path):
    from firl_torchrl.recipes.sweep import sweep_slope

    res = sweep_slope(
        task="DirectionalTerrain",
        methods=["ppo"],
        slopes=[0.0, 12.0],
        seeds=[0],
        episodes=4,
        out_dir=tmp_path,
        overrides=[*TINY, SHORT, "max_iterations=1", "task.eval_num_envs=4"],
    )
    assert [(r["method"], r["slope_deg"]) for r in res.rows] == [("ppo", 0.0), ("ppo", 12.0)]
    assert all(0.0 <= r["success_rate"] <= 1.0 for r in res.rows)
    for name in ("sweep_slope.md", "sweep_slope.csv", "robustness.png"):
        assert (tmp_path / name).stat().st_size > 0
    # each run was trained on its own angle: the run folder's resolved config says so
    from omegaconf import OmegaConf

    for angle in (0.0, 12.0):
        cfg = OmegaConf.load(tmp_path / f"slope{angle:g}" / "runs" / "ppo-seed0" / "config.yaml")
        assert cfg.task.env_kwargs.slope_deg == angle


def test_compare_shows_runs_done_elapsed_and_a_line_per_finished_run(tmp_path, capsys):
    from firl_torchrl.recipes.compare import compare

    compare(
        task="DirectionalTerrain",
        methods=["ppo"],
        seeds=[0, 1],
        episodes=4,
        out_dir=tmp_path,
        overrides=[*TINY, SHORT, "max_iterations=1", "task.eval_num_envs=4"],
        figures=False,
    )
    captured = capsys.readouterr()
    text = captured.out + captured.err
    # the progress bar is shown (its text, not a duration, is what is checked)
    assert "2/2 runs" in text and "elapsed" in text
    for i, seed in ((1, 0), (2, 1)):
        line = next(ln for ln in text.splitlines() if f"ppo seed {seed}:" in ln)
        assert line.startswith(f"[{i}/2 runs, ") and "success" in line and "CVaR_0.1 cost" in line
