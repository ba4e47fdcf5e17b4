"""A deterministic bench for DriveMaster: the simulated drives on python-can's virtual bus.

Time is a ManualClock that the harness advances; the master's bus is polled (no receive
thread) and the simulated drives are stepped, so each cycle runs in a fixed order:
master cycle (SYNC, RPDO1s) -> drives process SYNC and RPDOs (TPDO1s) -> master reads the
TPDO1s -> master tick (heartbeat, supervision). A third bus on the channel records
every frame, as a candump on a real bus would.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import can

from spheroplat_ros.core.can.pdo import decode_rpdo1
from spheroplat_ros.core.config import load_parameters
from spheroplat_ros.core.driver.config import MasterConfig
from spheroplat_ros.core.driver.drive_master import DriveMaster
from spheroplat_ros.core.driver.status import MasterPhase
from spheroplat_ros.core.sim.drives import ManualClock, SimulatedDrives

_channels = itertools.count()


def platform_params(**overrides: Any) -> dict[str, Any]:
    params = load_parameters()
    params.update({'can.interface': 'virtual', 'driver.use_bcm_sync': False})
    params.update({k.replace('__', '.'): v for k, v in overrides.items()})
    return params


def relaxed_params() -> dict[str, Any]:
    """Timing a loaded 2-core host can keep with Python SYNC and in-process drives.

    The threaded tests check the real threads' plumbing; the rules' timing is checked
    deterministically (with :class:`Harness`).
    """
    return platform_params(
        can__tpdo_missing_cycles=25,
        can__master_heartbeat_period=0.3,
        can__drive_heartbeat_period=0.3,
        drives__yaw__following_error_window=200000,
        drives__crank__following_error_window=400000,
    )


class Harness:
    def __init__(self, params: dict[str, Any] | None = None, **config_changes: Any) -> None:
        self.params = platform_params() if params is None else params
        self.channel = f'harness-{next(_channels)}'
        self.clock = ManualClock(100.0)
        self.sim_bus = can.Bus(interface='virtual', channel=self.channel)
        self.master_bus = can.Bus(interface='virtual', channel=self.channel)
        self.spy_bus = can.Bus(interface='virtual', channel=self.channel)
        self.drives = SimulatedDrives.from_parameters(self.sim_bus, self.params, clock=self.clock)
        self.config = replace(MasterConfig.from_parameters(self.params), **config_changes)
        self.faults: list[Any] = []
        self.master = DriveMaster(
            self.master_bus, self.config, clock=self.clock, on_fault=self.faults.append
        )
        self.frames: list[can.Message] = []
        self.drives.power_on()

    @property
    def dt(self) -> float:
        return self.config.cycle_period

    def _pump(self, stop: threading.Event, cycles: bool, once: Callable[[], bool] | None) -> None:
        while not stop.is_set():
            if once is not None and not once():
                time.sleep(0.0002)  # the call has not made its first request yet
                continue
            once = None
            if cycles:
                self.step()
            else:
                self.clock.advance(0.001)
                self.drives.step()
                self.master.poll()
                self.master.tick()
                self._record()
            time.sleep(0.0002)

    def blocking(
        self, call: Any, *args: Any, cycles: bool = True, once: Callable[[], bool] | None = None
    ) -> Any:
        """Run a blocking master call while a thread advances time and moves the frames.

        With ``once``, time stands still until ``once()`` holds (the call's first request
        made), so that the call starts at a known cycle however late its thread runs.
        """
        stop = threading.Event()
        pump = threading.Thread(target=self._pump, args=(stop, cycles, once), daemon=True)
        pump.start()
        try:
            return call(*args)
        finally:
            stop.set()
            pump.join()

    def start_up(self) -> None:
        self.blocking(self.master.start_up, cycles=False)

    def step(self, cycles: int = 1) -> None:
        for _ in range(cycles):
            self.clock.advance(self.dt)
            self.master.cycle()
            self.drives.step()
            self.master.poll()
            self.master.tick()
            self._record()

    def _record(self) -> None:
        while (msg := self.spy_bus.recv(0.0)) is not None:
            self.frames.append(msg)

    def enable(self, max_cycles: int = 200) -> None:
        self.master.start_cycle()
        self.master.request_enable()
        for _ in range(max_cycles):
            self.step()
            if self.master.phase is MasterPhase.ENABLED:
                return
        raise AssertionError(f'not enabled after {max_cycles} cycles: {self.master.status()}')

    def rpdos(self, node_id: int, since: int = 0) -> list[tuple[int, int]]:
        """(controlword, target counts) of every RPDO1 to ``node_id`` recorded."""
        return [
            tuple(decode_rpdo1(m.data))
            for m in self.frames[since:]
            if m.arbitration_id == 0x200 + node_id
        ]

    def close(self) -> None:
        self.master.close()
        self.drives.close()
        for bus in (self.master_bus, self.sim_bus, self.spy_bus):
            bus.shutdown()
