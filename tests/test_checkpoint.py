"""Checkpoints: atomic writes, exact resume, non-finite losses, missing checkpoints."""

from __future__ import annotations

import pytest
import torch

from conftest import TINY
from firl_torchrl.recipes import NonFiniteLossError, compose, graph, train
from firl_torchrl.recipes import checkpoint as ckpts


def _cfg(tmp_path, name, *extra):
    return compose(["method=firl", f"run_dir={tmp_path / name}", *TINY, *extra])


def test_save_is_atomic_when_the_write_crashes(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    ckpts.save_checkpoint(path, {"iteration": 1, "w": torch.ones(3)})
    real_save = torch.save

    def crashing_save(obj, f, *args, **kwargs):
        f.write(b"partial bytes of a torch file")  # the process dies mid-write
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crashing_save)
    with pytest.raises(OSError, match="disk full"):
        ckpts.save_checkpoint(path, {"iteration": 2, "w": torch.zeros(3)})
    monkeypatch.setattr(torch, "save", real_save)
    ckpt = ckpts.load_checkpoint(tmp_path)
    assert ckpt["iteration"] == 1
    assert torch.equal(ckpt["w"], torch.ones(3))
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]  # no temp file left


def test_a_run_killed_during_a_checkpoint_write_keeps_the_last_good_one(tmp_path, monkeypatch):
    cfg = _cfg(tmp_path, "run", "checkpoint.every=1", "max_iterations=3")
    calls = {"n": 0}
    real_save = torch.save

    def save(obj, f, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] >= 2:  # the second checkpoint (after iteration 2) dies mid-write,
            f.write(b"garbage")  # and so does any later write (the process is gone)
            raise SystemExit("killed")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save)
    with pytest.raises(SystemExit):
        train(cfg)
    monkeypatch.setattr(torch, "save", real_save)
    ckpt = ckpts.load_checkpoint(tmp_path / "run")
    assert ckpt["iteration"] == 1
    assert sorted(p.name for p in (tmp_path / "run").glob("*.pt*")) == ["checkpoint.pt"]


@pytest.mark.parametrize("method", ["ppo", "firl"])
def test_resume_matches_the_uninterrupted_run_weight_for_weight(tmp_path, method):
    extra = [f"method={method}", "checkpoint.every=2"]
    straight = train(_cfg(tmp_path, "straight", *extra, "max_iterations=4"))
    first = train(_cfg(tmp_path, "split", *extra, "max_iterations=2"))
    assert first.iterations == 2
    from firl_torchrl.cli import load_resume_config

    resumed = train(load_resume_config(str(tmp_path / "split"), ["max_iterations=4"]))
    assert resumed.iterations == 4 and resumed.frames == straight.frames
    a, b = straight.loss.state_dict(), resumed.loss.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k

    # and the logged metrics of iterations 3-4 are the same numbers (timings aside)
    def metrics(history):
        return [{k: v for k, v in row.items() if not k.startswith("fps")} for row in history]

    assert metrics(straight.history[2:]) == metrics(resumed.history[2:])


def test_non_finite_loss_stops_with_iteration_and_key(tmp_path, monkeypatch):
    make_loss = graph.make_loss

    class Poisoned(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner, self.calls = inner, 0

        def make_value_estimator(self, *args, **kwargs):  # (the recipe builds the loss's own)
            return self.inner.make_value_estimator(*args, **kwargs)

        @property
        def value_estimator(self):
            return self.inner.value_estimator

        def forward(self, td):
            out = self.inner(td)
            self.calls += 1
            if self.calls > 2:  # iteration 2 (2 minibatch updates per iteration in TINY)
                out.set("loss_critic", out["loss_critic"] * float("nan"))
            return out

    monkeypatch.setattr(graph, "make_loss", lambda cfg, a, c: Poisoned(make_loss(cfg, a, c)))
    cfg = _cfg(tmp_path, "nan", "checkpoint.every=1", "max_iterations=5", "ppo.epochs=1")
    with pytest.raises(NonFiniteLossError, match="iteration 2: loss_critic") as err:
        train(cfg)
    assert (err.value.iteration, err.value.key) == (2, "loss_critic")
    assert ckpts.load_checkpoint(tmp_path / "nan")["iteration"] == 1  # last good one kept


def test_resume_from_a_folder_without_checkpoint_says_so(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no checkpoint in"):
        train(_cfg(tmp_path, "x", f"resume={tmp_path / 'empty'}"))


def test_resume_cuts_the_csv_logs_back_to_the_checkpoint(tmp_path, monkeypatch):
    """A run killed after its last checkpoint logged iterations the resumed run logs again."""
    save = ckpts.save_checkpoint

    def killed_at_exit(path, state):  # SIGKILL after iteration 3: no exit checkpoint
        if state["iteration"] % 2:
            return path
        return save(path, state)

    monkeypatch.setattr(ckpts, "save_checkpoint", killed_at_exit)
    first = train(_cfg(tmp_path, "run", "method=ppo", "checkpoint.every=2", "max_iterations=3"))
    monkeypatch.setattr(ckpts, "save_checkpoint", save)
    assert first.iterations == 3 and ckpts.load_checkpoint(tmp_path / "run")["iteration"] == 2
    files = sorted((tmp_path / "run" / "logs").glob("*/scalars/*.csv"))
    assert files
    steps = [int(line.split(",")[0]) for line in files[0].read_text().splitlines()]
    assert steps == [64, 128, 192]  # iteration 3 is in the log, not in the checkpoint

    from firl_torchrl.cli import load_resume_config

    train(load_resume_config(str(tmp_path / "run"), ["max_iterations=5"]))
    for f in files:
        steps = [int(line.split(",")[0]) for line in f.read_text().splitlines()]
        assert steps == [64 * i for i in range(1, 6)], (f.name, steps)


def test_a_garbage_checkpoint_says_it_is_not_a_firl_checkpoint(tmp_path):
    for content in (b"", b"\x80\x04 not a torch file"):
        (tmp_path / "checkpoint.pt").write_bytes(content)
        with pytest.raises(ValueError, match="is not a firl checkpoint") as err:
            ckpts.load_checkpoint(tmp_path)
        assert str(tmp_path / "checkpoint.pt") in str(err.value)
    torch.save({"weights": torch.ones(2)}, tmp_path / "checkpoint.pt")  # torch, not firl
    with pytest.raises(ValueError, match="is not a firl checkpoint"):
        ckpts.load_checkpoint(tmp_path)
