"""The plugin contract is documented: every hookspec's docstring names every argument its register() accepts,
docs/plugins.md covers every hook and argument, and every public name of the plugin-author modules has a
docstring. Adding a register() argument or a hook without documenting it fails here."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from empbench.contract import hookspecs
from empbench.contract.registry import HOOKS, PluginSystem

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"


def _hookspecs() -> dict[str, object]:
    return {name: fn for name, fn in inspect.getmembers(hookspecs, inspect.isfunction)
            if getattr(fn, "empbench_spec", None) is not None}


def _register_arguments(hook: str) -> list[str]:
    """What register() accepts in this hook: the parameters of the PluginSystem method that receives the call."""
    adder = getattr(PluginSystem, f"_add_{hook.removeprefix('register_')[:-1]}")
    return [p for p in inspect.signature(adder).parameters if p not in ("self", "plugin_name")]


def test_every_hookspec_is_loaded_by_the_plugin_system():
    assert set(_hookspecs()) == set(HOOKS)


@pytest.mark.parametrize("hook", HOOKS)
def test_each_hookspec_docstring_names_every_register_argument(hook):
    fn = _hookspecs()[hook]
    doc = inspect.getdoc(fn) or ""
    assert doc, f"hookspec {hook} has no docstring"
    assert list(inspect.signature(fn).parameters) == ["register"]
    call = re.search(r"register\((.*?)\)", doc, re.S)
    assert call, f"hookspec {hook}'s docstring must show the register(...) call"
    missing = [arg for arg in _register_arguments(hook) if not re.search(rf"\b{arg}\b", call.group(1))]
    assert not missing, f"hookspec {hook}'s docstring does not name register() argument(s) {missing}"


def test_the_guide_covers_every_hook_and_argument():
    text = GUIDE.read_text()
    for hook in HOOKS:
        assert f"`{hook}" in text, f"docs/plugins.md does not mention {hook}"
        for arg in _register_arguments(hook):
            assert re.search(rf"`{arg}`", text), f"docs/plugins.md does not document {hook}'s argument {arg!r}"
    from empbench.testing import RULES

    for rule in RULES:
        assert f"`{rule}`" in text, f"docs/plugins.md does not list the conformance rule {rule!r}"
    for option in ("--empbench-estimator", "--empbench-env", "--empbench-preset", "--empbench-min-spearman"):
        assert option in text


@pytest.mark.parametrize("module", ["empbench.testing", "empbench.testing.pytest_plugin", "empbench.testing.scaffold",
                                    "empbench.contract.hookspecs", "empbench.contract.estimator"])
def test_every_public_name_has_a_docstring(module):
    import importlib

    mod = importlib.import_module(module)
    assert inspect.getdoc(mod)
    undocumented = []
    for name, obj in vars(mod).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            if not (obj.__doc__ or "").strip():
                undocumented.append(name)
    assert not undocumented, f"{module}: no docstring on {undocumented}"
