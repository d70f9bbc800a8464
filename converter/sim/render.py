"""Headless rendering of a model state with MuJoCo's renderer (EGL or OSMesa; set ``MUJOCO_GL``)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from converter.errors import FrankmjError

CAMERAS = ("midsagittal", "oblique")


def can_render() -> bool:
    """Whether an offscreen renderer can be created on this machine (a GL backend: ``MUJOCO_GL``)."""
    try:
        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        with mujoco.Renderer(m, 8, 8):
            return True
    except Exception:
        return False


def render_state(model: mujoco.MjModel, qpos: np.ndarray, out_dir: str | Path, stem: str,
                 width: int = 640, height: int = 480) -> list[Path]:
    """Render ``qpos`` from the model's named cameras to ``out_dir/<stem>_<camera>.png``."""
    import imageio.v3 as iio

    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no GL backend on this machine
        raise FrankmjError(f"cannot create an offscreen renderer ({exc}); set MUJOCO_GL=egl or osmesa") from None
    option = mujoco.MjvOption()
    option.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # hide contact stops and vertex sites
    option.sitegroup[:] = [0, 0, 1, 0, 0, 0]  # show markers only
    paths = []
    with renderer:
        for cam in CAMERAS:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam) < 0:
                continue
            renderer.update_scene(data, camera=cam, scene_option=option)
            path = Path(out_dir) / f"{stem}_{cam}.png"
            iio.imwrite(path, renderer.render())
            paths.append(path)
    return paths
