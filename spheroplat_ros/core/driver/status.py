"""What the master reports: its phase, a status snapshot per drive, and its error.

:class:`MasterPhase` is where :class:`~.drive_master.DriveMaster` is in its life (the
latched faults are kept apart); :class:`MasterStatus` and :class:`DriveStatus` are the
consistent snapshot :meth:`~.drive_master.DriveMaster.status` returns for diagnostics;
:class:`MasterError` says which start-up, enabling or recovery step failed, and why.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from spheroplat_ros.core.can.canopen_ids import NmtState
from spheroplat_ros.core.can.cia402 import Cia402State
from spheroplat_ros.core.driver.supervision import Fault


class MasterError(RuntimeError):
    """Start-up, enabling or recovery did not succeed; the message says where and why."""


class MasterPhase(Enum):
    """Where the master is; faults are kept apart (:attr:`DriveMaster.faults`)."""

    IDLE = 'idle'  #: bus given, drives not (yet) configured
    STARTING = 'starting'  #: start-up running (NMT, boot-up, SDO)
    CONFIGURED = 'configured'  #: drives NMT operational, heartbeats supervised, disabled
    ENABLING = 'enabling'  #: power state machine on its way to operation enabled
    ENABLED = 'enabled'  #: both drives in operation enabled, following the setpoints
    STOPPING = 'stopping'  #: braking to rest before disabling (deactivate)
    DISABLING = 'disabling'  #: power state machine on its way to switch on disabled
    CLOSED = 'closed'  #: released


@dataclass(frozen=True)
class DriveStatus:
    """A drive as the diagnostics show it."""

    name: str
    node_id: int
    nmt_state: NmtState | None
    cia402_state: Cia402State | None
    statusword: int | None
    position: float | None  #: rad at the joint
    target: float  #: rad, the last target sent
    following_error_counts: int
    following_error: float  #: rad
    faults: tuple[Fault, ...]
    last_emcy: str  #: '' for none
    tpdo_count: int
    malformed: int


@dataclass(frozen=True)
class MasterStatus:
    """A consistent snapshot of the master for diagnostics and tests."""

    phase: MasterPhase
    cycling: bool
    bus_state: str  #: 'active', 'error passive', 'down: ...'
    drives: tuple[DriveStatus, ...]
    faults: tuple[Fault, ...]
    setpoint_fresh: bool  #: False: the watchdog holds the joints at neutral
    cycles: int  #: cycles run (RPDOs sent)
    syncs: int  #: SYNCs sent, or seen (the kernel's)
    late_syncs: int = 0  #: the kernel's SYNCs seen a cycle or more late: no RPDO sent
