"""The examples in the core modules' docstrings run and say what they show."""

import doctest
import importlib
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / 'spheroplat_ros' / 'core'
#: Every core module with an example, as its dotted name below the core (``motion.limits``).
MODULES = sorted(
    '.'.join(p.relative_to(CORE).with_suffix('').parts)
    for p in CORE.rglob('*.py')
    if '>>>' in p.read_text()
)


def test_the_core_has_examples():
    assert {
        'cueing.washout',
        'cueing.filters',
        'motion.kinematics',
        'motion.limits',
        'config',
    } <= set(MODULES)


@pytest.mark.parametrize('name', MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f'spheroplat_ros.core.{name}')
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
