"""The CANopen master for the platform's two CiA 402 drives, on an injected bus and clock.

:class:`DriveMaster` owns nothing but what it is given: a ``can.BusABC`` (socketcan on
vcan0/can0, python-can's ``virtual`` in host tests), a monotonic clock (s) and a
:class:`~.config.MasterConfig` built from ``config/platform.yaml``. It does, in this order:

1. **Start-up** (:meth:`start_up`, blocking, only while the cycle does not run): NMT reset
   communication for each drive, wait for its boot-up (0x700 + id, data 0x00), SDO
   configuration with the ``canopen`` package's SDO client (:mod:`.sdo_configuration`:
   0x6060 = 8 cyclic synchronous position, 0x60C2 interpolation period = the cycle,
   0x1017 producer heartbeat, 0x1016 consumer of the master's heartbeat, 0x607D software
   position limits from the joint range, 0x6065 following-error window, 0x605A
   quick-stop option), read 0x6064 and 0x6041, then NMT start (0x000, ``01 id``). The SDO
   client blocks for up to ``sdo_timeout`` per transfer; that is why it never runs inside
   the cycle.
2. **The cycle** (:meth:`cycle`, every ``cycle_period``, default 4 ms): supervision, then
   for each drive a controlword from the CiA 402 table (:func:`.cia402.controlword_towards`)
   and a target from its :class:`~.limits.MotionLimiter`, SYNC (0x080) and RPDO1
   (0x200 + id: controlword, target counts). The drives apply an RPDO at the next SYNC and
   answer each SYNC with TPDO1 (statusword, position actual).
3. **Housekeeping** (:meth:`tick`, every :attr:`MasterConfig.tick_period`): the master's heartbeat
   every ``master_heartbeat_period`` (100 ms) and the time-based supervision.

Where the SYNC comes from (``use_bcm_sync``):

* ``False``: :meth:`cycle` sends it, so its period is the caller's timer's (a ROS timer,
  or :class:`CycleRunner`), with Python's jitter.
* ``True``: ``bus.send_periodic`` hands the SYNC to the kernel's broadcast manager (can-bcm
  on socketcan), which sends it from an hrtimer whatever the process does. The raw socket
  sees those frames (the BCM socket is another socket), and each SYNC seen triggers
  :meth:`cycle` on the receive thread, so the RPDOs follow the kernel's clock with one
  Python wake-up of latency and never drift against the SYNC.

  If the process **stalls**, the kernel keeps sending SYNC: the drives hold the last
  target (their following-error and acceleration limits apply). The SYNCs that piled up
  meanwhile are *late* (seen a cycle or more after the kernel sent them, by their receive
  timestamps): the next SYNC is already out, so an RPDO for them would reach the drives
  together with the next one, and a drive applies only the last RPDO it holds at a SYNC.
  Answering each late SYNC would advance the limiter once per SYNC in a burst and hand
  the drives the sum as one step (a 200 ms stall at 1.5 rad/s: 0.3 rad at once, a
  following-error fault at best). So a late SYNC is counted (TPDO1 supervision, the
  diagnostics' ``late SYNCs``) but sends no RPDO, unless a fault is latched (the quick
  stop then goes out at once, on the hold target). The drives' demand stood still, so
  the limiter is set at rest on it, and the first SYNC seen in time moves it one cycle
  on from there, accelerating within its limits. SYNCs seen only late for
  ``sync_timeout`` count as missing (``SYNC_MISSING``). And since the master's
  heartbeat is sent by Python (deliberately not by the BCM), a stall longer than the
  drives' consumer time (0x1016, 3 x 100 ms) makes them stop by themselves. If the
  process **dies**, the kernel closes its sockets, the BCM task dies with its socket, the
  SYNC and the heartbeat stop, and the drives' heartbeat consumer stops them.

Safety, whatever :meth:`set_setpoint` receives: each target goes through the joint's
:class:`~.limits.MotionLimiter` (range, velocity, acceleration; never NaN, never a step)
and is clamped into the joint range in counts; a setpoint older than
``setpoint_timeout`` (0.1 s) ramps the joints to neutral within the limits and holds
there. The supervision rules of :mod:`.supervision` latch faults; any fault quick-stops
both drives (controlword 0x02) until :meth:`recover`.

>>> import can
>>> from spheroplat_ros.core.config import load_parameters
>>> params = load_parameters()
>>> params.update({'can.interface': 'virtual', 'can.channel': 'doc', 'driver.use_bcm_sync': False})
>>> config = MasterConfig.from_parameters(params)
>>> bus = can.Bus(interface='virtual', channel='doc')
>>> master = DriveMaster(bus, config)
>>> master.phase
<MasterPhase.IDLE: 'idle'>
>>> [d.name for d in config.drives], config.cycle_period
(['yaw', 'crank'], 0.004)
>>> bus.shutdown()
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import can
import canopen
from canopen.sdo import SdoClient

from spheroplat_ros.core.can.canopen_ids import (
    NMT_COB_ID,
    SYNC_COB_ID,
    CobFunction,
    NmtCommand,
    NmtState,
    cob_id,
    split_cob_id,
)
from spheroplat_ros.core.can.cia402 import (
    Cia402Command,
    Cia402Error,
    Cia402State,
    Controlword,
    controlword_towards,
)
from spheroplat_ros.core.can.frame_time import frame_age
from spheroplat_ros.core.can.pdo import (
    FrameError,
    decode_emcy,
    decode_heartbeat,
    decode_tpdo1,
    encode_heartbeat,
    encode_nmt,
    encode_rpdo1,
    encode_sync,
)
from spheroplat_ros.core.can.receive_thread import ReceiveThread
from spheroplat_ros.core.driver.config import DriveConfig, MasterConfig
from spheroplat_ros.core.driver.device_setup import (
    check_device,
    identity_text,
    map_pdos,
    verify_pdos,
    write_extra_sdos,
)
from spheroplat_ros.core.driver.sdo_configuration import configure_drive, wait_for_sdo
from spheroplat_ros.core.driver.setpoints import Setpoint
from spheroplat_ros.core.driver.status import (
    DriveStatus,
    MasterError,
    MasterPhase,
    MasterStatus,
)
from spheroplat_ros.core.driver.supervision import (
    COMMUNICATION_RULES,
    CYCLE_RULES,
    MOTION_RULES,
    BusObservation,
    DriveObservation,
    Fault,
    FaultCause,
    SupervisionContext,
    bus_error_from_frame,
    evaluate,
)
from spheroplat_ros.core.motion.limits import LimitsError, MotionLimiter
from spheroplat_ros.core.realtime import RealtimeGrant, RealtimeLoop

logger = logging.getLogger(__name__)

#: s: a SYNC's receive timestamp older than this is of another time base (an unstamped
#: frame's 0.0), not a stall, and the SYNC counts as seen in time. The heartbeat
#: supervision ends any real stall long before.
SYNC_AGE_TRUSTED = 60.0

#: s: at most one log line per drive and kind of frame (EMCY, malformed) in this time; a
#: storm (an EMCY at 1 kHz) is counted in the next line and in the diagnostics, not
#: echoed line by line to /rosout (issue 9).
FRAME_LOG_PERIOD = 1.0

#: Cycles from an RPDO to the TPDO1 that shows its target reached: the RPDO sent after
#: SYNC k is applied at SYNC k + 1 and its position is sampled at SYNC k + 2.
DEMAND_LAG_CYCLES = 2


@dataclass
class _Drive:
    """A drive's configuration, observations, limiter and demand history."""

    config: DriveConfig
    obs: DriveObservation
    limiter: MotionLimiter
    sdo: SdoClient
    node: canopen.RemoteNode  #: the canopen view of the drive (SDO client, PDO maps)
    last_controlword: int = 0
    last_target_counts: int = 0
    #: SYNC index of the first 'enable operation' RPDO of this enabling (None: none sent
    #: yet); only a TPDO1 answering a later SYNC than it can confirm operation enabled.
    enable_sync: int | None = None
    last_tpdo_sync: int = -1  #: SYNC index when the last TPDO1 arrived
    demands: deque[tuple[int, int]] = field(default_factory=lambda: deque(maxlen=8))
    #: kind of frame -> (time of its last log line (s), frames not logged since)
    logged: dict[str, tuple[float, int]] = field(default_factory=dict)

    def log_due(self, kind: str, now: float) -> int | None:
        """Frames of ``kind`` not logged since the last line, if a line is due; else None."""
        last, unlogged = self.logged.get(kind, (-float('inf'), 0))
        if now - last < FRAME_LOG_PERIOD:
            self.logged[kind] = (last, unlogged + 1)
            return None
        self.logged[kind] = (now, 0)
        return unlogged


