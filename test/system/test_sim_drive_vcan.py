"""The sim_drive node as its own process on a real SocketCAN vcan0.

The test is the master: python-can on vcan0 for NMT, SYNC and RPDO1, the canopen
package's SDO client for the configuration, and the master heartbeat from a separate
process through the kernel's broadcast manager, killed with SIGKILL to play a master
that dies. Runs where vcan0 exists:
``tools/vcan_vm.sh .venv/bin/python -m pytest -m vcan test/system/test_sim_drive_vcan.py``.
"""

import signal
import subprocess
import sys
import time
from collections.abc import Callable

import can
import canopen
import pytest

from spheroplat_ros.chain import bus_parameters, node_command
from spheroplat_ros.chain import node as chain_node
from spheroplat_ros.core.can import pdo
from spheroplat_ros.core.can.canopen_ids import CobFunction, NmtCommand, NmtState, split_cob_id
from spheroplat_ros.core.can.cia402 import Cia402State, decode_state
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.sim.drive import SimDriveConfig
from spheroplat_ros.core.sim.objects import drive_object_dictionary

from conftest import PLATFORM_YAML, REPO_ROOT, stop_process

pytestmark = pytest.mark.vcan
PARAMS = load_parameters(PLATFORM_YAML)
NODES = {j: int(PARAMS[f'drives.{j}.node_id']) for j in ('yaw', 'crank')}
MASTER_ID = int(PARAMS['can.master_node_id'])
DEADLINE = 90.0  # s: a guard against a hang (the VM may emulate the CPU), not a timing
HEARTBEAT_TIMEOUT_MS = 300
MASTER_HEARTBEAT = f"""
import time, can
bus = can.Bus(interface='socketcan', channel='vcan0')
frame = can.Message(arbitration_id={0x700 + MASTER_ID}, data=[{int(NmtState.OPERATIONAL)}],
                    is_extended_id=False)
bus.send_periodic(frame, {PARAMS['can.master_heartbeat_period']})
print('beating', flush=True)
time.sleep(3600)
"""


class Watcher:
    """Collects every frame on vcan0 and waits for conditions on them."""

    def __init__(self) -> None:
        self.bus = can.Bus(interface='socketcan', channel='vcan0')
        self.frames: list[can.Message] = []

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            msg = self.bus.recv(timeout=max(0.0, end - time.monotonic()))
            if msg is None:
                return
            self.frames.append(msg)

    def of(self, function: CobFunction, node_id: int | None = None) -> list[can.Message]:
        out = []
        for msg in self.frames:
            f, n = split_cob_id(msg.arbitration_id, msg.is_extended_id)
            if f is function and node_id in (None, n):
                out.append(msg)
        return out

    def wait(
        self, condition: Callable[[], bool], what: str, proc: subprocess.Popen | None = None
    ) -> None:
        end = time.monotonic() + DEADLINE
        while not condition():
            assert proc is None or proc.poll() is None, f'sim_drive exited:\n{proc.stdout.read()}'
            assert time.monotonic() < end, f'timed out waiting for {what}'
            self.pump(0.05)

    def send(self, arbitration_id: int, data: bytes = b'') -> None:
        self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))


def _cycle(watcher: Watcher, controlword: int, positions: dict[int, int]) -> dict[int, pdo.Tpdo1]:
    """SYNC, then RPDO1 to both drives; return the TPDO1s the SYNC brought."""
    start = len(watcher.frames)
    watcher.send(0x080)
    watcher.pump(0.02)
    answers = {
        split_cob_id(m.arbitration_id)[1]: pdo.decode_tpdo1(m.data)
        for m in watcher.frames[start:]
        if split_cob_id(m.arbitration_id)[0] is CobFunction.TPDO1
    }
    for node_id, position in positions.items():
        watcher.send(0x200 + node_id, pdo.encode_rpdo1(controlword, position))
    return answers


