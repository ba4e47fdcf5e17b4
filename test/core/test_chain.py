"""The chain's one description: the nodes, their entry points, their command lines."""

import importlib
import re

from spheroplat_ros.chain import CHAIN, bus_parameters, node, node_command

from conftest import REPO_ROOT


def _console_scripts() -> dict[str, str]:
    text = (REPO_ROOT / 'setup.py').read_text()
    return dict(re.findall(r"'(\w+) = ([\w.]+):main'", text))


def test_every_chain_node_is_a_console_script_of_its_module_with_a_main():
    scripts = _console_scripts()
    for entry in CHAIN:
        assert scripts[entry.executable] == entry.module, entry
        assert callable(importlib.import_module(entry.module).main)


def test_the_chain_starts_drives_before_the_driver_and_only_sim_drive_is_simulated():
    names = [n.name for n in CHAIN]
    assert names.index('sim_drive') < names.index('driver')
    assert names.index('state') < names.index('driver')
    assert [n.name for n in CHAIN if n.simulated] == ['sim_drive']
    assert [n.name for n in CHAIN if n.lifecycle] == ['driver']
    assert not node('cueing').takes_bus


def test_a_node_command_carries_the_parameters_file_and_typed_overrides():
    overrides = {
        **bus_parameters('udp_multicast', '239.74.163.1:43201'),
        'driver.autostart': True,
        'state.frame_id': '',
    }
    command = node_command(node('driver'), '/run/params.yaml', overrides, python='py')
    assert command[:6] == [
        'py',
        '-m',
        'spheroplat_ros.nodes.driver_node',
        '--ros-args',
        '--params-file',
        '/run/params.yaml',
    ]
    pairs = [command[i + 1] for i, arg in enumerate(command) if arg == '-p']
    assert pairs == [
        'can.interface:=udp_multicast',
        'can.channel:=239.74.163.1:43201',
        'driver.use_bcm_sync:=false',
        'driver.autostart:=true',
        "state.frame_id:=''",
    ]
    # The cueing does not open the bus: no bus parameter for it.
    cueing = node_command(node('cueing'), 'p.yaml', overrides, python='py')
    assert [cueing[i + 1] for i, arg in enumerate(cueing) if arg == '-p'] == [
        'driver.autostart:=true',
        "state.frame_id:=''",
    ]
    assert bus_parameters('socketcan', 'vcan0')['driver.use_bcm_sync'] is True
