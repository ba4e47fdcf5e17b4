"""What the driver relies on from a real SocketCAN vcan0, checked on the real thing.

Runs only where vcan0 exists: inside the virtual machine of tools/vcan_vm.sh (or
natively on a kernel with vcan), e.g.

    tools/vcan_vm.sh .venv/bin/python -m pytest -m vcan test/system/test_vcan_bus.py

The checks: raw sockets see each other's frames; the kernel's broadcast manager (BCM,
python-can's send_periodic on socketcan) sends at 1 ms, stops on request and, the
safety property for SYNC, stops by itself when the owning process is killed; error
frames and the interface going down reach the reader; rclpy talks across two
processes in the same machine. Timing is asserted only broadly (the VM may be
emulated on a loaded host); the measured numbers are printed and kept as junit
properties.
"""

import itertools
import os
import shutil
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.vcan

CHANNEL = 'vcan0'
SYNC_ID = 0x080  # CANopen SYNC, the frame the driver sends through the BCM
TEST_ID = 0x321


@pytest.fixture(scope='module', autouse=True)
def _real_vcan0() -> None:
    """Fail, never skip, when there is no vcan0 to test against."""
    link = Path('/sys/class/net') / CHANNEL
    if not link.exists():
        pytest.fail(
            f'no {CHANNEL} here: vcan tests run inside tools/vcan_vm.sh '
            '(the host suite deselects them with -m "not vcan")'
        )
    if (link / 'operstate').read_text().strip() not in {'up', 'unknown'}:
        pytest.fail(f'{CHANNEL} exists but is down')


def open_bus(*ids: int) -> can.BusABC:
    """Open a socketcan bus on vcan0 that receives only the given standard ids."""
    filters = [{'can_id': i, 'can_mask': 0x7FF, 'extended': False} for i in ids]
    return can.Bus(interface='socketcan', channel=CHANNEL, can_filters=filters or None)


@pytest.fixture
def bus_pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """A sender and a receiver on vcan0; the receiver sees TEST_ID and SYNC_ID only."""
    tx = open_bus(TEST_ID)
    rx = open_bus(TEST_ID, SYNC_ID)
    yield tx, rx
    tx.shutdown()
    rx.shutdown()


def drain(bus: can.BusABC) -> int:
    """Read and drop whatever is queued on the bus; return how many frames it was."""
    count = 0
    while bus.recv(timeout=0) is not None:
        count += 1
    return count


def collect(bus: can.BusABC, seconds: float, can_id: int) -> list[float]:
    """Receive for `seconds` (wall clock); return the kernel timestamps of can_id frames."""
    stamps = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == can_id and not msg.is_error_frame:
            stamps.append(msg.timestamp)
    return stamps


def ip_link(*args: str) -> None:
    """Run `ip link ...` as root (directly in the VM, through sudo on a native host)."""
    cmd = ['ip', 'link', *args]
    if os.geteuid() != 0:
        cmd = ['sudo', '-n', *cmd]
    subprocess.run(cmd, check=True, timeout=30)


def test_two_sockets_see_each_others_frames(bus_pair):
    tx, rx = bus_pair
    drain(rx)
    sent = can.Message(arbitration_id=TEST_ID, data=b'\x01\x02\x03\x04', is_extended_id=False)
    tx.send(sent)
    got = rx.recv(timeout=5.0)
    assert got is not None, 'frame sent on one vcan0 socket never reached another'
    assert got.arbitration_id == TEST_ID
    assert bytes(got.data) == b'\x01\x02\x03\x04'
    assert got.timestamp > 0  # kernel receive time (SO_TIMESTAMPNS)
    # The sender's own socket does not get its frame back (receive_own_messages off).
    assert tx.recv(timeout=0.2) is None


def test_bcm_sends_every_millisecond_until_stopped(bus_pair, record_property):
    tx, rx = bus_pair
    period = 0.001  # seconds
    window = 1.0  # seconds
    drain(rx)
    task = tx.send_periodic(
        can.Message(arbitration_id=SYNC_ID, data=b'', is_extended_id=False), period
    )
    try:
        assert isinstance(task, can.interfaces.socketcan.CyclicSendTask), (
            'send_periodic did not use the kernel broadcast manager'
        )
        stamps = collect(rx, window, SYNC_ID)
    finally:
        task.stop()
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert len(gaps) > 10, f'only {len(stamps)} SYNC frames in {window} s'
    gaps_ms = sorted(1e3 * g for g in gaps)
    stats = {
        'frames': len(stamps),
        'mean_ms': statistics.fmean(gaps_ms),
        'median_ms': statistics.median(gaps_ms),
        'p99_ms': gaps_ms[int(0.99 * (len(gaps_ms) - 1))],
        'max_ms': gaps_ms[-1],
        'stdev_ms': statistics.pstdev(gaps_ms),
    }
    for key, value in stats.items():
        record_property(f'bcm_1ms_{key}', round(value, 4))
    print('BCM 1 ms period over vcan0:', {k: round(v, 3) for k, v in stats.items()})
    # Behaviour, not timing: about a thousand frames in a second, spaced about 1 ms
    # (broad bounds: the VM may be emulated on a busy host, and a slow reader loses
    # frames when its socket buffer overflows).
    assert 250 <= len(stamps) <= 1500
    assert 0.5 <= stats['median_ms'] <= 4.0

    # Stopped: after what was already queued, nothing more arrives.
    time.sleep(0.05)
    drain(rx)
    late = rx.recv(timeout=0.3)
    assert late is None, f'BCM task still sending after stop(): {late}'


