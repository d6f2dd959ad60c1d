"""Overlapped collection (``collector.sync=false``) and the speed keys' ``auto``.

The overlapped loop trains, checkpoints and resumes exactly, and stops cleanly on SIGINT
(the checkpoint is written, the collector worker exits); the exact path
(``collector.sync=true``) is bit-reproducible; ``auto`` resolves as documented.
"""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from conftest import TINY
from firl_torchrl.recipes import checkpoint as ckpts
from firl_torchrl.recipes import compose, train
from firl_torchrl.recipes.config import RecipeError
from firl_torchrl.recipes.speed import AUTO_MIN_ITERATIONS, resolve_speed

HOPPER = ("method=firl", "task=SlopedHopper-12", *TINY, "checkpoint.every=2")
OVERLAP = ("collector.sync=false", "collector.num_workers=1")


def _run(tmp_path: Path, name: str, *overrides: str):
    return train(compose([*HOPPER, f"run_dir={tmp_path / name}", *overrides]))


def _same_weights(a, b) -> bool:
    sa, sb = a.loss.state_dict(), b.loss.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_overlapped_loop_trains_and_resumes_exactly(tmp_path):
    """4 iterations straight = 2 iterations, then resumed to 4: the checkpoint carries the
    weights the next batch is collected with (those before the last update)."""
    from firl_torchrl.cli import load_resume_config

    straight = _run(tmp_path, "straight", *OVERLAP, "max_iterations=4")
    assert straight.iterations == 4 and straight.frames == 4 * 64
    losses = [r["train/loss_objective"] for r in straight.history]
    assert all(torch.isfinite(torch.tensor(losses)))
    cfg = ckpts.load_checkpoint(tmp_path / "straight")["config"]
    assert "sync: false" in cfg  # the run folder records what it ran

    _run(tmp_path, "split", *OVERLAP, "max_iterations=2")
    ckpt = ckpts.load_checkpoint(tmp_path / "split")
    assert ckpt["iteration"] == 2 and ckpt["behaviour_actor"] is not None
    resumed = train(load_resume_config(str(tmp_path / "split"), ["max_iterations=4"]))
    assert resumed.iterations == 4
    assert _same_weights(straight, resumed)
    assert [r["train/loss_objective"] for r in resumed.history] == losses


def test_the_policy_lag_is_one_update(tmp_path, monkeypatch):
    """Batch k is collected with the weights after k - 1 updates (batch 0 and 1 with the
    initial ones); the sync loop collects batch k after k updates."""
    from firl_torchrl.recipes import overlap

    sent: list[tuple[int, torch.Tensor]] = []
    send = overlap.OverlapCollector.send

    def spy(self, index, weights, seed=None):
        sent.append((index, weights.clone()))
        return send(self, index, weights, seed)

    monkeypatch.setattr(overlap.OverlapCollector, "send", spy)
    res = _run(tmp_path, "lag", *OVERLAP, "max_iterations=3")
    assert [i for i, _ in sent] == [0, 1, 2]
    assert torch.equal(sent[0][1], sent[1][1])  # batch 1: still the initial weights
    assert not torch.equal(sent[1][1], sent[2][1])  # batch 2: after one update
    final = overlap.flat_parameters(res.actor)
    assert not torch.equal(sent[2][1], final)


