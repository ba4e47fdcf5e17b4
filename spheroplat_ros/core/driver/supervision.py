"""Supervision of the two drives and the bus: each cause of a quick stop is one named rule.

The driver keeps, for every drive, what the drive last said on the bus
(:class:`DriveObservation`) and, for the bus, whether it is up and error-active
(:class:`BusObservation`). Every cycle it asks :func:`evaluate` which rules fire; a rule
is a plain function of one :class:`SupervisionContext` that yields :class:`Fault` records,
so each cause can be tested on its own:

==============================  ============================================================
cause                           rule fires when
==============================  ============================================================
``HEARTBEAT_LOST``              no heartbeat from a drive for 3 x its period (0x1017)
``NMT_STATE``                   a drive's heartbeat shows a state other than operational
                                (a reset, a boot-up, an NMT stop)
``EMCY``                        a drive sent an emergency message (not an error reset)
``BUS_DOWN``                    a send or receive failed (interface down), or bus-off
``BUS_ERROR_PASSIVE``           the controller reports error passive (error frame or state)
``TPDO_MISSING``                ``can.tpdo_missing_cycles`` SYNCs without a drive's TPDO1
``SYNC_MISSING``                the kernel's SYNC (``driver.use_bcm_sync``) not seen in time
                                (within a cycle of its sending) for ``tpdo_missing_cycles``
                                periods (at least 0.2 s)
``FOLLOWING_ERROR``             |position actual - demand| beyond ``following_error_window``
                                (counts), or the drive's own statusword bit 13
``DRIVE_FAULT``                 a statusword shows fault or fault reaction active
``DRIVE_DISABLED``              a drive left operation enabled on its own
``POSITION_OUT_OF_RANGE``       a drive's position actual is outside its joint's range by
                                more than its following-error window
==============================  ============================================================

A rule only looks when it is *armed* (:class:`SupervisionContext.armed`): the master arms
the communication rules once the drives are configured, the cyclic ones while the cycle
runs and the motion ones while the drives are enabled. ``HALT_REQUESTED`` is the cause a
``driver/halt`` request records; it is no rule.

>>> drive = DriveObservation('yaw', 1, last_heartbeat=0.0)
>>> ctx = SupervisionContext(now=0.5, drives=(drive,), bus=BusObservation(),
...                          heartbeat_timeout=0.3, armed=frozenset({FaultCause.HEARTBEAT_LOST}))
>>> [str(f) for f in evaluate(ctx)]
['yaw (node 1): heartbeat lost: none for 0.500 s (timeout 0.300 s)']
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import Enum

from spheroplat_ros.core.can.canopen_ids import NmtState
from spheroplat_ros.core.can.cia402 import Cia402Error, Cia402State, Statusword, decode_state
from spheroplat_ros.core.can.pdo import Emcy
from spheroplat_ros.core.motion.joint_scaling import I32_MAX
from spheroplat_ros.core.parameters import ParameterSpec

logger = logging.getLogger(__name__)

#: The SYNC supervision never times out faster than this (s). It measures when the
#: receive thread last *processed* a SYNC, which lags by Python's wake-up latency (tens of
#: ms under load, more in an emulated VM); without SYNC the drives hold their last target
#: and send no TPDO1, so a late report costs no motion.
MIN_SYNC_TIMEOUT = 0.2

#: ``drives.<joint>.following_error_window``: the driver writes it to 0x6065 and
#: supervises it (read-only).
FOLLOWING_ERROR_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'drives.{joint}.following_error_window',
        int,
        'counts',
        'following-error window of the {joint} drive (0x6065): beyond it the driver quick-stops',
        0,
        I32_MAX,
        read_only=True,
    ),
)

#: SocketCAN error frames (linux/can/error.h): class bits in the identifier, details in data.
CAN_ERR_CRTL = 0x00000004  #: controller problems, details in data[1]
CAN_ERR_BUSOFF = 0x00000040  #: bus off
CAN_ERR_RESTARTED = 0x00000100  #: controller restarted (after bus off)
CAN_ERR_CRTL_RX_PASSIVE = 0x10  #: data[1]: reached error passive status RX
CAN_ERR_CRTL_TX_PASSIVE = 0x20  #: data[1]: reached error passive status TX
CAN_ERR_CRTL_ACTIVE = 0x40  #: data[1]: recovered to error active state


class FaultCause(Enum):
    """Why the driver quick-stopped: one member per supervision rule, plus a halt request."""

    HEARTBEAT_LOST = 'heartbeat lost'
    NMT_STATE = 'drive left NMT operational'
    EMCY = 'emergency message'
    BUS_DOWN = 'bus down'
    BUS_ERROR_PASSIVE = 'bus error passive'
    TPDO_MISSING = 'TPDO1 missing'
    SYNC_MISSING = 'SYNC missing'
    FOLLOWING_ERROR = 'following error'
    DRIVE_FAULT = 'drive fault'
    DRIVE_DISABLED = 'drive left operation enabled'
    POSITION_OUT_OF_RANGE = 'position out of range'
    HALT_REQUESTED = 'halt requested'


@dataclass(frozen=True)
class Fault:
    """One latched cause: which drive (None: the bus or the driver), why, and when (s)."""

    cause: FaultCause
    drive: str | None
    detail: str
    time: float
    node_id: int | None = None

    @property
    def key(self) -> tuple[FaultCause, str | None]:
        """Identity of a fault for latching: one record per cause and drive."""
        return self.cause, self.drive

    def __str__(self) -> str:
        where = 'bus' if self.drive is None else self.drive
        if self.node_id is not None:
            where = f'{where} (node {self.node_id})'
        return f'{where}: {self.cause.value}: {self.detail}'


@dataclass
class DriveObservation:
    """What one drive last said on the bus (times in s of the master's clock)."""

    name: str
    node_id: int
    nmt_state: NmtState | None = None
    last_heartbeat: float | None = None  #: s, last heartbeat or boot-up received
    boot_ups: int = 0  #: boot-up messages received since the last start-up
    statusword: int | None = None
    position_counts: int | None = None
    last_tpdo: float | None = None  #: s
    tpdo_count: int = 0
    syncs_since_tpdo: int = 0  #: SYNCs sent (or seen) since the last TPDO1
    following_error_counts: int = 0  #: last position actual - demand (counts)
    following_error_window_counts: int = 0  #: 0x6065 (counts); 0 = not supervised
    position_range_counts: tuple[int, int] | None = None  #: joint range (counts), or None
    active_emcy: Emcy | None = None  #: last EMCY that was not an error reset, until recover
    emcy_count: int = 0
    malformed: int = 0  #: frames on this drive's identifiers that did not decode

    @property
    def cia402_state(self) -> Cia402State | None:
        """Power state from the last statusword (None before one, or for none matching)."""
        if self.statusword is None:
            return None
        try:
            return decode_state(self.statusword)
        except Cia402Error:
            return None


@dataclass
class BusObservation:
    """The bus as the master sees it."""

    down: str = ''  #: why the bus is down ('' while it is up)
    error_passive: bool = False
    last_sync_seen: float | None = None  #: s, kernel SYNC seen in time (BCM mode)
    late_syncs: int = 0  #: kernel SYNCs seen a cycle or more after they were sent
    error_frames: int = 0


@dataclass(frozen=True)
class SupervisionContext:
    """Everything the rules look at, at one instant ``now`` (s)."""

    now: float
    drives: tuple[DriveObservation, ...]
    bus: BusObservation
    armed: frozenset[FaultCause] = field(default_factory=frozenset)
    heartbeat_timeout: float = 0.3  #: s, 3 x the drives' heartbeat period
    tpdo_missing_cycles: int = 3
    sync_timeout: float = 0.012  #: s, only with the kernel's SYNC


Rule = Callable[[SupervisionContext], Iterator[Fault]]


def _fault(
    ctx: SupervisionContext, cause: FaultCause, drive: DriveObservation | None, detail: str
) -> Fault:
    if drive is None:
        return Fault(cause, None, detail, ctx.now)
    return Fault(cause, drive.name, detail, ctx.now, drive.node_id)


def heartbeat_lost(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when a drive's heartbeat is not received in time (3 x its 0x1017 period)."""
    for drive in ctx.drives:
        if drive.last_heartbeat is None:
            continue  # the master arms this rule with last_heartbeat set at start-up
        silent = ctx.now - drive.last_heartbeat
        if silent > ctx.heartbeat_timeout:
            yield _fault(
                ctx,
                FaultCause.HEARTBEAT_LOST,
                drive,
                f'none for {silent:.3f} s (timeout {ctx.heartbeat_timeout:.3f} s)',
            )


def nmt_state(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when a heartbeat shows boot-up, stopped or pre-operational after NMT start."""
    for drive in ctx.drives:
        if drive.nmt_state is not None and drive.nmt_state is not NmtState.OPERATIONAL:
            yield _fault(
                ctx, FaultCause.NMT_STATE, drive, f'heartbeat shows {drive.nmt_state.name.lower()}'
            )


def emcy(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when a drive sent an EMCY whose code is not 'error reset or no error'."""
    for drive in ctx.drives:
        if drive.active_emcy is not None:
            e = drive.active_emcy
            yield _fault(
                ctx,
                FaultCause.EMCY,
                drive,
                f'0x{e.error_code:04X} {e.description}, error register 0x{e.error_register:02X}',
            )


def bus_down(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when the bus failed a send or receive (interface down), or went bus-off."""
    if ctx.bus.down:
        yield _fault(ctx, FaultCause.BUS_DOWN, None, ctx.bus.down)


def bus_error_passive(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when the CAN controller is error passive: frames may go unacknowledged."""
    if ctx.bus.error_passive:
        yield _fault(
            ctx,
            FaultCause.BUS_ERROR_PASSIVE,
            None,
            'controller reports error passive (error frames or bus state)',
        )


def tpdo_missing(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire after ``tpdo_missing_cycles`` SYNCs in a row without a drive's TPDO1."""
    for drive in ctx.drives:
        if drive.syncs_since_tpdo >= ctx.tpdo_missing_cycles:
            yield _fault(
                ctx,
                FaultCause.TPDO_MISSING,
                drive,
                f'no TPDO1 for {drive.syncs_since_tpdo} SYNC cycles '
                f'(limit {ctx.tpdo_missing_cycles})',
            )


def sync_missing(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when the kernel's periodic SYNC (broadcast manager) is not seen in time."""
    last = ctx.bus.last_sync_seen
    if last is not None and ctx.now - last > ctx.sync_timeout:
        yield _fault(
            ctx,
            FaultCause.SYNC_MISSING,
            None,
            f'no SYNC seen in time for {ctx.now - last:.3f} s '
            f'(timeout {ctx.sync_timeout:.3f} s; {ctx.bus.late_syncs} seen late in all)',
        )


def following_error(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire on |position actual - demand| beyond the window, or the drive's bit 13."""
    for drive in ctx.drives:
        window = drive.following_error_window_counts
        if window > 0 and abs(drive.following_error_counts) > window:
            yield _fault(
                ctx,
                FaultCause.FOLLOWING_ERROR,
                drive,
                f'{drive.following_error_counts} counts (window {window})',
            )
        elif drive.statusword is not None and drive.statusword & Statusword.FOLLOWING_ERROR:
            yield _fault(
                ctx,
                FaultCause.FOLLOWING_ERROR,
                drive,
                f'statusword 0x{drive.statusword:04X} has bit 13 (following error)',
            )


def drive_fault(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when a statusword shows fault or fault reaction active."""
    for drive in ctx.drives:
        state = drive.cia402_state
        if state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
            yield _fault(
                ctx,
                FaultCause.DRIVE_FAULT,
                drive,
                f'statusword 0x{drive.statusword:04X} ({state.value})',
            )


def drive_disabled(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when a drive left operation enabled by itself (quick stop, switched off)."""
    for drive in ctx.drives:
        state = drive.cia402_state
        if drive.statusword is None or state is Cia402State.OPERATION_ENABLED:
            continue
        if state in (Cia402State.FAULT, Cia402State.FAULT_REACTION_ACTIVE):
            continue  # drive_fault's case
        shown = 'no CiA 402 state' if state is None else state.value
        yield _fault(
            ctx, FaultCause.DRIVE_DISABLED, drive, f'statusword 0x{drive.statusword:04X} ({shown})'
        )


def position_out_of_range(ctx: SupervisionContext) -> Iterator[Fault]:
    """Fire when position actual is outside the joint range by more than the window."""
    for drive in ctx.drives:
        if drive.position_range_counts is None or drive.position_counts is None:
            continue
        low, high = drive.position_range_counts
        margin = drive.following_error_window_counts
        if not low - margin <= drive.position_counts <= high + margin:
            yield _fault(
                ctx,
                FaultCause.POSITION_OUT_OF_RANGE,
                drive,
                f'{drive.position_counts} counts outside [{low}, {high}] (margin {margin})',
            )


#: Every rule, by the cause it reports, in the order they are evaluated.
RULES: dict[FaultCause, Rule] = {
    FaultCause.BUS_DOWN: bus_down,
    FaultCause.BUS_ERROR_PASSIVE: bus_error_passive,
    FaultCause.HEARTBEAT_LOST: heartbeat_lost,
    FaultCause.NMT_STATE: nmt_state,
    FaultCause.EMCY: emcy,
    FaultCause.SYNC_MISSING: sync_missing,
    FaultCause.TPDO_MISSING: tpdo_missing,
    FaultCause.DRIVE_FAULT: drive_fault,
    FaultCause.DRIVE_DISABLED: drive_disabled,
    FaultCause.FOLLOWING_ERROR: following_error,
    FaultCause.POSITION_OUT_OF_RANGE: position_out_of_range,
}

#: Rules armed once the drives are configured and NMT-started (no cycle yet).
COMMUNICATION_RULES = frozenset(
    {
        FaultCause.BUS_DOWN,
        FaultCause.BUS_ERROR_PASSIVE,
        FaultCause.HEARTBEAT_LOST,
        FaultCause.NMT_STATE,
        FaultCause.EMCY,
    }
)
#: Added while the SYNC/RPDO cycle runs.
CYCLE_RULES = COMMUNICATION_RULES | {FaultCause.TPDO_MISSING, FaultCause.SYNC_MISSING}
#: Added while both drives are enabled and moving.
MOTION_RULES = CYCLE_RULES | {
    FaultCause.DRIVE_FAULT,
    FaultCause.DRIVE_DISABLED,
    FaultCause.FOLLOWING_ERROR,
    FaultCause.POSITION_OUT_OF_RANGE,
}


def evaluate(ctx: SupervisionContext) -> list[Fault]:
    """Run the armed rules; return the faults they report (empty: all is well)."""
    return [fault for cause, rule in RULES.items() if cause in ctx.armed for fault in rule(ctx)]


def bus_error_from_frame(arbitration_id: int, data: bytes | bytearray) -> tuple[bool, bool]:
    """Decode a SocketCAN error frame: ``(bus_off, error_passive)``.

    >>> bus_error_from_frame(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0]))
    (False, True)
    >>> bus_error_from_frame(CAN_ERR_BUSOFF, bytes(8))
    (True, False)
    """
    bus_off = bool(arbitration_id & CAN_ERR_BUSOFF)
    passive = bool(
        arbitration_id & CAN_ERR_CRTL
        and len(data) > 1
        and data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)
    )
    return bus_off, passive
