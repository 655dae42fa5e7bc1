"""The suite's tasks as envs: registered through the ``register_envs`` hook under ``suite/<family>-<variant>``, so a
task works wherever an env name goes (``empbench run analytic suite/linear-2dof-k5``)."""


from __future__ import annotations

from collections.abc import Callable

from empbench.contract.hookspecs import hookimpl
from empbench.suite.tasks import Task, all_tasks


def _loader(t: Task) -> Callable[[], object]:
    def load() -> object:
        from empbench.contract.scene import Scene

        return Scene.from_xml_string(t.mjcf(), name=t.name, source=t.name)

    return load


@hookimpl
def register_envs(register: Callable[..., None]) -> None:
    for t in all_tasks().values():
        register(t.name, _loader(t), description=f"{t.family}: truth {t.truth_kind} ({t.truth_source})")
