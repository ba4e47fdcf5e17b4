"""How fast the simulated drives answer: SYNC -> TPDO1 latency and lost answers.

    .venv/bin/python bench/bench_sim_drive.py [--period 0.001] [--seconds 3]
        [--interface virtual --channel bench]

Two simulated drives (config/platform.yaml) run in their thread; this process plays the
master at the given cycle: SYNC, then RPDO1 to each drive. It reports, per cycle
period, how many SYNCs got both TPDO1s before the next SYNC and the SYNC -> TPDO1
latency percentiles (a late TPDO1 counts against the SYNC after it). On
the virtual bus both ends share one process (and its GIL), so the numbers are an upper
bound of the simulation's cost, not of a real bus. Not a test: nothing is asserted.
"""

import argparse
import statistics
import threading
import time

import can

from spheroplat_ros.core.can import pdo
from spheroplat_ros.core.can.canopen_ids import NmtCommand
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.sim.drives import SimulatedDrives


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--period', type=float, nargs='+', default=[0.004, 0.001])
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--interface', default='virtual')
    parser.add_argument('--channel', default='bench')
    args = parser.parse_args()
    params = load_parameters()
    nodes = [int(params[f'drives.{j}.node_id']) for j in ('yaw', 'crank')]
    sim_bus = can.Bus(interface=args.interface, channel=args.channel, receive_own_messages=False)
    master = can.Bus(interface=args.interface, channel=args.channel, receive_own_messages=False)
    drives = SimulatedDrives.from_parameters(sim_bus, params)
    drives.start()
    time.sleep(float(params['sim.boot_delay']) + 0.2)
    master.send(
        can.Message(
            arbitration_id=0, data=pdo.encode_nmt(NmtCommand.START, 0), is_extended_id=False
        )
    )
    try:
        for period in args.period:
            answers: dict[int, list[float]] = {}
            sent: list[float] = []
            stop = threading.Event()

            def listen(answers=answers, sent=sent, stop=stop) -> None:
                while not stop.is_set():
                    msg = master.recv(0.05)
                    if msg is not None and 0x181 <= msg.arbitration_id <= 0x1FF and sent:
                        answers.setdefault(len(sent) - 1, []).append(
                            time.perf_counter() - sent[-1]
                        )

            listener = threading.Thread(target=listen, daemon=True)
            listener.start()
            cycles = round(args.seconds / period)
            start = time.perf_counter()
            for k in range(cycles):
                time.sleep(max(0.0, start + k * period - time.perf_counter()))
                sent.append(time.perf_counter())
                master.send(can.Message(arbitration_id=0x080, is_extended_id=False))
                for node_id in nodes:
                    master.send(
                        can.Message(
                            arbitration_id=0x200 + node_id,
                            data=pdo.encode_rpdo1(0x06, 0),
                            is_extended_id=False,
                        )
                    )
            time.sleep(0.1)
            stop.set()
            listener.join()
            complete = sum(1 for v in answers.values() if len(v) >= len(nodes))
            latencies = sorted(x * 1e3 for v in answers.values() for x in v)
            quantiles = statistics.quantiles(latencies, n=100) if len(latencies) > 1 else [0.0]
            print(
                f'period {period * 1e3:.1f} ms: {complete}/{cycles} SYNCs answered by '
                f'all {len(nodes)} drives before the next SYNC; SYNC->TPDO1 latency p50 '
                f'{statistics.median(latencies):.3f} ms, p99 {quantiles[-1]:.3f} ms, '
                f'max {latencies[-1]:.3f} ms'
            )
    finally:
        drives.close()
        master.shutdown()
        sim_bus.shutdown()


if __name__ == '__main__':
    main()
