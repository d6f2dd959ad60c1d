"""``firl evaluate checkpoint=... video=<path>``: the first deterministic episode of a saved
run, rendered off screen (``MujocoPixels``) and recorded through TorchRL's ``VideoRecorder``;
a GIF, or a strip of frames, and the trajectory figure on DirectionalTerrain."""

from __future__ import annotations

import os

import pytest
import torch
from PIL import Image

from conftest import SHORT, TINY
from firl_torchrl.cli import main
from firl_torchrl.envs import make_env
from firl_torchrl.envs.render import MujocoPixels, frame_strip, write_gif
from firl_torchrl.recipes import compose, train
from firl_torchrl.recipes.compare import VIDEO_SKIP, record_video

pytestmark = pytest.mark.skipif(
    os.environ.get("MUJOCO_GL", "egl") not in ("egl", "osmesa"), reason="off-screen GL only"
)


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("hopper")
    overrides = ["task=SlopedHopper-12", "method=ppo", f"run_dir={run}", "max_iterations=1"]
    train(compose([*overrides, "compile=false", "collector.sync=true", *TINY]))
    return run


def test_pixels_follow_the_env_batch_and_spec():
    env = make_env("SlopedHopper-12", num_envs=2, seed=0)
    env.append_transform(MujocoPixels("SlopedHopper-12", 32, 24))
    td = env.rollout(3, break_when_any_done=False)
    px = td["next", "pixels"]
    assert px.shape == (2, 3, 24, 32, 3) and px.dtype == torch.uint8
    assert px.float().std() > 0  # a rendered scene, not a blank frame
    assert env.observation_spec["pixels"].shape == (2, 24, 32, 3)
    env.close()


def test_bad_arguments_name_themselves():
    with pytest.raises(ValueError, match="width"):
        MujocoPixels("SlopedHopper-12", width=4)
    with pytest.raises(ValueError, match="task_id"):
        MujocoPixels("DirectionalTerrain")


def test_gif_and_strip_of_an_episode(hopper_run, tmp_path):
    gif = record_video(hopper_run, tmp_path / "ep.gif", width=48, height=32)
    with Image.open(gif) as im:
        frames = im.n_frames
        assert im.size == (48, 32)
        # real time: VIDEO_SKIP steps of dt = 0.008 s per frame (a GIF counts in 10 ms)
        assert abs(im.info["duration"] - 1000 * VIDEO_SKIP * 0.008) <= 10
    assert frames >= 2
    strip = record_video(hopper_run, tmp_path / "ep.png", width=48, height=32)
    with Image.open(strip) as im:
        assert im.size[0] > im.size[1]  # frames side by side
    with pytest.raises(ValueError, match="video="):
        record_video(hopper_run, tmp_path / "ep.mp4")


def test_writers_take_the_recorders_layout(tmp_path):
    video = torch.randint(0, 255, (1, 5, 3, 16, 20), dtype=torch.uint8)  # [1, T, C, H, W]
    with Image.open(write_gif(video, tmp_path / "v.gif", fps=10)) as im:
        assert (im.n_frames, im.size, im.info["duration"]) == (5, (20, 16), 100)
    assert frame_strip(video, tmp_path / "s.png", count=3).exists()
    with pytest.raises(ValueError, match="fps"):
        write_gif(video, tmp_path / "v.gif", fps=0)


def test_cli_video_key(hopper_run, tmp_path, capsys):
    out = tmp_path / "cli.gif"
    assert main(["evaluate", f"checkpoint={hopper_run}", "episodes=2", f"video={out}"]) == 0
    assert out.exists() and f"video: {out}" in capsys.readouterr().out
    assert main(["evaluate", f"checkpoint={hopper_run}", f"video={tmp_path / 'x.mp4'}"]) == 2
    assert ".gif" in capsys.readouterr().err


def test_directional_terrain_draws_its_trajectory_figure(tmp_path):
    run = tmp_path / "terrain"
    train(compose([f"run_dir={run}", "max_iterations=1", SHORT, *TINY]))
    fig = record_video(run, tmp_path / "paths.png")
    with Image.open(fig) as im:
        assert im.size[0] > 100
    with pytest.raises(ValueError, match="png"):
        record_video(run, tmp_path / "paths.gif")


def test_the_shipped_policy_evaluates_and_records(tmp_path, capsys):
    """examples/policies/: the README's policy loads from its policy.pt alone (no checkpoint,
    no run folder), evaluates and records."""
    from pathlib import Path

    policy = (
        Path(__file__).resolve().parents[1]
        / "examples/policies/SlopedHopper-12-firl-seed0/policy.pt"
    )
    out = tmp_path / "ep.png"
    assert main(["evaluate", f"checkpoint={policy}", "episodes=1", f"video={out}"]) == 0
    assert out.exists() and "deterministic: success" in capsys.readouterr().out
