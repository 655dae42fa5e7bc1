"""empbench: a benchmark and plugin framework for estimating empowerment in MuJoCo scenes.

Importing empbench picks a headless OpenGL backend for MuJoCo (EGL, then OSMesa, unless ``MUJOCO_GL`` is set),
lets Mesa's software rasteriser draw in the calling thread (``LP_NUM_THREADS=0`` unless set) and registers the
gymnasium ids ``empbench/Pendulum-v0`` and ``empbench/DoubleTunnel-v0``. ``empbench.run`` and ``empbench.load`` are
the Python API (:mod:`empbench.api`); ``empbench.load_scene`` gives any env's scene (drafting the channel of a
Gymnasium or dm_control model that has none, ``empbench.draft``). All empowerment values are in nats.
"""

from empbench.sim.rendering import choose_gl_backend, draw_in_calling_thread

GL_BACKEND = choose_gl_backend()  # must run before the first `import mujoco`
draw_in_calling_thread()  # before the first GL context: small frames draw ~3x faster without llvmpipe's threads

from empbench.contract.hookspecs import hookimpl  # noqa: E402
from empbench.contract.registry import empbench_version, lazy_exports  # noqa: E402
from empbench.sim.envs import register_gymnasium_envs  # noqa: E402

register_gymnasium_envs()
__version__ = empbench_version()
# the Python API (empbench.api), loaded on first use so that `import empbench` stays light
__getattr__ = lazy_exports({"run": "empbench.api:run", "load": "empbench.api:load",
                            "load_scene": "empbench.sim.scenes:load_scene", "draft": "empbench.sim.draft:draft"})

__all__ = ["hookimpl", "draft", "load", "load_scene", "run", "__version__", "GL_BACKEND"]
