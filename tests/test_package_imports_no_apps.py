"""The apps sit on top: no module under legged_cmorl/ imports them, neither with an import statement nor by name
(a string such as "apps.explorer.cli" handed to importlib). The CLI reaches them through entry points only."""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "legged_cmorl"
APP_PACKAGES = ("apps", "legged_cmorl_apps")  # the folder's name in a checkout, and its installed name
MODULE_NAME = re.compile(rf"(?:{'|'.join(APP_PACKAGES)})(?:\.\w+)*(?::\w+)?")


def _imports_of_apps(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, name) of every import statement or module-name string that names an app package."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and MODULE_NAME.fullmatch(node.value):
            names = [node.value]
        else:
            continue
        found += [(node.lineno, name) for name in names if re.split(r"[.:]", name)[0] in APP_PACKAGES]
    return sorted(found)


def test_the_checker_sees_each_way_of_importing_an_app():
    source = ('import apps.explorer\nfrom legged_cmorl_apps.explorer import cli\n'
              'import importlib\nimportlib.import_module("apps.deploy_sim")\nEP = "legged_cmorl_apps.commands:X"\n'
              'from . import apps\nimport appsx\nDOC = "apps are on top"\n')
    assert _imports_of_apps(ast.parse(source)) == [
        (1, "apps.explorer"), (2, "legged_cmorl_apps.explorer"), (4, "apps.deploy_sim"),
        (5, "legged_cmorl_apps.commands:X")]


def test_no_module_of_the_package_imports_the_apps():
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) > 30
    offenders = [f"{path.relative_to(PACKAGE.parent)}:{line}: {name}" for path in modules
                 for line, name in _imports_of_apps(ast.parse(path.read_text(), str(path)))]
    assert offenders == []
