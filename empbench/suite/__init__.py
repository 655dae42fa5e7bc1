"""``empbench suite``: a ladder of tasks with known empowerment (see :mod:`empbench.suite.tasks`).

Every task is an ordinary env, registered through the ``register_envs`` hook under ``suite/<family>-<variant>``
(:mod:`empbench.suite.plugin`), so it works wherever an env name goes (``empbench run analytic suite/linear-2dof-k5``).
"""
