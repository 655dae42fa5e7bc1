"""The layering rules, checked on the source itself by walking every module's AST (function-level imports
included): no import cycle between modules, no module importing another module's private name, no plugin
importing another plugin, and the core reaching plugins only through the registry."""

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
    """The module of ours that an import names (``empbench.running.runs.env_slug`` -> ``empbench.running.runs``)."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def _graph() -> dict[str, set[str]]:
    return {m: {o for t, _, _ in _imports(m, p) if (o := _own(t)) and o != m} for m, p in MODULES.items()}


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


def test_the_walk_sees_the_modules_and_function_level_imports():
    assert {"empbench.cli", "empbench.running.runs", "empbench.rl.train", "empbench_latent.estimator"} <= set(MODULES)
    graph = _graph()
    assert "empbench.viewing.recording" in graph["empbench.running.runs"]  # imported inside a function
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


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
    for path in sorted((ROOT / "benchmarks").glob("*.py")) + sorted((ROOT / "scripts").glob("*.py")):
        first: dict[str, int] = {}
        for module, _names, line in _imports(path.stem, path):
            top = module.split(".")[0]
            first[top] = min(first.get(top, line), line)
        mj, eb = first.get("mujoco"), first.get("empbench")
        if mj is not None and (eb is None or mj < eb):
            late.append(f"{path.relative_to(ROOT)}: mujoco at line {mj}, empbench at {eb}")
    assert not late, "import empbench before mujoco (then `# isort: split`):\n" + "\n".join(late)