class DriveMaster:
    """The CANopen master of the yaw and crank drives (see the module docstring).

    Thread-safe: the receive thread, the cycle, :meth:`set_setpoint` and the requests may
    run on different threads; one lock guards the state. ``on_fault`` is called (outside
    the lock) with each newly latched :class:`~.supervision.Fault`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        config: MasterConfig,
        clock: Callable[[], float] = time.monotonic,
        on_fault: Callable[[Fault], None] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.bus = bus
        self.config = config
        self.clock = clock
        #: The frames' time base (python-can: Unix time, s), for the age of a SYNC.
        self.wall_clock = wall_clock
        self.on_fault = on_fault
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        # The canopen package's SDO client, fed by our receive thread (no second reader).
        self._network = canopen.Network(bus)
        self._drives: list[_Drive] = []
        for drive in config.drives:
            # The drive's own dictionary (its EDS), for its PDO parameters and data types.
            node = canopen.RemoteNode(drive.node_id, drive.dictionary())
            node.associate_network(self._network)  # subscribes its SDO responses
            sdo = node.sdo
            sdo.RESPONSE_TIMEOUT = config.sdo_timeout
            obs = DriveObservation(
                drive.name,
                drive.node_id,
                following_error_window_counts=drive.following_error_window_counts,
                position_range_counts=drive.counts_range,
            )
            self._drives.append(
                _Drive(drive, obs, MotionLimiter.for_joint(drive.limits), sdo, node)
            )
        self._by_node = {d.config.node_id: d for d in self._drives}
        self.bus_obs = BusObservation()
        self.phase = MasterPhase.IDLE
        self._faults: list[Fault] = []
        self._armed: frozenset[FaultCause] = frozenset()
        self._setpoint: Setpoint | None = None
        self._setpoint_fresh = False
        self._cycling = False
        self._cycles = 0
        self._syncs = 0
        #: time.monotonic() (s) just after this master last sent a SYNC (None: never)
        self.last_sync_monotonic_s: float | None = None
        self._sync_task: can.broadcastmanager.CyclicSendTaskABC | None = None
        self._last_heartbeat_sent: float | None = None
        self._send_failed = False
        self._pending_faults: list[Fault] = []
        self._receiver: ReceiveThread | None = None

    # ------------------------------------------------------------------ receive path
    def open(self) -> RealtimeGrant | None:
        """Start the receive thread on the bus (real-time where permitted); return its grant.

        In BCM mode each SYNC seen there runs the cycle's RPDOs, so it is on the cycle path.
        """
        with self._lock:
            if self._receiver is None:
                self._receiver = ReceiveThread(
                    self.bus,
                    lambda msg: self.handle_frame(msg, self.clock()),
                    self.handle_receive_error,
                    'drive-receive',
                    self.config.realtime_priority,
                ).start()
            receiver = self._receiver
        return receiver.grant

    def poll(self, now: float | None = None) -> int:
        """Process every frame waiting on the bus (instead of :meth:`open`'s thread).

        For deterministic tests with a manual clock; returns the number of frames.
        """
        if self._receiver is not None:
            raise MasterError('poll() competes with the receive thread of open()')
        count = 0
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except can.CanError as exc:
                self.handle_receive_error(exc)
                return count
            if msg is None:
                return count
            count += 1
            self.handle_frame(msg, self.clock() if now is None else now)

    def handle_receive_error(self, exc: Exception) -> None:
        """Latch BUS_DOWN: the bus failed a receive (the interface went down)."""
        with self._lock:
            if not self.bus_obs.down:
                logger.error('CAN receive failed: %s', exc)
            self.bus_obs.down = f'receive failed: {exc}'
            self._supervise(self.clock())
        self._report_faults()

    def handle_frame(self, msg: can.Message, now: float) -> None:
        """Record one received frame at time ``now`` (s); a kernel SYNC runs the cycle."""
        if msg.is_error_frame:
            self._on_error_frame(msg)
            return
        if msg.is_remote_frame:
            return
        function, node_id = split_cob_id(msg.arbitration_id, msg.is_extended_id)
        if function is CobFunction.SDO_TX and node_id in self._by_node:
            self._network.notify(msg.arbitration_id, msg.data, msg.timestamp)
            return
        if function is CobFunction.SYNC:
            if self.config.use_bcm_sync:
                age = frame_age(msg.timestamp, self.wall_clock(), SYNC_AGE_TRUSTED)
                self._on_sync_seen(now, 0.0 if age is None else age)
            return
        drive = self._by_node.get(node_id)
        if drive is None:
            return
        with self._lock:
            try:
                if function is CobFunction.TPDO1:
                    self._on_tpdo1(drive, decode_tpdo1(msg.data), now)
                elif function is CobFunction.HEARTBEAT:
                    self._on_heartbeat(drive, decode_heartbeat(msg.data), now)
                elif function is CobFunction.EMCY:
                    self._on_emcy(drive, msg.data, now)
            except FrameError as exc:
                drive.obs.malformed += 1
                unlogged = drive.log_due('malformed', now)
                if unlogged is not None:
                    logger.warning(
                        '%s: malformed %s frame refused: %s%s',
                        drive.config.name,
                        function.value,
                        exc,
                        _since(unlogged),
                    )
            self._changed.notify_all()

    def _on_tpdo1(self, drive: _Drive, tpdo: Any, now: float) -> None:
        obs = drive.obs
        obs.statusword = tpdo.statusword
        obs.position_counts = tpdo.position_counts
        obs.last_tpdo = now
        obs.tpdo_count += 1
        obs.syncs_since_tpdo = 0
        drive.last_tpdo_sync = self._syncs
        demand = self._demand_at(drive, self._syncs - DEMAND_LAG_CYCLES)
        if demand is not None and self.phase is MasterPhase.ENABLED:
            obs.following_error_counts = tpdo.position_counts - demand
        else:
            obs.following_error_counts = 0

    @staticmethod
    def _demand_at(drive: _Drive, sync_index: int) -> int | None:
        for index, counts in reversed(drive.demands):
            if index <= sync_index:
                return counts
        return None

    def _on_heartbeat(self, drive: _Drive, state: NmtState, now: float) -> None:
        drive.obs.nmt_state = state
        drive.obs.last_heartbeat = now
        if state is NmtState.BOOT_UP:
            drive.obs.boot_ups += 1

    def _on_emcy(self, drive: _Drive, data: bytes | bytearray, now: float) -> None:
        message = decode_emcy(data)
        drive.obs.emcy_count += 1
        unlogged = drive.log_due('emcy', now)
        if message.is_reset:
            if unlogged is not None:
                logger.info('%s: EMCY error reset%s', drive.config.name, _since(unlogged))
            return
        if unlogged is not None:
            logger.error(
                '%s (node %d): EMCY 0x%04X %s%s',
                drive.config.name,
                drive.config.node_id,
                message.error_code,
                message.description,
                _since(unlogged),
            )
        drive.obs.active_emcy = message

    def _on_error_frame(self, msg: can.Message) -> None:
        bus_off, passive = bus_error_from_frame(msg.arbitration_id, msg.data)
        with self._lock:
            self.bus_obs.error_frames += 1
            if bus_off:
                self.bus_obs.down = 'controller bus-off (error frame)'
            if passive:
                self.bus_obs.error_passive = True
            self._supervise(self.clock())
        self._report_faults()

    def _on_sync_seen(self, now: float, age: float) -> None:
        """Handle a kernel SYNC seen at ``now``, ``age`` s after it was on the bus.

        A late one (``age`` of a cycle or more: see the module docstring) sends no RPDO
        and leaves :attr:`BusObservation.last_sync_seen`, so that only a SYNC answered
        in time counts as seen.
        """
        with self._lock:
            if not self._cycling:
                return
            late = age >= self.config.cycle_period
            if late:
                self.bus_obs.late_syncs += 1
            else:
                self.bus_obs.last_sync_seen = now
            self._supervise(now, at_sync=True)  # N SYNCs without TPDO1 -> fault
            self._syncs += 1
            for drive in self._drives:
                drive.obs.syncs_since_tpdo += 1
            if not late or self._faults:
                self._run_cycle(now, send_sync=False)
            else:
                for drive in self._drives:  # the drives hold their target: so does it
                    drive.limiter.reset(drive.limiter.state.position)
            self._heartbeat_if_due(now)
        self._report_faults()

    # ------------------------------------------------------------------ sending
    def _send(self, arbitration_id: int, data: bytes) -> bool:
        try:
            self.bus.send(
                can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
            )
        except can.CanError as exc:
            if not self.bus_obs.down:
                logger.error('CAN send of 0x%03X failed: %s', arbitration_id, exc)
            self.bus_obs.down = f'send failed: {exc}'
            return False
        return True

    def _send_nmt(self, command: NmtCommand, node_id: int) -> None:
        if not self._send(NMT_COB_ID, encode_nmt(command, node_id)):
            raise MasterError(f'NMT {command.name} to node {node_id}: {self.bus_obs.down}')

    # ------------------------------------------------------------------ start-up
    def start_up(self) -> None:
        """Bring both drives from any state to NMT operational, configured (blocking).

        Needs the receive path running (:meth:`open`, or another thread calling
        :meth:`poll`). Raises :class:`MasterError` naming the drive and the step that failed.
        """
        with self._lock:
            if self._cycling:
                raise MasterError('start-up needs the cycle stopped')
            self.phase = MasterPhase.STARTING
            self._armed = frozenset({FaultCause.BUS_DOWN})
            self.bus_obs.down = ''
            for drive in self._drives:
                drive.obs.boot_ups = 0
                drive.obs.nmt_state = None
        deadline = time.monotonic() + self.config.startup_timeout
        for drive in self._drives:
            self._send_nmt(NmtCommand.RESET_COMMUNICATION, drive.config.node_id)
        for drive in self._drives:
            self._wait(
                partial(_booted, drive),
                deadline,
                f'{drive.config.name} (node {drive.config.node_id}): no boot-up '
                f'after reset communication',
            )
        for drive in self._drives:
            wait_for_sdo(drive.config, drive.sdo, deadline)
            self._configure_drive(drive)
        for drive in self._drives:
            self._send_nmt(NmtCommand.START, drive.config.node_id)
        for drive in self._drives:
            self._wait(
                partial(_operational, drive),
                deadline,
                f'{drive.config.name} (node {drive.config.node_id}): '
                'heartbeat does not show operational after NMT start',
            )
        with self._lock:
            now = self.clock()
            for drive in self._drives:
                drive.obs.last_heartbeat = now
                drive.obs.active_emcy = None
            self.phase = MasterPhase.CONFIGURED
            self._armed = COMMUNICATION_RULES
        logger.info(
            'drives configured and operational: %s',
            ', '.join(f'{d.config.name}={d.config.node_id}' for d in self._drives),
        )

    def _wait(self, predicate: Callable[[], bool], deadline: float, what: str) -> None:
        with self._changed:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0.0:
                    raise MasterError(f'{what} within {self.config.startup_timeout} s')
                self._changed.wait(min(left, 0.05))

    def _configure_drive(self, drive: _Drive) -> None:
        """Check the device, map its PDOs, configure it, verify the mapping (blocking)."""
        cfg = drive.config
        od = drive.node.object_dictionary
        vendor, product = check_device(cfg, drive.sdo)
        logger.info(
            '%s (node %d): CiA 402 drive, %s',
            cfg.name,
            cfg.node_id,
            identity_text(vendor, product),
        )
        map_pdos(cfg, drive.sdo, od)
        position, statusword = configure_drive(cfg, drive.sdo, self.config, od)
        write_extra_sdos(cfg, drive.sdo, od)
        verify_pdos(cfg, drive.node)
        with self._lock:
            drive.obs.position_counts = position
            drive.obs.statusword = statusword
            drive.last_target_counts = position
            self._hold_limiter(drive)
        logger.info(
            '%s (node %d) configured: position %d counts, statusword 0x%04X',
            cfg.name,
            cfg.node_id,
            position,
            statusword,
        )

    # ------------------------------------------------------------------ the cycle
    def start_cycle(self) -> None:
        """Start SYNC/RPDO cycling (drives stay disabled until :meth:`request_enable`)."""
        with self._lock:
            if self.phase not in (
                MasterPhase.CONFIGURED,
                MasterPhase.ENABLING,
                MasterPhase.ENABLED,
                MasterPhase.DISABLING,
            ):
                raise MasterError(f'cannot start the cycle in phase {self.phase.value}')
            if self._cycling:
                return
            for drive in self._drives:
                drive.obs.syncs_since_tpdo = 0
            self._cycling = True
            self._armed = CYCLE_RULES
            now = self.clock()
            self.bus_obs.last_sync_seen = now if self.config.use_bcm_sync else None
            if self.config.use_bcm_sync:
                sync = can.Message(
                    arbitration_id=SYNC_COB_ID, data=encode_sync(), is_extended_id=False
                )
                try:
                    self._sync_task = self.bus.send_periodic(sync, self.config.cycle_period)
                except (can.CanError, OSError) as exc:
                    self._cycling = False
                    raise MasterError(f'cannot start the periodic SYNC: {exc}') from exc

    def stop_cycle(self) -> None:
        """Stop SYNC/RPDO cycling (the kernel's SYNC task too)."""
        with self._lock:
            self._cycling = False
            task, self._sync_task = self._sync_task, None
            idle = self.phase in (MasterPhase.IDLE, MasterPhase.CLOSED)
            self._armed = frozenset() if idle else COMMUNICATION_RULES
            self.bus_obs.last_sync_seen = None
        if task is not None:
            try:
                task.stop()
            except (can.CanError, OSError) as exc:  # the interface may be down
                logger.warning('stopping the periodic SYNC: %s', exc)

    @property
    def cycling(self) -> bool:
        """True while SYNC/RPDO cycling runs."""
        return self._cycling

    def cycle(self, now: float | None = None) -> None:
        """One cycle: supervise, controlwords and targets, SYNC (unless the kernel's), RPDOs.

        With ``use_bcm_sync`` the cycle runs on each SYNC seen and this call only
        supervises; call it from the cycle thread (:class:`CycleRunner`) either way.
        """
        now = self.clock() if now is None else now
        with self._lock:
            if not self._cycling:
                return
            self._supervise(now, at_sync=not self.config.use_bcm_sync)
            if not self.config.use_bcm_sync:
                self._run_cycle(now, send_sync=True)
        self._report_faults()

    def _run_cycle(self, now: float, send_sync: bool) -> None:
        self._cycles += 1
        self._update_watchdog(now)
        frames = [self._next_rpdo(drive, now) for drive in self._drives]
        if send_sync:
            if not self._send(SYNC_COB_ID, encode_sync()):
                return
            self.last_sync_monotonic_s = time.monotonic()
            self._syncs += 1
            for drive in self._drives:
                drive.obs.syncs_since_tpdo += 1
        for drive, (controlword, counts) in zip(self._drives, frames, strict=True):
            drive.last_controlword, drive.last_target_counts = controlword, counts
            if (
                controlword == Cia402Command.ENABLE_OPERATION
                and drive.enable_sync is None
                and self.phase is MasterPhase.ENABLING
            ):
                drive.enable_sync = self._syncs
            drive.demands.append((self._syncs, counts))
            if not self._send(
                cob_id(CobFunction.RPDO1, drive.config.node_id), encode_rpdo1(controlword, counts)
            ):
                return

    def _next_rpdo(self, drive: _Drive, now: float) -> tuple[int, int]:
        """(controlword, target counts) for the drive in this cycle."""
        state = drive.obs.cia402_state
        if self._faults:
            # Quick stop (transition 11, then the drive holds in quick stop active with
            # 0x605A = 6); only a deactivation disables a quick-stopped drive (12).
            self._hold_limiter(drive)
            command = Cia402Command.QUICK_STOP
            if self.phase is MasterPhase.DISABLING and state is not Cia402State.OPERATION_ENABLED:
                command = Cia402Command.DISABLE_VOLTAGE
            return int(command), self._hold_counts(drive)
        target_state = {
            MasterPhase.ENABLING: Cia402State.OPERATION_ENABLED,
            MasterPhase.ENABLED: Cia402State.OPERATION_ENABLED,
            MasterPhase.STOPPING: Cia402State.OPERATION_ENABLED,
        }.get(self.phase, Cia402State.SWITCH_ON_DISABLED)
        try:
            controlword = (
                int(Cia402Command.DISABLE_VOLTAGE)
                if state is None
                else controlword_towards(state, target_state)
            )
        except Cia402Error:
            controlword = int(Cia402Command.DISABLE_VOLTAGE)
        if controlword & drive.last_controlword & Controlword.FAULT_RESET:
            controlword = int(Cia402Command.DISABLE_VOLTAGE)  # bit 7 low: the next is an edge
        if self.phase in (MasterPhase.ENABLED, MasterPhase.STOPPING):
            return controlword, self._motion_counts(drive, now)
        self._hold_limiter(drive)
        return controlword, self._hold_counts(drive)

    def _motion_counts(self, drive: _Drive, now: float) -> int:
        cfg = drive.config
        if self.phase is MasterPhase.STOPPING:
            target, velocity = drive.limiter.state.position, 0.0
        else:
            setpoint = self._setpoint
            if self._setpoint_fresh and setpoint is not None:
                target, velocity = setpoint.positions[cfg.name], setpoint.velocities[cfg.name]
            else:
                target, velocity = cfg.limits.range.neutral, 0.0
        motion = drive.limiter.step(target, self.config.cycle_period, velocity)
        return cfg.clamp_counts(cfg.scaling.to_counts(motion.position))

    def _update_watchdog(self, now: float) -> None:
        """Setpoint watchdog: stale after ``setpoint_timeout`` s -> ramp to neutral."""
        setpoint = self._setpoint
        fresh = setpoint is not None and now - setpoint.received <= self.config.setpoint_timeout
        if fresh != self._setpoint_fresh and self.phase is MasterPhase.ENABLED:
            if fresh:
                logger.info('setpoints arriving: following them')
            else:
                logger.warning(
                    'no setpoint for %.3f s: ramping to neutral, then holding',
                    self.config.setpoint_timeout,
                )
        self._setpoint_fresh = fresh

    @staticmethod
    def _hold_counts(drive: _Drive) -> int:
        """Target while not moving: where the drive is, so that enabling moves nothing.

        Clamped into the joint's range like every target: the position is what a TPDO1
        said, and a drive reporting (or a second device on its node id forging) a
        position outside the range put that outside target on the bus (issue 9). A drive
        outside its range is never enabled (``POSITION_OUT_OF_RANGE``).
        """
        measured = drive.obs.position_counts
        return (
            drive.last_target_counts if measured is None else drive.config.clamp_counts(measured)
        )

    @staticmethod
    def _hold_limiter(drive: _Drive) -> bool:
        """Put the limiter, at rest, where the drive is; False if that is outside the range."""
        measured = drive.obs.position_counts
        if measured is None:
            return False
        span = drive.config.counts_range
        if span is not None and not span[0] <= measured <= span[1]:
            return False
        position = drive.config.scaling.to_rad(measured)
        try:
            drive.limiter.reset(drive.config.limits.range.clamp(position))
        except LimitsError:  # pragma: no cover - counts inside the range are inside it
            return False
        return True

    # ------------------------------------------------------------------ housekeeping
    def tick(self, now: float | None = None) -> None:
        """Send the master's heartbeat when due and run the time-based supervision."""
        now = self.clock() if now is None else now
        with self._lock:
            if self.phase in (MasterPhase.IDLE, MasterPhase.CLOSED):
                return
            self._heartbeat_if_due(now)
            if getattr(self.bus, 'state', can.BusState.ACTIVE) is can.BusState.PASSIVE:
                self.bus_obs.error_passive = True
            self._supervise(now)
            self._advance_phase()
        self._report_faults()

    def _heartbeat_if_due(self, now: float) -> None:
        """Send the master's heartbeat (0x700 + 127, operational) once a period.

        Called by :meth:`tick` and, with the kernel's SYNC, on each SYNC seen: the
        heartbeat then comes from the thread that runs the cycle, so the drives' consumer
        (0x1016) notices when that thread stalls, and a busy executor does not delay it.
        """
        last = self._last_heartbeat_sent
        if last is None or now - last >= self.config.master_heartbeat_period:
            self._last_heartbeat_sent = now
            self._send(
                cob_id(CobFunction.HEARTBEAT, self.config.master_node_id),
                encode_heartbeat(NmtState.OPERATIONAL),
            )

    def _advance_phase(self) -> None:
        states = [d.obs.cia402_state for d in self._drives]
        if self.phase is MasterPhase.ENABLING and not self._faults:
            outside = [
                d
                for d in self._drives
                if d.obs.position_counts is not None and not self._hold_limiter(d)
            ]
            for drive in outside:  # never start moving from outside the range
                self._latch(
                    Fault(
                        FaultCause.POSITION_OUT_OF_RANGE,
                        drive.config.name,
                        f'{drive.obs.position_counts} counts outside '
                        f'{drive.config.counts_range}: not enabling',
                        self.clock(),
                        drive.config.node_id,
                    )
                )
            # The RPDO tagged k is applied at SYNC k + 1; the TPDO1 answering SYNC k + 2 is
            # the first to show its effect (a drive samples before it applies).
            confirmed = all(
                s is Cia402State.OPERATION_ENABLED
                and d.enable_sync is not None
                and d.last_tpdo_sync >= d.enable_sync + 2
                for s, d in zip(states, self._drives, strict=True)
            )
            if outside or not confirmed:
                return
            self.phase = MasterPhase.ENABLED
            self._armed = MOTION_RULES
            logger.info('both drives in operation enabled')
            self._changed.notify_all()
        elif self.phase is MasterPhase.STOPPING and all(
            d.limiter.state.velocity == 0.0 for d in self._drives
        ):
            self.phase = MasterPhase.DISABLING
            self._armed = CYCLE_RULES
            self._changed.notify_all()
        elif self.phase is MasterPhase.DISABLING and all(
            s in (Cia402State.SWITCH_ON_DISABLED, Cia402State.FAULT) for s in states
        ):
            self.phase = MasterPhase.CONFIGURED
            self._changed.notify_all()

    def _supervise(self, now: float, at_sync: bool = False) -> None:
        """Latch what the armed rules report.

        TPDO1s are counted against SYNCs only just before the next SYNC (``at_sync``): a
        TPDO1 answering the last SYNC may still be on its way at any other moment.
        """
        armed = self._armed if at_sync else self._armed - {FaultCause.TPDO_MISSING}
        if not armed:
            return
        ctx = SupervisionContext(
            now=now,
            drives=tuple(d.obs for d in self._drives),
            bus=self.bus_obs,
            armed=armed,
            heartbeat_timeout=self.config.heartbeat_timeout,
            tpdo_missing_cycles=self.config.tpdo_missing_cycles,
            sync_timeout=self.config.sync_timeout,
        )
        latched = {f.key for f in self._faults}
        for fault in evaluate(ctx):
            if fault.key in latched:
                continue
            latched.add(fault.key)
            self._latch(fault)

    def _latch(self, fault: Fault) -> None:
        first = not self._faults
        self._faults.append(fault)
        self._pending_faults.append(fault)
        logger.error(
            'FAULT %s%s', fault, ': quick stop of both drives; recover clears it' if first else ''
        )
        if self.phase in (MasterPhase.ENABLED, MasterPhase.STOPPING):
            # Motion is over: the motion rules would only report the quick stop itself.
            if self.phase is MasterPhase.ENABLED:
                self._enter_enabling()
            else:
                self.phase = MasterPhase.DISABLING
            self._armed = CYCLE_RULES
        self._changed.notify_all()

    def _report_faults(self) -> None:
        with self._lock:
            pending, self._pending_faults = self._pending_faults, []
        if self.on_fault is not None:
            for fault in pending:
                self.on_fault(fault)

    # ------------------------------------------------------------------ requests
    def set_setpoint(self, setpoint: Setpoint) -> None:
        """Take a new setpoint (see :func:`parse_setpoint`); the cycle limits it."""
        with self._lock:
            self._setpoint = setpoint

    def request_enable(self) -> None:
        """Ask for operation enabled (non-blocking; see :meth:`enable`)."""
        with self._lock:
            if not self._cycling:
                raise MasterError('enable needs the cycle running (start_cycle)')
            if self.phase in (
                MasterPhase.CONFIGURED,
                MasterPhase.DISABLING,
                MasterPhase.STOPPING,
                MasterPhase.ENABLING,
            ):
                self._enter_enabling()

    def _enter_enabling(self) -> None:
        self.phase = MasterPhase.ENABLING
        for drive in self._drives:
            drive.enable_sync = None

    def enable(self, timeout: float | None = None) -> None:
        """Bring both drives to operation enabled (blocking; needs cycle and tick running)."""
        self.request_enable()
        self._wait_phase(MasterPhase.ENABLED, timeout, 'enable the drives')

    def request_stop(self) -> None:
        """Brake to rest within the limits, then disable (non-blocking; see :meth:`disable`)."""
        with self._lock:
            if self.phase is MasterPhase.ENABLED:
                self.phase = MasterPhase.STOPPING
            elif self.phase is MasterPhase.ENABLING:
                self.phase = MasterPhase.DISABLING

    def disable(self, timeout: float | None = None) -> None:
        """Stop the motion and bring both drives to switch on disabled (blocking)."""
        self.request_stop()
        self._wait_phase(MasterPhase.CONFIGURED, timeout, 'disable the drives')

    def _wait_phase(self, phase: MasterPhase, timeout: float | None, what: str) -> None:
        timeout = self.config.startup_timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        with self._changed:
            while self.phase is not phase:
                if self._faults and phase is MasterPhase.ENABLED:
                    raise MasterError(f'cannot {what}: {self._faults[0]}')
                left = deadline - time.monotonic()
                if left <= 0.0:
                    states = ', '.join(
                        f'{d.config.name}: {self._state_text(d)}' for d in self._drives
                    )
                    raise MasterError(f'cannot {what} within {timeout} s ({states})')
                self._changed.wait(min(left, 0.05))

    @staticmethod
    def _state_text(drive: _Drive) -> str:
        state = drive.obs.cia402_state
        return 'no statusword' if state is None else state.value

    def halt(self) -> None:
        """Quick-stop both drives now and latch HALT_REQUESTED until :meth:`recover`."""
        with self._lock:
            if not any(f.cause is FaultCause.HALT_REQUESTED for f in self._faults):
                self._latch(Fault(FaultCause.HALT_REQUESTED, None, 'driver/halt', self.clock()))
        self._report_faults()

    def clear_faults(self) -> list[Fault]:
        """Unlatch every fault (the rules latch again what still holds); return the old ones."""
        with self._lock:
            old, self._faults = self._faults, []
            self.bus_obs.down = ''
            self.bus_obs.error_passive = False
            for drive in self._drives:
                drive.obs.active_emcy = None
                drive.obs.syncs_since_tpdo = 0
                drive.obs.following_error_counts = 0
            if self.bus_obs.last_sync_seen is not None:
                self.bus_obs.last_sync_seen = self.clock()
            self._changed.notify_all()
        return old

    def recover(self, timeout: float | None = None) -> None:
        """Clear the latched faults, reset the drives' faults and re-enable (blocking).

        Re-runs the start-up first if a drive left NMT operational (a reset drive, a lost
        heartbeat). Re-enables only if the cycle ran (an active driver). Raises
        :class:`MasterError` if a cause still holds.
        """
        with self._lock:
            needs_start_up = any(
                d.obs.nmt_state is not NmtState.OPERATIONAL
                or any(
                    f.cause is FaultCause.HEARTBEAT_LOST and f.drive == d.config.name
                    for f in self._faults
                )
                for d in self._drives
            )
            was_cycling = self._cycling
        self.stop_cycle()
        old = self.clear_faults()
        logger.info('recover: clearing %s', '; '.join(str(f) for f in old) or 'no faults')
        if needs_start_up:
            self.start_up()
        with self._lock:
            if self.phase is MasterPhase.ENABLED:
                self._enter_enabling()
        if was_cycling:
            self.start_cycle()
        self.tick()
        with self._lock:
            if self._faults:
                raise MasterError(f'recover: still {self._faults[0]}')
        if was_cycling:
            self.enable(timeout)

    # ------------------------------------------------------------------ status
    @property
    def faults(self) -> tuple[Fault, ...]:
        """The latched faults, oldest first (empty: none)."""
        with self._lock:
            return tuple(self._faults)

    def status(self) -> MasterStatus:
        """Return a consistent snapshot for diagnostics."""
        with self._lock:
            if self.bus_obs.down:
                bus_state = f'down: {self.bus_obs.down}'
            elif self.bus_obs.error_passive:
                bus_state = 'error passive'
            else:
                bus_state = 'active'
            drives = tuple(
                DriveStatus(
                    name=d.config.name,
                    node_id=d.config.node_id,
                    nmt_state=d.obs.nmt_state,
                    cia402_state=d.obs.cia402_state,
                    statusword=d.obs.statusword,
                    position=(
                        None
                        if d.obs.position_counts is None
                        else d.config.scaling.to_rad(d.obs.position_counts)
                    ),
                    target=d.config.scaling.to_rad(d.last_target_counts),
                    following_error_counts=d.obs.following_error_counts,
                    following_error=(
                        d.obs.following_error_counts * d.config.scaling.resolution_rad
                    ),
                    faults=tuple(f for f in self._faults if f.drive == d.config.name),
                    last_emcy=(
                        ''
                        if d.obs.active_emcy is None
                        else f'0x{d.obs.active_emcy.error_code:04X} '
                        f'{d.obs.active_emcy.description}'
                    ),
                    tpdo_count=d.obs.tpdo_count,
                    malformed=d.obs.malformed,
                )
                for d in self._drives
            )
            return MasterStatus(
                self.phase,
                self._cycling,
                bus_state,
                drives,
                tuple(self._faults),
                self._setpoint_fresh,
                self._cycles,
                self._syncs,
                self.bus_obs.late_syncs,
            )

    def close(self) -> None:
        """Stop cycling and receiving; the caller shuts the bus down (it owns it)."""
        self.stop_cycle()
        with self._lock:
            receiver, self._receiver = self._receiver, None
            self.phase = MasterPhase.CLOSED
            self._armed = frozenset()
        if receiver is not None:
            receiver.stop(timeout=1.0)


def _since(unlogged: int) -> str:
    """Return the tail of a throttled log line: how many like it went unlogged before it."""
    return f' ({unlogged} more since the last line)' if unlogged else ''


def _booted(drive: _Drive) -> bool:
    return drive.obs.boot_ups > 0


def _operational(drive: _Drive) -> bool:
    return drive.obs.nmt_state is NmtState.OPERATIONAL


#: A cycle that starts more than this fraction of a period late moves the next one to a
#: full period after it (CycleRunner).
LATE_FRACTION = 0.25


class CycleRunner(RealtimeLoop):
    """The cycle's own thread: calls :meth:`DriveMaster.cycle` and :meth:`~DriveMaster.tick`.

    The driver node runs its cycle here, not on an executor timer: nothing on the cycle
    path waits for rclpy, DDS or another callback. The thread asks for SCHED_FIFO
    ``priority`` (default: the master's ``realtime_priority``; see
    :mod:`~spheroplat_ros.core.realtime`). Sleeps to absolute deadlines (``period`` s
    apart), so small lateness does not accumulate; a cycle whose SYNC went out more
    than :data:`LATE_FRACTION` of a period late restarts the deadlines a full period
    after that SYNC (counted in :attr:`late_cycles` when it missed a whole period), so
    that no two SYNCs are ever less than ``1 - LATE_FRACTION`` periods apart.
    """

    def __init__(
        self, master: DriveMaster, period: float | None = None, priority: int | None = None
    ) -> None:
        super().__init__(
            'drive-cycle', master.config.realtime_priority if priority is None else priority
        )
        self.master = master
        self.period = master.config.tick_period if period is None else period
        self.late_cycles = 0  #: cycles that started a period or more late

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            started = time.monotonic()
            self.master.cycle()
            # The SYNC's own time when this cycle sent one (not the end of the cycle's
            # work): a cycle's RPDOs and bookkeeping after its SYNC taking a millisecond
            # moved the deadlines on as if the SYNC had been late, and beside a busy loop
            # the SYNC period averaged 4.15 ms instead of 4 (1423 of 14888 periods rebased).
            sync = self.master.last_sync_monotonic_s
            sent = sync if sync is not None and sync >= started else time.monotonic()
            self.master.tick()
            deadline += self.period
            # Late: the next cycle a full period after this one, never a catch-up burst.
            # Two SYNCs a fraction of a period apart hand the drives' interpolation two
            # targets in one step, and a drive answering the first after the second looks
            # like a missing TPDO1 (seen beside a busy loop).
            if deadline - sent < (1.0 - LATE_FRACTION) * self.period:
                if deadline - sent < 0.0:
                    self.late_cycles += 1
                deadline = sent + self.period
            delay = deadline - time.monotonic()
            if delay > 0.0:
                self._stop.wait(delay)