def test_sync_is_bit_reproducible(tmp_path):
    a = _run(tmp_path, "a", "collector.sync=true", "max_iterations=2")
    b = _run(tmp_path, "b", "collector.sync=true", "max_iterations=2")
    assert _same_weights(a, b)
    assert a.history[-1]["train/loss_objective"] == b.history[-1]["train/loss_objective"]


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(c) for c in text]
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.fixture
def sigint_raises():
    """SIGINT -> KeyboardInterrupt in this process, whatever it inherited (a pytest started
    as a `cmd &` job of a non-interactive shell ignores SIGINT), restored afterwards."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("sync", ["true", "false"])
def test_sigint_inside_the_loss_stops_at_an_iteration_boundary(tmp_path, monkeypatch, sync,
                                                              sigint_raises):  # fmt: skip
    """A Ctrl-C that lands inside the critic's forward (inside the loss's TensorDict
    ``to_module`` block, where a raised KeyboardInterrupt turns into tensordict's "Converting a
    tensordict to boolean" RuntimeError) stops the run after the iteration in hand, with the
    checkpoint of the iterations it completed."""

    graph = importlib.import_module("firl_torchrl.recipes.graph")

    build = graph.make_modules
    calls = {"n": 0}

    def built(cfg, seed):
        actor, critic, loss, advantage = build(cfg, seed)

        def ctrl_c(module, args, out):
            if torch.is_grad_enabled() and not calls["n"]:  # the first loss (not the GAE)
                calls["n"] += 1
                os.kill(os.getpid(), signal.SIGINT)

        critic.register_forward_hook(ctrl_c)
        return actor, critic, loss, advantage

    monkeypatch.setattr(graph, "make_modules", built)
    res = _run(tmp_path, "run", f"collector.sync={sync}", "collector.num_workers=1",
               "compile=false", "max_iterations=50")  # fmt: skip
    assert res.interrupted and res.iterations == 1
    assert ckpts.load_checkpoint(tmp_path / "run")["iteration"] == 1
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# long (outside CI). It once ended its 1000 iterations with exit 0 instead of 130 after the
# SIGINT (idle machine, clean clone, 2026-12-18): that pytest ran as a `cmd &` job of a
# non-interactive shell, which starts with SIGINT ignored; the CLI inherited SIG_IGN, Python
# then installs no KeyboardInterrupt handler and the SIGINT was lost (reproduced 2026-12-23).
# The child now starts with SIGINT at its default, as a terminal's foreground job has it.
@pytest.mark.long
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc")
def test_sigint_writes_a_checkpoint_and_stops_the_worker(tmp_path):
    """Ctrl-C (SIGINT to the whole process group): the learner writes its checkpoint, the
    collector worker is shut down, the run resumes."""
    run = tmp_path / "run"
    args = [*HOPPER, *OVERLAP, "compile=false", "checkpoint.every=1", "max_iterations=1000"]
    args.append(f"run_dir={run}")
    proc = subprocess.Popen(
        [sys.executable, "-m", "firl_torchrl.cli", "train", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's job
        preexec_fn=_default_sigint,  # not an inherited SIG_IGN (see above)
    )
    try:
        deadline = time.monotonic() + 300
        while not (run / "checkpoint.pt").is_file():  # a few iterations in
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no checkpoint within 300 s"
            time.sleep(0.5)
        workers = _children(proc.pid)
        assert workers, "no collector worker process"
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    from firl_torchrl.cli import EXIT_INTERRUPTED

    assert proc.returncode == EXIT_INTERRUPTED, out
    assert "interrupted after" in out and f"resume={run}" in out
    assert not [w for w in workers if _alive(w)]

    ckpt = ckpts.load_checkpoint(run)
    assert ckpt["iteration"] >= 1


# ------------------------------------------------------------------------- auto
def test_auto_takes_the_fast_path_for_long_mujoco_runs_only():
    long = f"max_iterations={AUTO_MIN_ITERATIONS}"
    # collector.sync defaults to auto (learning parity with the lag, 2026-12-23)
    default = resolve_speed(compose(["task=SlopedHopper-12", long]))
    assert default.collector.sync is False and default.optim.fused is True
    fast = resolve_speed(compose(["task=SlopedHopper-12", long, "collector.sync=auto"]))
    assert fast.collector.sync is False and fast.optim.fused is True
    assert fast.collector.num_workers >= 1
    for overrides in (
        ["task=DirectionalTerrain", long],
        ["task=SlopedHopper-12", *TINY, "max_iterations=3"],
    ):
        exact = resolve_speed(compose(overrides))
        assert exact.collector.sync is True and exact.compile is False
        assert exact.optim.fused is False and exact.collector.num_workers == 1
    pinned = resolve_speed(
        compose(["task=SlopedHopper-12", long, "compile=false", "collector.sync=auto"])
    )
    assert pinned.compile is False and pinned.collector.sync is False


def test_auto_workers_follow_the_cores():
    from firl_torchrl.recipes.speed import auto_workers

    assert [auto_workers(8, c, overlapped=True) for c in (1, 2, 3, 5, 16)] == [1, 1, 2, 4, 8]
    assert auto_workers(6, 4, overlapped=True) == 3 and auto_workers(6, 4, False) == 3


@pytest.mark.parametrize(
    "override, key",
    [
        ("collector.sync=sometimes", "collector.sync"),
        ("optim.fused=maybe", "optim.fused"),
        ("compile=1", "compile"),
    ],
)
def test_bad_speed_keys_name_the_key(override, key):
    with pytest.raises(RecipeError, match=key.replace(".", r"\.")):
        resolve_speed(compose(["task=SlopedHopper-12", override]))


def test_overlap_with_ray_says_to_use_sync():
    with pytest.raises(RecipeError, match="collector.sync=true"):
        resolve_speed(compose(["collector=ray", "collector.sync=false"]))
