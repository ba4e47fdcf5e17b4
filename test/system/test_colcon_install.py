"""The ROS way: `colcon build` of the package, then what `ros2 run` needs from it.

`ros2 run PKG EXE` looks the package's prefix up in the ament index and runs
`<prefix>/lib/PKG/EXE`. There is no `ros2` tool on this registry, so this test
builds the package with colcon in a scratch workspace, finds each executable the
same way through ament_index_python, and starts it with the installed parameters.
"""

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from spheroplat_ros.chain import CHAIN

from conftest import REPO_ROOT, fresh_domain_env

PACKAGE = 'spheroplat_ros'
NODE_EXECUTABLES = {
    'cueing': 'spheroplat_ros/nodes/cueing_node.py',
    'driver': 'spheroplat_ros/nodes/driver_node.py',
    'state': 'spheroplat_ros/nodes/state_node.py',
    'sim_drive': 'spheroplat_ros/nodes/sim_drive_node.py',
    'telemetry_bridge': 'spheroplat_ros/nodes/telemetry_bridge_node.py',
}
# The CAN nodes use python-can's in-process bus here: this kernel has no SocketCAN; the
# telemetry bridge a free UDP port.
HOST_OVERRIDES = ['-p', 'can.interface:=virtual', '-p', 'telemetry.port:=0']
#: What each node logs last before it spins (the chain's own description of its nodes).
READY_LINES = {
    **{entry.executable: entry.ready_line for entry in CHAIN},
    'telemetry_bridge': 'telemetry bridge: ',
}
_SKIP_DIRS = {
    '.venv',
    'build',
    'install',
    'log',
    'runs',
    '.git',
    '__pycache__',
    '.hypothesis',
    '.mypy_cache',
    '.ruff_cache',
    '.pytest_cache',
}


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    workspace = tmp_path_factory.mktemp('ws')
    shutil.copytree(
        REPO_ROOT,
        workspace / 'src' / PACKAGE,
        ignore=lambda _dir, names: [n for n in names if n in _SKIP_DIRS],
    )
    colcon = Path(sys.executable).with_name('colcon')
    result = subprocess.run(
        [str(colcon), 'build', '--base-paths', 'src', '--event-handlers', 'console_direct-'],
        cwd=workspace,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return workspace / 'install'


def _installed_env(install: Path) -> dict[str, str]:
    """What `source install/setup.bash` gives a shell, for this one package."""
    prefix = install / PACKAGE
    env = fresh_domain_env()
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        [str(prefix)] + [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    )
    site = prefix / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}'
    env['PYTHONPATH'] = str(site / 'site-packages')
    return env


def _ros2_run_path(install: Path, executable: str) -> Path:
    """Resolve an executable the way `ros2 run` does: ament index → prefix/lib/PKG/EXE."""
    env = _installed_env(install)
    code = (
        'from ament_index_python.packages import get_package_prefix; '
        f'print(get_package_prefix({PACKAGE!r}))'
    )
    prefix = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, check=True, cwd='/'
    ).stdout.strip()
    return Path(prefix) / 'lib' / PACKAGE / executable


def test_install_layout_is_what_ros2_run_needs(colcon_install):
    prefix = colcon_install / PACKAGE
    share = prefix / 'share' / PACKAGE
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'platform.yaml').is_file()
    assert (share / 'config' / 'fastdds_loopback.xml').is_file()
    assert (share / 'config' / 'spheroplat.rviz').is_file()  # rviz:=true opens it
    for exe in [*NODE_EXECUTABLES, 'spheroplat']:
        path = prefix / 'lib' / PACKAGE / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    # colcon must have read package.xml as an ament_python ROS package
    package_type = ET.parse(share / 'package.xml').find('export/build_type')
    assert package_type is not None and package_type.text == 'ament_python'


def test_cli_runs_from_the_install_found_through_the_ament_index(colcon_install):
    exe = _ros2_run_path(colcon_install, 'spheroplat')
    result = subprocess.run(
        [str(exe), '--help'],
        env=_installed_env(colcon_install),
        capture_output=True,
        text=True,
        timeout=60,
        cwd='/',
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert 'usage: spheroplat' in result.stdout
    # It must run the installed copy, not the source tree.
    assert str(REPO_ROOT) not in result.stderr


@pytest.mark.parametrize(
    'executable',
    [name for name, module in NODE_EXECUTABLES.items() if (REPO_ROOT / module).is_file()],
)
def test_node_starts_from_the_install_and_stops_cleanly(colcon_install, executable):
    exe = _ros2_run_path(colcon_install, executable)
    params = colcon_install / PACKAGE / 'share' / PACKAGE / 'config' / 'platform.yaml'
    cmd = [str(exe), '--ros-args', '--params-file', str(params), *HOST_OVERRIDES]
    proc = subprocess.Popen(
        cmd,
        env=_installed_env(colcon_install),
        cwd='/',
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        # Up when it logged its ready line (not after a fixed time: a loaded host imports
        # scipy slowly); a guard against a hang, not a timing.
        deadline = time.monotonic() + 120.0
        while not any(READY_LINES[executable] in line for line in lines):
            assert proc.poll() is None, f'{executable} exited early:\n{"".join(lines)}'
            assert time.monotonic() < deadline, f'{executable} never ready:\n{"".join(lines)}'
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pytest.fail(f'{executable} still running 20 s after SIGINT:\n{"".join(lines)}')
        reader.join(5.0)
        output = ''.join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, f'{executable} exit {proc.returncode}:\n{output}'
    assert 'Traceback' not in output, output
