"""The parameter catalogue: config/platform.yaml held to the specs, docs/parameters.md."""

import pytest

from spheroplat_ros.catalogue import CATALOGUE, REGENERATE, SPECS, document
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.parameters import (
    ParameterSpec,
    StringList,
    check_value,
    check_values,
    markdown,
)

from conftest import REPO_ROOT

SHIPPED = load_parameters()


def _has_type(spec: ParameterSpec, value) -> bool:
    """Strictly the spec's type: ROS declares a parameter with its YAML value's type."""
    if spec.type is StringList:
        return isinstance(value, list) and all(isinstance(v, str) for v in value)
    return type(value) is spec.type


def test_every_shipped_parameter_has_a_spec_and_every_spec_a_value():
    assert sorted(set(SHIPPED) - set(SPECS)) == [], 'in config/platform.yaml, no spec'
    assert sorted(set(SPECS) - set(SHIPPED)) == [], 'specified, not in config/platform.yaml'


@pytest.mark.parametrize('spec', CATALOGUE, ids=[spec.name for spec in CATALOGUE])
def test_each_shipped_value_has_its_specs_type_and_range(spec):
    value = SHIPPED[spec.name]
    assert _has_type(spec, value), f'{spec.name}: {value!r} is not a {spec.type_name}'
    assert check_value(spec, value) is None


def test_every_spec_says_what_it_is():
    for spec in CATALOGUE:
        assert spec.description and spec.description == spec.description.strip(), spec.name
        assert '{joint}' not in spec.name + spec.description, spec.name


def test_a_catalogue_and_a_file_that_disagree_are_told_apart(tmp_path):
    # The test above can fail: a value out of its range, and a parameter with no spec.
    path = tmp_path / 'platform.yaml'
    text = (REPO_ROOT / 'config' / 'platform.yaml').read_text()
    path.write_text(
        text.replace('cycle_backlog: 1000', 'cycle_backlog: 0').replace(
            '  demo:\n', '  demo:\n      extra: 1\n'
        )
    )
    edited = load_parameters(path)
    assert 'demo.extra' not in SPECS and 'demo.extra' in edited
    assert check_values(CATALOGUE, edited).startswith('state.cycle_backlog = 0 cycles is outside')


def test_docs_parameters_md_is_the_catalogue():
    committed = (REPO_ROOT / 'docs' / 'parameters.md').read_text()
    assert committed == document(), f'docs/parameters.md is out of date: run `{REGENERATE}`'


def test_the_params_subcommand_prints_the_document(capsys):
    from spheroplat_ros.cli.main import main

    assert main(['params']) == 0
    assert capsys.readouterr().out == document()


def test_markdown_has_a_table_per_group():
    text = markdown(CATALOGUE)
    groups = {spec.name.split('.')[0] for spec in CATALOGUE}
    assert text.count('\n## ') + text.startswith('## ') == len(groups)
    assert all(f'| `{spec.name}` |' in text for spec in CATALOGUE)
