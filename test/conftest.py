"""Shared test set-up: DDS on loopback, a ROS domain per process group, helpers."""

import itertools
import math
import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO_ROOT / 'config'
PLATFORM_YAML = CONFIG_DIR / 'platform.yaml'
FASTDDS_PROFILE = CONFIG_DIR / 'fastdds_loopback.xml'
EXTDATA = REPO_ROOT.parent / 'shared' / 'extdata'

# Set before anything imports rclpy: every participant of this process (and of the
# processes it starts) binds 127.0.0.1 only and lives in a domain of its own.
os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)
os.environ['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
_BASE_DOMAIN = 100 + (os.getpid() % 50) * 2
os.environ['ROS_DOMAIN_ID'] = str(_BASE_DOMAIN)
_domains = itertools.count(1)


def next_domain() -> int:
    """A ROS domain id no other context or process group of this test process has had."""
    return (_BASE_DOMAIN + next(_domains)) % 230


#: For the vcan0 tests that run several node processes in the emulated VM (its CPU
#: ~10x slower than the host's): there the nodes need most of the CPU, and SCHED_FIFO
#: threads that need most of a CPU starve every ordinary thread, the nodes' own DDS
#: threads and the test's process among them (the chain test timed out after 120 s with
#: rt.priority 50 and passed in 47 s with it off). Behaviour is asserted in the VM;
#: real-time scheduling is exercised on the host (test_demo.py) and measured by
#: bench/bench_chain.py.
VM_NORMAL_SCHEDULING = ['-p', 'rt.priority:=0']

#: s, the CAN cycle of the vcan0 tests that run the driver in the emulated VM.
VM_CYCLE = 0.05


def vm_supervision_cycles(cycle_s: float) -> int:
    """Cycles without TPDO1, or without a SYNC read in time, that the VM's driver allows.

    The heartbeat timeout's 9 s. At 30 cycles (3 s at 100 ms) a fresh-clone chain test
    on a quiet host faulted: the driver read SYNCs more than a cycle late for 3.0 s on
    end (199 late in all), its emulated cores shared with four nodes. Timing in the VM
    is not the behaviour under test (docs/realtime.md); the rules are tested on the host.
    """
    return math.ceil(9.0 / cycle_s)


def vm_can_timing(cycle_s: float = VM_CYCLE) -> list[str]:
    """The VM's CAN timing, for the driver, the simulated drives and the state node.

    A ``cycle_s`` cycle, 9 s without TPDO1 or a timely SYNC, 3 s heartbeats (lost after 9 s),
    100x the shipped following-error windows (at 10x, beside a busy loop on the host, the
    VM's starved yaw drive lagged its target by 232 378 counts against 200 000, and the
    driver rightly quick-stopped it mid-test; the windows' rule is tested on the host, as
    test_process_faults.py uses the same 100x), patient SDO. Measured in the VM at a 50 ms
    cycle, the driver alone takes about half a virtual core and the simulated drives a
    fifth (Python there is ~15x slower), on a host whose other work the VM's virtual
    cores share. Beside a busy loop on the host, frames (even the BCM's) came late by a
    second, and with the whole chain running the driver heard a third of the drives'
    TPDO1s and lost their heartbeats: the CPU the chain needs at 50 ms is more than a
    loaded host leaves the VM, so the driver test runs at 100 ms and the chain test at
    250 ms (test_chain_vcan.CYCLE).
    """
    return [
        '-p',
        f'can.cycle_period:={cycle_s}',
        '-p',
        f'can.tpdo_missing_cycles:={vm_supervision_cycles(cycle_s)}',
        '-p',
        'can.master_heartbeat_period:=3.0',
        '-p',
        'can.drive_heartbeat_period:=3.0',
        '-p',
        'drives.yaw.following_error_window:=2000000',
        '-p',
        'drives.crank.following_error_window:=4000000',
        '-p',
        'driver.sdo_timeout:=3.0',
        '-p',
        'driver.startup_timeout:=60.0',
    ]


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that no socket holds now (the kernel's pick)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def fresh_domain_env() -> dict[str, str]:
    """Return an environment for a new process group, with a ROS domain of its own."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(next_domain())
    env['PYTHONUNBUFFERED'] = '1'
    return env


def private_context():
    """A new rclpy context, initialised in a ROS domain of its own.

    In-process node tests give each test such a context. In one shared domain, a test's
    clients also discover the participants of the tests before it, which destroy their
    nodes as they end. rmw_fastrtps counts a service available only while it sees as
    many request readers as response writers for it, so a stale half of an earlier
    test's service (same node name, same service) can leave every client of the next
    test not ready until the stale participant's lease runs out (20 s). Seen: 2 of 14
    runs of test_driver_node.py timed out waiting for driver/get_state.
    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=next_domain())
    return context


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for subprocesses that talk to each other over DDS on loopback."""
    return fresh_domain_env()


@pytest.fixture(scope='session')
def platform_yaml() -> Path:
    """Path of the shipped parameters file."""
    return PLATFORM_YAML


@pytest.fixture
def context():
    """A private rclpy context: an in-process node test's DDS participants live and die with it."""
    import rclpy

    private = private_context()
    yield private
    rclpy.try_shutdown(context=private)


#: Where the node processes of the system tests write what they print, one folder per
#: test and one file per process (kept after the run, for a post-mortem). A file, never
#: an unread pipe: a pipe fills at 64 KiB and then blocks the process's next write, so a
#: node that logs a warning a second over a minutes-long test in the VM would stop dead.
TEST_LOGS = REPO_ROOT / 'build' / 'test-logs'


def process_log_dir(name: str) -> Path:
    """An empty folder under :data:`TEST_LOGS` for one test's process logs."""
    import shutil

    folder = TEST_LOGS / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def stop_process(proc, timeout_s: float = 30.0) -> str:
    """Stop a node process as Ctrl-C would (SIGINT), killing it past ``timeout_s``.

    Returns everything it printed; the caller asserts on ``proc.returncode``.
    """
    import signal
    import subprocess

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        output, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        output, _ = proc.communicate()
    return output


def run_bench_tiny(name: str, env: dict[str, str], out_dir: Path, *args: str):
    """Run ``bench/<name>.py --tiny`` as its own process; return (its JSON report, stdout).

    Fails the calling test, with everything the bench printed, when it exits non-zero or
    prints a traceback.
    """
    import json
    import subprocess
    import sys

    out = out_dir / f'{name}.json'
    proc = subprocess.run(
        [sys.executable, f'bench/{name}.py', '--tiny', *args, '--out', str(out)],
        check=False,
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stderr, proc.stderr
    return json.loads(out.read_text()), proc.stdout


def load_bench(name: str):
    """Import ``bench/<name>.py`` (not a package) as a module, for its smoke test."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / 'bench' / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BusFrameThread:
    """A thread of the test's own that hands every frame on ``bus`` to :meth:`on_frame`.

    Under ``self.lock``; datagrams that are no frame (DDS's, on a loaded udp_multicast
    port) and error frames are counted in ``errors`` / skipped. :meth:`close` stops the
    thread and shuts the bus down.
    """

    def __init__(self, bus) -> None:
        import threading

        self.bus = bus
        self.errors = 0
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self._thread.start()
        return self

    def on_frame(self, msg) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        import can

        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except (can.CanError, OSError, ValueError):
                self.errors += 1
                continue
            if msg is None or msg.is_error_frame:
                continue
            with self.lock:
                self.on_frame(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.bus.shutdown()
