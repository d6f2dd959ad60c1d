r"""Off-screen renders of the MuJoCo tasks: a scene at reset (``render_scene``,
``render_scenes``) and every step of a rollout as ``"pixels"`` (:class:`MujocoPixels`, what
TorchRL's ``VideoRecorder`` records), written as a GIF or a strip of frames (:func:`write_gif`,
:func:`frame_strip`).

Set ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment *before* Python starts; no display
is used.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from firl_torchrl import keys
from firl_torchrl.envs.registry import list_tasks, make_env

__all__ = ["MujocoPixels", "frame_strip", "render_scene", "render_scenes", "write_gif"]

_RENDER_VIEW = {  # task family -> (distance, azimuth, elevation, lookat offset)
    "Sloped": (4.0, 90.0, -8.0, (0.6, 0.0, -0.2)),
    "dmc/": (4.5, 90.0, -8.0, (0.8, 0.0, -0.2)),
    "SpotRamp": (6.5, 60.0, -18.0, (2.2, 0.0, 0.3)),
    "SpotStairs": (5.5, 60.0, -20.0, (1.8, 0.0, 0.3)),
    "SpotBeam": (7.5, 55.0, -28.0, (2.8, 0.0, -0.2)),
}


def render_scene(task_id: str, width: int = 800, height: int = 450, settle_steps: int = 5):
    """Off-screen RGB render (``[height, width, 3]`` uint8) of a MuJoCo task's scene at reset.

    Set ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment *before* Python starts; no
    display is used. The view is a side camera on the robot's start position; the robot is
    settled for ``settle_steps`` zero-action steps.

    Examples:
        >>> from firl_torchrl.envs.render import render_scene  # doctest: +SKIP
        >>> render_scene("SlopedHopper-12").shape  # doctest: +SKIP
        (450, 800, 3)
    """
    import mujoco

    from firl_torchrl.transforms import mujoco_handles

    env = make_env(task_id, seed=0)
    try:
        td = env.reset()
        for _ in range(settle_steps):
            td["action"] = torch.zeros(env.action_spec.shape, dtype=env.action_spec.dtype)
            td = env.step(td)["next"]
        model, data = mujoco_handles(env.base_env)[0]
        view = next(v for k, v in _RENDER_VIEW.items() if task_id.startswith(k))
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.azimuth, cam.elevation = view[:3]
        cam.lookat[:] = np.asarray(td[keys.ROOT_POS], dtype=float) + np.asarray(view[3])
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        option = mujoco.MjvOption()
        option.geomgroup[5] = 0  # the invisible reference planes (SpotStairs)
        with mujoco.Renderer(model, height, width) as renderer:
            renderer.update_scene(data, camera=cam, scene_option=option)
            return renderer.render().copy()
    finally:
        env.close()


def render_scenes(folder: str, tasks: list[str] | None = None) -> list[str]:
    """Save ``render_scene`` PNGs of ``tasks`` (default: every MuJoCo task) into ``folder``."""
    import os

    import matplotlib.image

    os.makedirs(folder, exist_ok=True)
    paths = []
    for task in tasks or [t for t in list_tasks() if not t.startswith("DirectionalTerrain")]:
        path = os.path.join(folder, task.replace("/", "_") + ".png")
        matplotlib.image.imsave(path, render_scene(task))
        paths.append(path)
    return paths


def _view(task_id: str) -> tuple:
    for k, v in _RENDER_VIEW.items():
        if task_id.startswith(k):
            return v
    raise ValueError(
        f"no camera view for task_id={task_id!r}: the MuJoCo tasks are "
        f"{[t for t in list_tasks() if not t.startswith('DirectionalTerrain')]}."
    )


class MujocoPixels(Transform):
    """Writes an off-screen RGB render of each sim under ``"pixels"`` (``[..., H, W, 3]``,
    uint8) at every reset and step of a batched MuJoCo env of this package.

    The camera is the task's side view of :func:`render_scene`, following each robot's root
    (``("physics", "root_pos")``, so put it after :class:`~firl_torchrl.MujocoKinematics`).
    It is what TorchRL's :class:`~torchrl.record.VideoRecorder` reads: append both to the env,
    roll out, then ``dump()`` (a batch of sims becomes a grid). Rendering is on the CPU
    (about 80 ms per 320x240 frame on these cores with EGL), so use it for a few evaluation
    episodes, never in training.

    Args:
        task_id: the task (picks the camera view).
        width, height: the frame size in pixels.
        out_key: where the frame is written.

    Examples:
        >>> from firl_torchrl.envs import make_env  # doctest: +SKIP
        >>> from firl_torchrl.envs.render import MujocoPixels  # doctest: +SKIP
        >>> env = make_env("SlopedHopper-12", num_envs=1)  # doctest: +SKIP
        >>> env.append_transform(MujocoPixels("SlopedHopper-12", 64, 48))  # doctest: +SKIP
        >>> env.rollout(3)["next", "pixels"].shape  # doctest: +SKIP
        torch.Size([1, 3, 48, 64, 3])
    """

    def __init__(
        self, task_id: str, width: int = 320, height: int = 240, out_key: str = "pixels"
    ) -> None:
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 16:
                raise ValueError(f"{name} must be an int >= 16 (pixels), got {name}={v!r}.")
        self.view = _view(task_id)
        super().__init__(in_keys=[keys.ROOT_POS], out_keys=[out_key])
        self.width, self.height = width, height
        self._renderers: list | None = None

    def _setup(self) -> None:
        import mujoco

        from firl_torchrl.transforms import mujoco_handles

        base = self.parent.base_env if self.parent is not None else None
        if base is None:
            raise RuntimeError("MujocoPixels renders an env's sims: append it to a TransformedEnv.")
        self._handles = mujoco_handles(base)
        self._renderers = []
        for model, _ in self._handles:
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
            self._renderers.append(mujoco.Renderer(model, self.height, self.width))
        self._option = mujoco.MjvOption()
        self._option.geomgroup[5] = 0  # the invisible reference planes (SpotStairs)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._cam.distance, self._cam.azimuth, self._cam.elevation = self.view[:3]

    def _render(self, td: TensorDictBase) -> TensorDictBase:
        if self._renderers is None:
            self._setup()
        root = td.get(keys.ROOT_POS).reshape(-1, 3).detach().cpu().numpy()
        frames = []
        for (_, data), renderer, pos in zip(self._handles, self._renderers, root):
            self._cam.lookat[:] = pos.astype(float) + np.asarray(self.view[3])
            renderer.update_scene(data, camera=self._cam, scene_option=self._option)
            frames.append(torch.from_numpy(renderer.render().copy()))
        pixels = torch.stack(frames).reshape(*td.batch_size, self.height, self.width, 3)
        td.set(self.out_keys[0], pixels)
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._render(next_tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._render(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*observation_spec.shape, self.height, self.width, 3),
            dtype=torch.uint8,
            device=observation_spec.device,
        )
        return observation_spec

    def close(self) -> None:
        for r in self._renderers or []:
            r.close()
        self._renderers = None


def _frames_hwc(video: torch.Tensor) -> np.ndarray:
    """``[T, H, W, 3]`` uint8 from a VideoRecorder video (``[1, T, 3, H, W]`` or ``[T, 3, H,
    W]``) or from frames already ``[T, H, W, 3]``."""
    v = video.detach().cpu()
    if v.ndim == 5:
        v = v[0]
    if v.ndim != 4:
        raise ValueError(f"video must be [T, 3, H, W] or [1, T, 3, H, W], got {tuple(v.shape)}.")
    if v.shape[1] == 3 and v.shape[-1] != 3:
        v = v.permute(0, 2, 3, 1)
    return v.to(torch.uint8).numpy()


def write_gif(video: torch.Tensor, path: str | Path, fps: float = 25.0) -> Path:
    """Write a video (``[1, T, 3, H, W]``, as ``VideoRecorder`` logs it, or ``[T, H, W, 3]``)
    as an animated GIF (Pillow), ``fps`` frames per second (a GIF stores each frame's
    duration in units of 10 ms, so the rate is rounded to the nearest); returns the path."""
    from PIL import Image

    if not fps > 0:
        raise ValueError(f"fps must be positive, got fps={fps!r}.")
    frames = [Image.fromarray(f) for f in _frames_hwc(video)]
    if not frames:
        raise ValueError("the video has no frames.")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(
        path, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0
    )
    return path


def frame_strip(
    video: torch.Tensor, path: str | Path, count: int = 6, labels: Sequence[str] | None = None
) -> Path:
    """Save ``count`` frames of a video, evenly spaced from the first to the last, side by
    side as one PNG (a strip for a page that shows no video); ``labels`` (one per frame)
    are written under each. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = _frames_hwc(video)
    if count < 1:
        raise ValueError(f"count must be >= 1, got count={count!r}.")
    idx = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    h, w = frames.shape[1:3]
    fig, axes = plt.subplots(1, len(idx), figsize=(2.2 * len(idx) * w / h, 2.6))
    for i, (ax, k) in enumerate(zip(np.atleast_1d(axes), idx)):
        ax.imshow(frames[k])
        ax.set_axis_off()
        if labels is not None:
            ax.set_title(labels[i], fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
