"""The examples in the cueing modules' docstrings run and say what they show."""

import doctest
import importlib

import pytest

MODULES = ['cueing', 'filters', 'perception', 'input_conventions', 'manoeuvres', 'evaluation']


@pytest.mark.parametrize('name', MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f'spheroplat_ros.core.{name}')
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
