"""tools/stall_watch.py against a stand-in driver on python-can's udp_multicast bus.

The stand-in sends SYNC every 4 ms, then stops for 0.4 s inside a function named for the
occasion: the watch must send SIGUSR1 during that gap, and the stand-in's faulthandler
(``nodes/realtime_log.enable_stack_dump``, as every node registers it) must print that
function in each thread's stack, from the C handler, while the GIL-holding thread sleeps.
"""

import os
import subprocess
import sys

from spheroplat_ros.cli.demo import free_udp_port

from conftest import REPO_ROOT

STAND_IN = """
import sys, threading, time
import can
from spheroplat_ros.core.can.can_bus import bus_arguments
from spheroplat_ros.nodes.realtime_log import enable_stack_dump
enable_stack_dump()
channel = sys.argv[-1].split(':=', 1)[1]
bus = can.Bus(**bus_arguments('udp_multicast', channel))
sync = can.Message(arbitration_id=0x080, data=b'', is_extended_id=False)
threading.Thread(target=time.sleep, args=(30,), name='bystander', daemon=True).start()
print('ready', flush=True)
def the_stall_of_this_test():
    time.sleep(0.4)  # the GIL is released here; faulthandler needs it not at all
def cycle(seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        bus.send(sync)
        time.sleep(0.004)
time.sleep(1.0)  # the watch has joined the group
cycle(1.0)
the_stall_of_this_test()
cycle(0.5)
bus.shutdown()
"""


def test_a_stall_of_the_sync_dumps_the_stacks_of_the_stalled_process():
    channel = f'239.74.163.9:{free_udp_port()}'  # below DDS's ports (cli/demo.py)
    env = {**os.environ, 'PYTHONPATH': str(REPO_ROOT)}
    stand_in = subprocess.Popen(
        [
            sys.executable,
            '-c',
            STAND_IN,
            'spheroplat_ros.nodes.driver_node',
            '-p',
            'can.interface:=udp_multicast',
            '-p',
            f'can.channel:={channel}',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert stand_in.stdout.readline().strip() == 'ready'
        watch = subprocess.run(
            [
                sys.executable,
                str(REPO_ROOT / 'tools' / 'stall_watch.py'),
                '--pid',
                str(stand_in.pid),
                '--gap-ms',
                '150',
            ],
            env={**env, 'PYTHONUNBUFFERED': '1'},
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        _, stderr = stand_in.communicate(timeout=30)
    finally:
        stand_in.kill()
    # The watch hears the bus of the driver's command line, dumps once in the gap (and
    # once more when the stand-in stops for good), and ends with the process.
    assert f'driver pid {stand_in.pid} on udp_multicast {channel}' in watch.stdout
    assert watch.stdout.count('dumped') >= 1, watch.stdout + watch.stderr
    assert 'SYNC again after' in watch.stdout
    assert 'in the_stall_of_this_test' in stderr, stderr
    assert stderr.count('Thread 0x') + stderr.count('Current thread 0x') >= 2, stderr
