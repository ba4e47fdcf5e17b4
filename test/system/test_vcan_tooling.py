"""Host-side checks of tools/vcan_vm.sh that need no virtual machine.

The script can be sourced: that defines its helpers and runs nothing, so each check
below calls one helper in a fresh bash. Booting the VM is covered by the vcan suite
itself (tools/test.sh runs it through the script).
"""

import os
import subprocess
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT

SCRIPT = REPO_ROOT / 'tools' / 'vcan_vm.sh'
MODULES = [
    'virtio_ring', 'virtio', 'virtio_pci_legacy_dev', 'virtio_pci_modern_dev', 'virtio_pci',
    'netfs', 'fscache', '9pnet', '9pnet_virtio', '9p',
    'can', 'can-raw', 'can-bcm', 'can-dev', 'vcan',
]  # fmt: skip


def helper(snippet: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """Source the script in a fresh bash and run `snippet` there."""
    return subprocess.run(
        ['bash', '-c', f'source {SCRIPT} && {snippet}'],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=60,
        check=False,
        cwd='/',
    )


def script(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """Run the script itself."""
    return subprocess.run(
        ['bash', str(SCRIPT), *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=60,
        check=False,
    )


def test_script_parses_and_is_executable():
    subprocess.run(['bash', '-n', str(SCRIPT)], check=True)
    assert os.access(SCRIPT, os.X_OK)


def test_guest_init_is_posix_shell():
    init = helper('guest_init')
    assert init.returncode == 0, init.stderr
    assert init.stdout.startswith('#!/bin/busybox sh\n')
    subprocess.run(['sh', '-n'], input=init.stdout, text=True, check=True)
    for step in ('ip link add dev vcan0 type vcan', 'ip link set lo up', 'chroot /mnt'):
        assert step in init.stdout


def test_module_order():
    out = helper('print_modules')
    assert out.stdout.split() == MODULES
    # can-bcm: python-can's send_periodic on socketcan is the kernel broadcast manager.
    assert MODULES.index('can') < MODULES.index('can-bcm') < MODULES.index('vcan')


def fake_module(directory: Path, name: str, depends: str) -> None:
    (directory / f'{name}.ko').write_bytes(
        b'\x7fELF junk\x00license=GPL\x00depends=' + depends.encode() + b'\x00vermagic=x\x00'
    )


def test_module_order_is_checked_against_modinfo(tmp_path):
    fake_module(tmp_path, 'can-dev', '')
    fake_module(tmp_path, 'vcan', 'can-dev')
    fake_module(tmp_path, 'can-raw', 'can')
    good = helper(f'VCAN_VM_MODULES=(can can-raw can-dev vcan); check_module_order {tmp_path}')
    assert good.returncode == 0, good.stderr
    bad = helper(f'VCAN_VM_MODULES=(can vcan can-dev); check_module_order {tmp_path}')
    assert bad.returncode != 0
    assert 'module vcan needs can_dev loaded before it' in bad.stderr


def test_no_command_is_a_usage_error():
    out = script()
    assert out.returncode == 2
    assert 'tools/vcan_vm.sh CMD [ARGS...]' in out.stderr


def test_missing_command_is_refused_before_booting():
    started = time.monotonic()
    out = script('no-such-command-anywhere', '--flag')
    assert out.returncode == 127
    assert 'no such command: no-such-command-anywhere' in out.stderr
    assert 'booting' not in out.stderr
    assert time.monotonic() - started < 10


def test_bad_settings_are_refused():
    assert script('true', env={'VCAN_VM_MODE': 'sometimes'}).returncode == 2
    accel = helper('pick_accel /nonexistent /nonexistent', env={'VCAN_VM_ACCEL': 'fast'})
    assert accel.returncode == 2
    assert 'VCAN_VM_ACCEL must be auto, kvm or tcg' in accel.stderr


def test_commands_resolve_in_the_venv_first():
    out = helper('resolve_command pytest')
    assert out.returncode == 0
    assert out.stdout.strip() == str(REPO_ROOT / '.venv' / 'bin' / 'pytest')
    assert helper('resolve_command no-such-command-anywhere').returncode != 0


def test_job_script_sets_up_env_cwd_and_quotes_arguments(tmp_path):
    job = tmp_path / 'cmd.sh'
    report = (
        'printf "%s\\n" "$PWD" "$FASTRTPS_DEFAULT_PROFILES_FILE" "$(command -v pytest)" '
        '"$VCAN_VM_GUEST" "$1" "$CALLER_SETTING"'
    )
    made = helper(
        f"write_job_script {job} sh -c '{report}' _ 'one arg: $HOME \"q\" *'",
        env={'CALLER_SETTING': 'kept'},
    )
    assert made.returncode == 0, made.stderr
    ran = subprocess.run(
        ['bash', str(job)], capture_output=True, text=True, check=True, timeout=60, cwd='/'
    )
    lines = ran.stdout.splitlines()
    assert lines == [
        str(REPO_ROOT),
        str(REPO_ROOT / 'config' / 'fastdds_loopback.xml'),
        str(REPO_ROOT / '.venv' / 'bin' / 'pytest'),
        'vm',
        'one arg: $HOME "q" *',
        'kept',
    ]


def test_kernel_version_comes_from_the_metapackage(tmp_path):
    fake = tmp_path / 'apt-cache'
    fake.write_text(
        '#!/bin/sh\necho linux-image-amd64\necho "  Depends: linux-image-6.1.0-99-amd64"\n'
    )
    fake.chmod(0o755)
    out = helper('kernel_version', env={'PATH': f'{tmp_path}:{os.environ["PATH"]}'})
    assert out.stdout.strip() == '6.1.0-99-amd64'
    pinned = helper('kernel_version', env={'VCAN_VM_KERNEL': '6.1.0-1-amd64'})
    assert pinned.stdout.strip() == '6.1.0-1-amd64'


@pytest.mark.parametrize(('accel', 'cpu'), [('tcg', 'max'), ('kvm', 'host')])
def test_qemu_arguments(accel, cpu):
    out = helper(f'qemu_args {accel} /c /j /c/initrd.img vcan_probe=1')
    args = out.stdout.splitlines()
    assert args[args.index('-accel') + 1] == accel
    assert args[args.index('-cpu') + 1] == cpu
    assert args[args.index('-nic') + 1] == 'none'
    assert '-no-reboot' in args
    append = args[args.index('-append') + 1]
    assert 'vcan_job=/j' in append
    assert 'vcan_probe=1' in append
    virtfs = args[args.index('-virtfs') + 1]
    assert virtfs.startswith('local,path=/,mount_tag=host,')
    assert 'multidevs=remap' in virtfs