CHILD_WITH_BCM_TASK = f"""
import time
import can
bus = can.Bus(interface='socketcan', channel='{CHANNEL}')
bus.send_periodic(can.Message(arbitration_id={SYNC_ID}, data=b'', is_extended_id=False), 0.001)
print('sending', flush=True)
time.sleep(600)
"""


def test_bcm_task_dies_with_its_process(record_property):
    """SIGKILL the owner of a BCM task: the kernel removes the task, SYNC stops."""
    rx = open_bus(SYNC_ID)
    try:
        with subprocess.Popen(
            [sys.executable, '-c', CHILD_WITH_BCM_TASK], stdout=subprocess.PIPE, text=True
        ) as child:
            try:
                assert child.stdout is not None
                assert child.stdout.readline().strip() == 'sending', 'child did not start'
                assert len(collect(rx, 0.2, SYNC_ID)) > 10, 'the child BCM task does not send'
                killed_at = time.time()
                child.send_signal(signal.SIGKILL)
                child.wait(timeout=30)
                # What is still queued for us was sent before the kernel closed the socket.
                last = None
                while (msg := rx.recv(timeout=0)) is not None:
                    last = msg.timestamp
                late = rx.recv(timeout=0.5)
                assert late is None, 'SYNC still on the bus after its process was killed'
                if last is not None:
                    after_kill_ms = round(1e3 * (last - killed_at), 3)
                    record_property('bcm_last_frame_after_sigkill_ms', after_kill_ms)
            finally:
                if child.poll() is None:
                    child.kill()
    finally:
        rx.shutdown()


def test_error_frames_and_bus_state_are_readable(bus_pair):
    tx, rx = bus_pair
    assert rx.state == can.BusState.ACTIVE
    drain(rx)
    # CAN_ERR_CRTL (0x004) with data[1] CAN_ERR_CRTL_RX_PASSIVE (0x10), as a controller
    # reports going error-passive; error frames pass the id filters (own error mask).
    passive = bytes([0, 0x10, 0, 0, 0, 0, 0, 0])
    tx.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=passive))
    got = rx.recv(timeout=5.0)
    assert got is not None, 'error frame not delivered'
    assert got.is_error_frame
    assert got.arbitration_id & 0x004
    assert got.data[1] == 0x10


def test_interface_down_is_an_error_not_silence(bus_pair):
    """The driver must see the bus go away: sending fails, and so does the next read."""
    tx, rx = bus_pair
    shutil.which('ip') or pytest.fail('ip (iproute2) is needed to take vcan0 down')
    drain(rx)
    ip_link('set', CHANNEL, 'down')
    try:
        with pytest.raises(can.CanOperationError):
            tx.send(can.Message(arbitration_id=TEST_ID, data=b'\x00', is_extended_id=False))
        # The kernel flags every socket on the interface with ENETDOWN; a reader gets it
        # once, as an exception from recv(), not as a silent timeout.
        with pytest.raises(can.CanOperationError, match='Network is down'):
            rx.recv(timeout=5.0)
    finally:
        ip_link('set', CHANNEL, 'up')
    tx.send(can.Message(arbitration_id=TEST_ID, data=b'\x01', is_extended_id=False))
    assert rx.recv(timeout=5.0) is not None, 'vcan0 does not carry frames after coming back up'


TALKER = """
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('vcan_vm_talker')
pub = node.create_publisher(String, 'vcan_vm_chatter', 10)
node.create_timer(0.1, lambda: pub.publish(String(data='over loopback DDS')))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""

LISTENER = """
import sys
import time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('vcan_vm_listener')
got = []
node.create_subscription(String, 'vcan_vm_chatter', lambda m: got.append(m.data), 10)
deadline = time.monotonic() + 120.0
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.2)
print(got[0] if got else 'nothing', flush=True)
node.destroy_node()
rclpy.try_shutdown()
sys.exit(0 if got else 1)
"""


def test_rclpy_talks_across_two_processes(ros_env):
    with subprocess.Popen([sys.executable, '-c', TALKER], env=ros_env) as talker:
        try:
            listener = subprocess.run(
                [sys.executable, '-c', LISTENER],
                check=False,
                env=ros_env,
                capture_output=True,
                text=True,
                timeout=240,
            )
        finally:
            talker.send_signal(signal.SIGINT)
            try:
                talker.wait(timeout=30)
            except subprocess.TimeoutExpired:
                talker.kill()
    assert listener.returncode == 0, listener.stdout + listener.stderr
    assert listener.stdout.strip() == 'over loopback DDS'
