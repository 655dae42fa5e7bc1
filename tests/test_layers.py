"""The layering rules, checked on the source itself by walking every module's AST (function-level imports
included): no import cycle between modules (package ``__init__`` modules included: importing ``a.b.c`` runs
``a/b/__init__.py`` too), each layer of the core importing only the layers below it (:data:`LAYERS`), no module
importing another module's private name, no plugin importing another plugin, the core reaching plugins only
through the registry, and no built-in plugin's name used by the core as a lookup key or a branch condition."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"empbench": ROOT / "empbench", **{p.name: p for p in (ROOT / "plugins").glob("empbench_*")}}


def _modules() -> dict[str, Path]:
    mods = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = [package, *path.relative_to(folder).with_suffix("").parts]
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, list[str], int]]:
    """(imported module, names taken from it, line) for every import statement of a module, at any depth."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            subs = [a.name for a in node.names if f"{base}.{a.name}" in MODULES]
            found += [(f"{base}.{s}", [], node.lineno) for s in subs]
            rest = [a.name for a in node.names if a.name not in subs]
            if rest:
                found.append((base, rest, node.lineno))
    return found


def _own(target: str) -> str | None:
    """The module of ours that an import names (``empbench.running.names.env_slug`` -> ``empbench.running.names``)."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def _inits(module: str) -> list[str]:
    """The package ``__init__`` modules Python runs to import ``module``, below the top-level package (whose
    ``__init__`` is the public API and may import anything)."""
    parts = module.split(".")
    return [p for i in range(2, len(parts)) if (p := ".".join(parts[:i])) in MODULES]


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for m, p in MODULES.items():
        targets = {o for t, _, _ in _imports(m, p) if (o := _own(t))}
        graph[m] = {d for o in targets for d in (o, *_inits(o)) if d != m and not m.startswith(d + ".")}
    return graph


# the core's layers, bottom to top, and what each may import besides itself (the top-level modules, empbench/cli.py,
# api.py and __init__.py, may import any layer)
LAYERS: dict[str, set[str]] = {
    "base": set(),
    "contract": {"base"},
    "maths": {"base", "contract"},
    "sim": {"base", "contract", "maths"},
    "viewing": {"base", "contract", "maths"},
    "running": {"base", "contract", "maths", "sim", "viewing"},
    "learning": {"base", "contract", "maths", "sim", "running"},
    "boards": {"base", "contract", "maths", "running", "viewing"},
    "sweep": {"base", "contract", "maths", "sim", "running", "boards"},
    "suite": {"base", "contract", "maths", "sim", "running", "viewing", "boards", "sweep"},
    "rl": {"base", "contract", "maths", "sim", "running", "viewing", "boards"},
    "testing": {"base", "contract", "maths", "sim", "running", "viewing"},
}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "empbench" and len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else None


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    component.append(top)
                    if top == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def test_the_walk_sees_the_modules_function_level_imports_and_package_inits():
    assert {"empbench.cli", "empbench.running.runs", "empbench.rl.train", "empbench_latent.estimator"} <= set(MODULES)
    graph = _graph()
    assert "empbench.viewing.recording" in graph["empbench.running.runs"]  # imported inside a function
    assert "empbench.sweep" in graph["empbench.suite.run"]  # importing empbench.sweep.driver runs sweep/__init__.py
    assert _inits("empbench.sweep.driver") == ["empbench.sweep"] and _inits("empbench.cli") == []
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_every_core_module_lives_in_a_declared_layer():
    loose = sorted(m for m in MODULES if m.startswith("empbench.") and _layer(m) is None
                   and m not in ("empbench.cli", "empbench.api"))
    assert not loose, f"modules outside the layers of LAYERS (add them to a layer, or a layer to LAYERS): {loose}"


def test_each_layer_imports_only_the_layers_below_it():
    bad = []
    for m, deps in _graph().items():
        layer = _layer(m)
        if layer is None:
            continue
        for d in deps:
            other = _layer(d)
            if other is not None and other != layer and other not in LAYERS[layer]:
                bad.append(f"{m} ({layer}) imports {d} ({other})")
    assert not bad, "an import against the layering (tests/test_layers.py LAYERS):\n" + "\n".join(sorted(bad))


def test_no_import_cycles_between_modules():
    cycles = _cycles(_graph())
    assert not cycles, "import cycles (function-level imports included): " + "; ".join(" <-> ".join(c)
                                                                                         for c in cycles)


def test_no_module_imports_another_modules_private_name():
    bad = [f"{m}:{line} imports {n} from {t}" for m, p in MODULES.items() for t, names, line in _imports(m, p)
           if _own(t) and _own(t) != m for n in names if n.startswith("_") and not n.startswith("__")]
    assert not bad, bad


def test_no_plugin_imports_another_and_the_core_imports_none():
    bad = []
    for m, p in MODULES.items():
        for t, _, line in _imports(m, p):
            owner = _own(t)
            if owner and owner.split(".")[0] != m.split(".")[0] and owner.split(".")[0] != "empbench":
                bad.append(f"{m}:{line} imports {t}")
    assert not bad, "plugins are reached through the registry only: " + "; ".join(bad)


def test_scripts_import_empbench_before_mujoco():
    """empbench picks the GL backend (MUJOCO_GL) when imported, and mujoco reads it once, at its own import: a
    script importing mujoco first cannot render headless. Import sorting once moved mujoco up in two benchmarks."""
    late = []
    for path in [*sorted((ROOT / "benchmarks").glob("*.py")), *sorted((ROOT / "research" / "probes").glob("*.py")),
                 *sorted((ROOT / "scripts").glob("*.py"))]:
        first: dict[str, int] = {}
        for module, _names, line in _imports(path.stem, path):
            top = module.split(".")[0]
            first[top] = min(first.get(top, line), line)
        mj, eb = first.get("mujoco"), first.get("empbench")
        if mj is not None and (eb is None or mj < eb):
            late.append(f"{path.relative_to(ROOT)}: mujoco at line {mj}, empbench at {eb}")
    assert not late, "import empbench before mujoco (then `# isort: split`):\n" + "\n".join(late)


BUILTIN_ESTIMATORS = ("reference", "analytic", "latent", "latent-state", "variational", "variational-state",
                      "contrastive", "contrastive-state", "reachable")


def _plugin_name_uses(tree: ast.AST) -> list[tuple[int, str]]:
    """Where a built-in estimator's name is used as a lookup key or a branch condition: a comparison with it, a
    call to ``.estimator(NAME)`` or ``.encoder(NAME)``, or a dict literal keyed by two or more of them."""
    found = []
    # the registry's one table of the built-ins (their import paths) is the place that names them
    table = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
             and any(getattr(x, "id", "") == "DEFAULT_PLUGINS" for x in n.targets)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            # a constant key looked up in a container ("reference" in landscapes) names data, not a plugin
            keyed = isinstance(node.left, ast.Constant) and all(isinstance(o, ast.In | ast.NotIn) for o in node.ops)
            consts = [c for c in (node.left, *node.comparators) if isinstance(c, ast.Constant) and not keyed]
            consts += [e for c in node.comparators if isinstance(c, ast.Tuple | ast.List | ast.Set)
                       for e in c.elts if isinstance(e, ast.Constant)]
            found += [(node.lineno, c.value) for c in consts if c.value in BUILTIN_ESTIMATORS]
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                node.func.attr in ("estimator", "encoder") and node.args and isinstance(node.args[0], ast.Constant):
            if node.args[0].value in BUILTIN_ESTIMATORS:
                found.append((node.lineno, node.args[0].value))
        elif isinstance(node, ast.Dict) and id(node) not in table:
            keys = [k.value for k in node.keys if isinstance(k, ast.Constant) and k.value in BUILTIN_ESTIMATORS]
            if len(keys) >= 2:
                found += [(node.lineno, k) for k in keys]
    return found


def test_the_core_names_no_plugin():
    """The reference is found by its capability, each preset declares the channel it estimates: nothing in empbench/
    branches on, or looks up, a built-in plugin's name (the registry's table of built-ins, DEFAULT_PLUGINS, is the one
    place that lists them)."""
    bad = []
    for m, p in MODULES.items():
        if m.split(".")[0] != "empbench":
            continue
        tree = ast.parse(p.read_text())
        bad += [f"{m}:{line} uses {name!r}" for line, name in _plugin_name_uses(tree)]
    assert not bad, "plugin names in the core: " + "; ".join(bad)
    sample = ast.parse('x = info.name == "reference"\nget_plugins().estimator("latent")\n'
                       'TABLE = {"analytic": 1, "latent": 2}\nif name in ("contrastive", "other"): pass')
    assert [name for _, name in _plugin_name_uses(sample)] == ["reference", "latent", "analytic", "latent",
                                                               "contrastive"]
