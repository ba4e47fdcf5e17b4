"""The pure core: no core module imports rclpy or matplotlib, or runs as a script.

ROS lives in spheroplat_ros/nodes/, plotting in spheroplat_ros/viz/, command lines in
spheroplat_ros/cli/ (docs/architecture.md). Imports are read from the source, lazy
ones inside functions and ``importlib.import_module('...')`` calls included.
"""

import ast
from pathlib import Path

from conftest import REPO_ROOT

CORE = REPO_ROOT / 'spheroplat_ros' / 'core'
FILES = sorted(CORE.rglob('*.py'))


def _imported(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, 'attr', '') == 'import_module'
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            names.append(str(node.args[0].value))
    return names


def test_the_core_is_where_it_is_looked_for():
    assert CORE / 'motion' / 'kinematics.py' in FILES
    assert CORE / 'runs' / 'evaluation.py' in FILES


def _importers(package: str) -> list[str]:
    return [
        f'{path.relative_to(CORE)}: {name}'
        for path in FILES
        for name in _imported(path)
        if name.split('.')[0] == package
    ]


def test_no_core_module_imports_rclpy():
    assert not _importers('rclpy')


def test_no_core_module_imports_matplotlib():
    assert not _importers('matplotlib')


def test_no_core_module_is_a_script():
    offenders = []
    for path in FILES:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if (
                isinstance(node, ast.Compare)
                and isinstance(node.left, ast.Name)
                and node.left.id == '__name__'
            ):
                offenders.append(str(path.relative_to(CORE)))
    assert not offenders, offenders
