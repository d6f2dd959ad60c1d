r"""Off-screen renders of the MuJoCo tasks' scenes (``render_scene``, ``render_scenes``).

Set ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment *before* Python starts; no display
is used.
"""

from __future__ import annotations

import numpy as np
import torch

from firl_torchrl import keys
from firl_torchrl.envs.registry import list_tasks, make_env

__all__ = ["render_scene", "render_scenes"]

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
