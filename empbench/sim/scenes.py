"""The built-in scenes, registered through the ``register_envs`` hook like any plugin's, and scene lookup.

``load_scene(x)`` takes a registered env name (``pendulum``, ``double_tunnel``, ``dmc:pendulum-swingup`` ...),
the path of any MJCF file with an actuator and an ``empbench:*`` channel block, or a Gymnasium id or dm_control task
with no channel of its own (``gymnasium:Reacher-v5``, ``dmc:reacher-easy``), whose channel is drafted
(:mod:`empbench.sim.draft`).
"""

from __future__ import annotations

import importlib.resources
import math
import os
from collections.abc import Callable
from pathlib import Path

from empbench.contract.hookspecs import hookimpl
from empbench.contract.scene import Scene

BUILTIN_XML = ("pendulum", "double_tunnel")
PI = math.pi

# Channels for dm_control suite tasks, whose MJCF we do not own. Same conventions as envs_xml/pendulum.xml:
# sigma = 0.05 in the normalised state, P = k*nu/3 (actions uniform on [-1, 1]), k = 5 steps of 0.1 s.
DMC_CHANNELS: dict[str, dict[str, object]] = {
    "pendulum-swingup": {
        "control_dt": 0.1, "horizon": 5, "action_low": [-1.0], "action_high": [1.0], "noise_std": 0.05,
        "power": 5 / 3, "state": "hinge.pos hinge.vel", "state_scale": [PI, 8.0], "state_wrap": [1, 0],
        "grid_low": [-PI, -8.0], "grid_high": [PI, 8.0], "grid_shape": [21, 21], "grid_mask": "none",
        "reset_low": [-PI, -8.0], "reset_high": [PI, 8.0], "start": [PI, 0.0], "episode_steps": 200,
        "frames": 2, "camera": "fixed",
    },
    "cartpole-balance": {
        "control_dt": 0.1, "horizon": 5, "action_low": [-1.0], "action_high": [1.0], "noise_std": 0.05,
        "power": 5 / 3, "state": "slider.pos hinge_1.pos slider.vel hinge_1.vel",
        "state_scale": [1.8, PI, 5.0, 8.0], "state_wrap": [0, 1, 0, 0],
        # the landscape is the (pole angle, pole velocity) slice with the cart centred and at rest
        "grid_low": [0.0, -PI, 0.0, -8.0], "grid_high": [0.0, PI, 0.0, 8.0], "grid_shape": [1, 21, 1, 21],
        "grid_mask": "none", "reset_low": [-1.0, -PI, -1.0, -4.0], "reset_high": [1.0, PI, 1.0, 4.0],
        "start": [0.0, 0.0, 0.0, 0.0], "episode_steps": 200, "frames": 2, "camera": "fixed",
    },
}


def builtin_xml_path(name: str) -> Path:
    """Path of a built-in MJCF shipped inside the package (``empbench/envs_xml`` in the wheel)."""
    try:
        folder = importlib.resources.files("empbench.envs_xml")
    except ModuleNotFoundError:  # a source tree that is not installed keeps its scenes at the top level
        folder = Path(__file__).resolve().parents[2] / "envs_xml"
    return Path(str(folder.joinpath(f"{name}.xml")))


def _xml_loader(name: str) -> Callable[[], Scene]:
    return lambda: Scene.from_xml_path(builtin_xml_path(name), name=name)


def _dmc_loader(task: str) -> Callable[[], Scene]:
    def load() -> Scene:
        import importlib

        domain = task.split("-")[0]
        module = importlib.import_module(f"dm_control.suite.{domain}")
        xml, assets = module.get_model_and_assets()
        scene = Scene.from_xml_string(xml.decode() if isinstance(xml, bytes) else xml, name=f"dmc:{task}",
                                      assets=assets, channel=DMC_CHANNELS[task], source=f"dm_control.suite.{domain}")
        # fast software rendering, as in empbench's own scenes
        scene.model.vis.quality.shadowsize = 0
        scene.model.vis.quality.offsamples = 0
        return scene

    return load


@hookimpl
def register_envs(register: Callable[..., None]) -> None:
    register("pendulum", _xml_loader("pendulum"),
             description="inverted pendulum, theta=0 upright, k=5 x 0.1 s, two stacked 64x64 frames")
    register("double_tunnel", _xml_loader("double_tunnel"),
             description="ball in a 20x20 box with a narrow and a wide tunnel (seed sec. 5.2), k=5, top-down frame")
    for task in DMC_CHANNELS:
        register(f"dmc:{task}", _dmc_loader(task), description=f"dm_control suite {task} with an empbench channel")


def is_path(name: str) -> bool:
    """An MJCF path rather than an env name: ends in .xml, or has a path separator and is no registered env
    (registered names may hold a '/', as ``suite/linear-2dof-k5`` does)."""
    if name.endswith(".xml"):
        return True
    if os.sep not in name:
        return False
    from empbench.contract.registry import get_plugins

    return name not in get_plugins().envs


def load_scene(name_or_path: str | os.PathLike[str]) -> Scene:
    """A scene by registered env name or MJCF path (see module docstring)."""
    from empbench.contract.registry import get_plugins

    text = os.fspath(name_or_path)
    if is_path(text):
        return Scene.from_xml_path(text)
    if text.startswith("gymnasium:") or (text.startswith("dmc:") and text not in get_plugins().envs):
        from empbench.sim.draft import drafted_scene

        return drafted_scene(text)
    return get_plugins().env(text).loader()