def test_sim_drive_process_boots_answers_sync_and_stops_when_the_master_dies(ros_env):
    watcher = Watcher()  # open before the process starts: see the boot-ups
    command = node_command(
        chain_node('sim_drive'), str(PLATFORM_YAML), bus_parameters('socketcan', 'vcan0')
    )
    proc = subprocess.Popen(
        command,
        env=ros_env,
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    beat = None
    network = canopen.Network(bus=can.Bus(interface='socketcan', channel='vcan0'))
    try:
        watcher.wait(
            lambda: all(watcher.of(CobFunction.HEARTBEAT, n) for n in NODES.values()),
            'the boot-up messages',
            proc,
        )
        for node_id in NODES.values():
            assert bytes(watcher.of(CobFunction.HEARTBEAT, node_id)[0].data) == b'\x00'

        # Configure both drives with the canopen package, as the driver does.
        network.connect()
        for joint, node_id in NODES.items():
            od = drive_object_dictionary(SimDriveConfig.from_parameters(PARAMS, joint))
            node = network.add_node(canopen.RemoteNode(node_id, od))
            node.sdo.RESPONSE_TIMEOUT = 5.0  # an emulated VM on a loaded host
            node.sdo['Modes of operation'].raw = 8
            node.sdo['Producer heartbeat time'].raw = 50
            node.sdo['Consumer heartbeat time']['Consumer heartbeat time 1'].raw = (
                MASTER_ID << 16 | HEARTBEAT_TIMEOUT_MS
            )
            assert node.sdo['Modes of operation display'].raw == 8

        # The master's heartbeat, from a process of its own through the kernel's BCM.
        beat = subprocess.Popen(
            [sys.executable, '-c', MASTER_HEARTBEAT],
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert beat.stdout.readline().strip() == 'beating'
        watcher.send(0x000, pdo.encode_nmt(NmtCommand.START, 0))

        # SYNC is answered by TPDO1; enable both drives through 0x06 -> 0x07 -> 0x0F.
        positions = dict.fromkeys(NODES.values(), 0)
        for controlword, goal in (
            (0x06, Cia402State.READY_TO_SWITCH_ON),
            (0x07, Cia402State.SWITCHED_ON),
            (0x0F, Cia402State.OPERATION_ENABLED),
        ):
            end = time.monotonic() + DEADLINE
            while True:
                answers = _cycle(watcher, controlword, positions)
                positions.update({n: a.position_counts for n, a in answers.items()})
                if set(answers) == set(NODES.values()) and all(
                    decode_state(a.statusword) is goal for a in answers.values()
                ):
                    break
                assert time.monotonic() < end, f'drives not {goal.value}: {answers}'
        assert {split_cob_id(m.arbitration_id)[1] for m in watcher.of(CobFunction.TPDO1)} == set(
            NODES.values()
        )
        assert not watcher.of(CobFunction.EMCY)

        # The master dies: SIGKILL takes its BCM heartbeat with it. Each drive notices
        # within its consumer time, sends EMCY 0x8130 and faults by itself.
        beat.send_signal(signal.SIGKILL)
        beat.wait(timeout=30)
        killed = time.monotonic()
        watcher.wait(lambda: len(watcher.of(CobFunction.EMCY)) >= 2, "the drives' EMCY")
        emcys = {
            split_cob_id(m.arbitration_id)[1]: pdo.decode_emcy(m.data)
            for m in watcher.of(CobFunction.EMCY)
        }
        assert set(emcys) == set(NODES.values())
        assert all(e.error_code == 0x8130 for e in emcys.values()), emcys
        print(f'EMCY {time.monotonic() - killed:.3f} s after the kill')
        watcher.pump(0.3)
        for joint, node_id in NODES.items():
            # Default 0x1029: pre-operational; the heartbeat says so, SDO still answers.
            assert bytes(watcher.of(CobFunction.HEARTBEAT, node_id)[-1].data) == b'\x7f'
            statusword = network[node_id].sdo['Statusword'].raw
            assert decode_state(statusword) is Cia402State.FAULT, (joint, hex(statusword))
    finally:
        if beat is not None and beat.poll() is None:
            beat.kill()
            beat.wait()
        network.disconnect()
        watcher.bus.shutdown()
        output = stop_process(proc)
    assert proc.returncode == 0, output
    assert 'Traceback' not in output, output
