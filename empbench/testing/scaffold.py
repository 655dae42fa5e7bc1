"""``empbench new-plugin NAME``: scaffold an estimator plugin distribution from the template shipped in the package.

The template (``empbench/testing/templates/plugin/``, package data) is a complete, working distribution: a pyproject
that registers the estimator through the ``empbench`` entry-point group, a small random-shooting estimator, a README and
tests that use empbench's pytest plugin (``check_estimator`` and the ``score`` fixture). Files end in ``.tmpl`` and hold
``{{placeholders}}``; the folder name ``__package__`` becomes the import package. The distribution is written to a
staging folder and renamed into place when complete, so a failed scaffold leaves nothing half-written.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import importlib.util
import keyword
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from empbench.base.errors import EmpbenchError

NAME_RE = re.compile(r"^[a-z][a-z0-9]*(?:[-_][a-z0-9]+)*$")
SUFFIX = ".tmpl"
PACKAGE_DIR = "__package__"


@dataclasses.dataclass(frozen=True)
class PluginNames:
    """The names a plugin called NAME gets: estimator ``NAME``, distribution ``empbench-NAME``, import package
    ``empbench_NAME``, class prefix ``Name``."""

    estimator: str
    dist: str
    package: str
    class_name: str

    @classmethod
    def from_name(cls, name: str) -> PluginNames:
        """Validate NAME (lower-case letters, digits, single '-' or '_' between them) and derive the others."""
        estimator = name.removeprefix("empbench-").removeprefix("empbench_")
        if not isinstance(name, str) or not NAME_RE.match(estimator) or len(estimator) > 40:
            raise EmpbenchError(f"plugin name {name!r} is not usable: use lower-case letters and digits, optionally "
                                "joined by single '-' or '_', starting with a letter, at most 40 characters "
                                "(e.g. 'my-estimator')")
        package = "empbench_" + estimator.replace("-", "_")
        class_name = "".join(part.capitalize() for part in re.split(r"[-_]", estimator))
        if keyword.iskeyword(package) or not package.isidentifier():
            raise EmpbenchError(f"plugin name {name!r} gives the package name {package!r}, not a Python identifier")
        return cls(estimator, f"empbench-{estimator}", package, class_name)

    def substitutions(self) -> dict[str, str]:
        """Placeholder -> value, for the template files."""
        return {"{{estimator}}": self.estimator, "{{dist}}": self.dist, "{{package}}": self.package,
                "{{class_name}}": self.class_name}


def template_root() -> Any:
    """The template folder inside the installed empbench package (an importlib.resources Traversable)."""
    return importlib.resources.files("empbench.testing").joinpath("templates", "plugin")


def _walk(node: Any, rel: Path = Path()) -> Iterator[tuple[Path, Any]]:
    for child in sorted(node.iterdir(), key=lambda c: c.name):
        if child.is_dir():
            if child.name == "__pycache__":
                continue
            yield from _walk(child, rel / child.name)
        elif child.name.endswith(SUFFIX):
            yield rel / child.name, child


def render_template(names: PluginNames) -> dict[Path, str]:
    """Relative path -> text of every file of the scaffold for ``names``."""
    subs = names.substitutions()
    files: dict[Path, str] = {}
    for rel, node in _walk(template_root()):
        text = node.read_text(encoding="utf-8")
        for key, value in subs.items():
            text = text.replace(key, value)
        target = Path(*(part.replace(PACKAGE_DIR, names.package) for part in rel.parts))
        files[target.with_name(target.name.removesuffix(SUFFIX))] = text
    if not files:
        raise EmpbenchError(f"the plugin template under {template_root()} is empty; reinstall empbench")
    left = sorted({m for text in files.values() for m in re.findall(r"\{\{\w+\}\}", text)})
    if left:
        raise EmpbenchError(f"the plugin template has unknown placeholders {left}; reinstall empbench")
    return files


def _check_free(names: PluginNames) -> None:
    from empbench.contract.registry import get_plugins

    plugins = get_plugins()
    if names.estimator in plugins.estimators:
        owner = plugins.estimators[names.estimator].plugin
        raise EmpbenchError(f"an estimator named {names.estimator!r} is already registered by plugin {owner!r}; "
                            "choose another NAME (see `empbench estimators`)")
    if importlib.util.find_spec(names.package) is not None:
        raise EmpbenchError(f"a module named {names.package!r} is already importable here; choose another NAME")


def scaffold_plugin(name: str, parent: str | os.PathLike[str] = ".", *, check_installed: bool = True) -> Path:
    """Write the distribution for plugin NAME into ``parent/empbench-NAME/`` and return that folder.

    Refuses (``EmpbenchError``) a malformed NAME, a folder that already exists, and (with ``check_installed``)
    an estimator name or package that is already installed, before writing anything.
    """
    names = PluginNames.from_name(name)
    parent = Path(parent)
    target = parent / names.dist
    if target.exists():
        raise EmpbenchError(f"{str(target)!r} already exists; choose another NAME or --dir, or remove the folder")
    if check_installed:
        _check_free(names)
    files = render_template(names)
    try:
        parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{names.dist}.", suffix=".partial", dir=parent))
    except OSError as exc:
        raise EmpbenchError(f"cannot write into {str(parent)!r} ({exc.strerror}); pass --dir with a folder you can "
                            "write to") from exc
    try:
        for rel, text in files.items():
            path = staging / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        os.replace(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return target


@click.command("new-plugin")
@click.argument("name")
@click.option("--dir", "parent", type=click.Path(path_type=Path), default=Path("."), show_default=True,
              help="Folder that receives empbench-NAME/.")
def new_plugin(name: str, parent: Path) -> None:
    """Scaffold an estimator plugin distribution empbench-NAME/ (its tests pass as generated).

    \b
    Then:
      pip install -e empbench-NAME --no-deps
      empbench plugins                      # lists NAME
      empbench run NAME pendulum
      pytest empbench-NAME                  # check_estimator + score
    """
    try:
        target = scaffold_plugin(name, parent)
    except EmpbenchError as exc:
        click.echo(f"error: {exc}", err=True)
        raise SystemExit(2) from exc
    names = PluginNames.from_name(name)
    click.echo(f"wrote {target}/ (distribution {names.dist}, package {names.package}, estimator {names.estimator})")
    click.echo("next:")
    click.echo(f"  pip install -e {target} --no-deps")
    click.echo("  empbench plugins")
    click.echo(f"  empbench run {names.estimator} pendulum")
    click.echo(f"  pytest {target}")


__all__ = ["PluginNames", "new_plugin", "render_template", "scaffold_plugin", "template_root"]
