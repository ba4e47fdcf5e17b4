"""What the platform really does, from the drives' CAN traffic alone.

:class:`PlatformStateTracker` is fed every raw frame seen on the bus (identifier, data,
timestamp in s) and keeps, for each drive (``yaw`` and ``crank``, found by their CANopen
node ids), the last statusword and CiA 402 power state, the position actual value (counts
and rad, through the same :class:`~spheroplat_ros.core.motion.joint_scaling.JointScaling` as the
driver), the NMT state from its heartbeat and its last EMCY. It needs no driver on the
bus, so a replayed log works as well as the live platform.

Which frames it uses (CiA 301 predefined connection set, :mod:`.canopen_ids`):

* TPDO1 (0x180 + id) of a drive: statusword and position (:func:`.pdo.decode_tpdo1`);
* SYNC (0x080): closes a drive cycle (below);
* heartbeat (0x700 + id) and EMCY (0x080 + id) of a drive: reported, never used for the
  joints;
* everything else (other node ids, SDO, NMT, TIME, other PDOs, 29-bit and vendor
  identifiers, remote requests such as node guarding, error frames) is counted by kind
  and otherwise ignored.

A frame on a drive's identifier whose payload does not decode (wrong length, a heartbeat
state that does not exist) is **counted and reported, never trusted**: the drive keeps
its previous sample. On a shared bus another device may use node id 1 or 2; its TPDO1
(8 bytes on the I/O modules of the CiA 301 traces) then shows up as malformed frames of
the drive, which is the signal that the ids clash.

Velocity (rad/s) is estimated per drive from the successive TPDO1 positions and their
timestamps: the least-squares slope of position over time on the last
``velocity_samples`` samples (2 gives the plain backward difference). On samples equally
spaced in time the slope of a least-squares line through a quadratic equals the true
derivative at the window's mean time, so the estimate lags by (n - 1)/2 sample periods
and averages the encoder's quantisation noise by about n^1.5. It is robust to the
degenerate cases: one sample gives 0 rad/s (and ``velocity_valid`` False), a frame with
the same timestamp as the previous replaces it (no division by zero), a timestamp that
goes back (a log restarted) or a gap longer than ``max_sample_gap`` (s) restarts the
window at the new sample.

Drive cycles: the drives answer each SYNC with one TPDO1 each, so the samples of one
cycle belong together. The tracker closes a cycle, and queues its :class:`CycleSample`
(both drives' positions and velocities as they stood), when every drive has sent a fresh
TPDO1 since the last close. A cycle in which a drive sent none is closed, marked
incomplete, by the next SYNC, or by the next TPDO1 of a drive that already sent one in
this cycle (drives that send without SYNC, one of them silent). :meth:`take_cycles`
hands the queued cycles over in order: a reader that takes them sees every cycle of the
bus exactly once, whatever its own timing, so a replayed log gives back exactly the
samples that were recorded.

The platform's state (:class:`PlatformState`) follows from the kinematics core: the
four joint states ``yaw``, ``crank``, ``coupler``, ``output_crank`` (positions and
velocities), the head centre and the chair's orientation in base_link, and the head's
deviation from its neutral point against ``limits.head_radius``.

>>> from spheroplat_ros.core.config import load_parameters
>>> from spheroplat_ros.core.can.pdo import encode_tpdo1
>>> tracker = PlatformStateTracker.from_parameters(load_parameters())
>>> tracker.feed(0x181, encode_tpdo1(0x0627, 0), 0.0)
<FrameKind.TPDO1: 'tpdo1'>
>>> tracker.feed(0x182, encode_tpdo1(0x0627, 0), 0.0)
<FrameKind.TPDO1: 'tpdo1'>
>>> [cycle.complete for cycle in tracker.take_cycles()]
[True]
>>> state = tracker.platform_state()
>>> [round(p, 9) for p in state.positions], state.head_within_radius
([0.0, 0.0, 0.0, 0.0], True)
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from spheroplat_ros.core.can.canopen_ids import CobFunction, NmtState, check_node_id, split_cob_id
from spheroplat_ros.core.can.cia402 import Cia402Error, Cia402State, decode_state
from spheroplat_ros.core.can.pdo import (
    Emcy,
    FrameError,
    decode_emcy,
    decode_heartbeat,
    decode_tpdo1,
)
from spheroplat_ros.core.motion.joint_scaling import JointScaling
from spheroplat_ros.core.motion.kinematics import (
    ACTIVE_JOINTS,
    JOINT_NAMES,
    LinkageGeometry,
    PlatformKinematics,
)
from spheroplat_ros.core.parameters import ParameterSpec

logger = logging.getLogger(__name__)

#: ``state.*``: the state node's own parameters, and the tracker's (velocity window,
#: backlog). Only the head trail may change at run time.
STATE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'state.marker_rate',
        float,
        'Hz',
        'rate of platform/markers (joint states and head pose: every cycle)',
        0.1,
        1000.0,
        read_only=True,
    ),
    ParameterSpec(
        'state.cycle_backlog',
        int,
        'cycles',
        'drive cycles queued for publishing at most; more are dropped and counted',
        1,
        1000000,
        read_only=True,
    ),
    ParameterSpec(
        'state.cycles_per_publish',
        int,
        '',
        'publish every Nth drive cycle (1: every cycle)',
        1,
        1000,
        read_only=True,
    ),
    ParameterSpec(
        'state.diagnostic_period',
        float,
        's',
        'period of /diagnostics (drive states, refused frames, head sphere)',
        0.05,
        60.0,
        read_only=True,
    ),
    ParameterSpec(
        'state.trail_length', int, 'points', 'points of the head trail marker (0: none)', 0, 100000
    ),
    ParameterSpec(
        'state.velocity_samples',
        int,
        'samples',
        'TPDO1 samples of the least-squares velocity (2: backward difference)',
        2,
        100,
        read_only=True,
    ),
    ParameterSpec(
        'state.max_sample_gap',
        float,
        's',
        'a longer gap between TPDO1s restarts the velocity window',
        1e-4,
        60.0,
        read_only=True,
    ),
    ParameterSpec(
        'state.frame_id',
        str,
        '',
        'frame of platform/head_pose and platform/markers',
        read_only=True,
    ),
)


class FrameKind(Enum):
    """What a frame was to the tracker."""

    TPDO1 = 'tpdo1'  #: a drive's statusword and position, used
    SYNC = 'sync'  #: the SYNC that starts a drive cycle, closes the previous one
    HEARTBEAT = 'heartbeat'  #: a drive's NMT state, reported
    EMCY = 'emcy'  #: a drive's emergency message, reported
    MALFORMED = 'malformed'  #: a drive's identifier with a payload that does not decode
    IGNORED = 'ignored'  #: traffic that is not about the drives


class VelocityEstimator:
    """Least-squares slope (rad/s) of the last ``samples`` positions (rad) over time (s).

    >>> est = VelocityEstimator(samples=3, max_gap=0.5)
    >>> est.velocity
    0.0
    >>> for t in (0.0, 0.1, 0.2, 0.3):
    ...     est.add(t, 2.0 * t)
    >>> round(est.velocity, 12), est.valid
    (2.0, True)
    """

    def __init__(self, samples: int, max_gap: float) -> None:
        if samples < 2:
            raise ValueError(f'velocity needs at least 2 samples, got {samples}')
        if not (math.isfinite(max_gap) and max_gap > 0.0):
            raise ValueError(f'max_gap must be a positive time in s, got {max_gap}')
        self.max_gap = max_gap
        self._window: deque[tuple[float, float]] = deque(maxlen=samples)
        self.restarts = 0  #: windows restarted by a gap or a timestamp going back

    def add(self, timestamp: float, position: float) -> None:
        """Add a sample: time (s) and position (rad)."""
        if self._window:
            last_time = self._window[-1][0]
            if timestamp == last_time:
                self._window[-1] = (timestamp, position)
                return
            if timestamp < last_time or timestamp - last_time > self.max_gap:
                self._window.clear()
                self.restarts += 1
        self._window.append((timestamp, position))

    @property
    def valid(self) -> bool:
        """True once two samples of the current window give a slope."""
        return len(self._window) >= 2

    @property
    def velocity(self) -> float:
        """The slope in rad/s; 0.0 until :attr:`valid`."""
        if len(self._window) < 2:
            return 0.0
        times = np.array([t for t, _ in self._window])
        positions = np.array([p for _, p in self._window])
        dt = times - times.mean()
        # Times are strictly increasing in the window, so sum(dt²) > 0.
        return float(np.dot(dt, positions - positions.mean()) / np.dot(dt, dt))


@dataclass
class DriveState:
    """The last things a drive said on the bus; ``None`` until it said them."""

    joint: str
    node_id: int
    timestamp: float | None = None  #: s, of the last good TPDO1
    statusword: int | None = None
    power_state: Cia402State | None = None  #: None also for a statusword of no state
    position_counts: int | None = None
    position: float | None = None  #: rad, joint angle
    nmt_state: NmtState | None = None
    last_emcy: Emcy | None = None
    tpdo_count: int = 0
    malformed: int = 0  #: frames on this drive's ids that did not decode
    last_malformed: str = ''  #: why the last one was refused, for the report
    unknown_statusword: int = 0  #: TPDO1s whose statusword shows no CiA 402 state


@dataclass
class FrameCounters:
    """How many frames of each kind the tracker saw."""

    frames: int = 0
    used: Counter[FrameKind] = field(default_factory=Counter)
    ignored: Counter[str] = field(default_factory=Counter)  #: by CobFunction value

    @property
    def malformed(self) -> int:
        """Frames on a drive's identifier that were refused."""
        return self.used[FrameKind.MALFORMED]


@dataclass(frozen=True)
class CycleSample:
    """Both drives' samples as they stood when a drive cycle closed."""

    positions: tuple[float, ...]  #: rad, in the order of :data:`ACTIVE_JOINTS`
    velocities: tuple[float, ...]  #: rad/s, same order
    velocity_valid: bool  #: both drives have two samples in their velocity windows
    timestamp: float  #: s, the newest TPDO1 of the cycle (bus time)
    complete: bool  #: every drive sent a TPDO1 in this cycle


@dataclass(frozen=True)
class PlatformState:
    """The platform at the last samples of both drives (base_link, m, rad, rad/s)."""

    timestamp: float  #: s, the newer of the two drives' last TPDO1
    positions: tuple[float, ...]  #: rad, in the order of :data:`JOINT_NAMES`
    velocities: tuple[float, ...]  #: rad/s, same order
    velocity_valid: bool  #: both drives have two samples in their velocity windows
    tilt: float  #: rad, chair pitch θ (positive leans the head forward)
    head_position: tuple[float, float, float]  #: m, head centre H in base_link
    chair_orientation: tuple[float, float, float, float]  #: (x, y, z, w), Rz(ψ)·Ry(θ)
    head_deviation: float  #: m, |H - H_neutral|
    head_radius: float  #: m, limits.head_radius
    joint_names: tuple[str, ...] = JOINT_NAMES

    @property
    def head_within_radius(self) -> bool:
        """True while the head centre is inside the r-sphere around its neutral point."""
        return self.head_deviation <= self.head_radius

    def joint(self, name: str) -> tuple[float, float]:
        """(position rad, velocity rad/s) of a joint by name."""
        index = self.joint_names.index(name)
        return self.positions[index], self.velocities[index]


def passive_joint_rates(
    kinematics: PlatformKinematics, crank: float, crank_rate: float
) -> tuple[float, float]:
    """Rates (rad/s) of the passive joints ``coupler`` and ``output_crank``.

    From the velocity loop: φ2' = -dθ/dcrank·ċ (θ = -φ2), the coupler joint turns at
    φ2' - φ1', and C = D + l3·e(φ3) moves as B + l2·e(φ2) does, so
    φ3' = (l1·φ1'·cos(φ1 - φ3) + l2·φ2'·cos(φ2 - φ3)) / l3.
    """
    g = kinematics.geometry
    pose = kinematics.forward(crank)
    gain, _ = kinematics.tilt_derivatives(crank)
    phi1_rate = crank_rate
    phi2_rate = -float(gain) * crank_rate
    phi1, phi2, phi3 = float(pose.phi1), float(pose.phi2), float(pose.phi3)
    phi3_rate = (
        g.input_crank * phi1_rate * math.cos(phi1 - phi3)
        + g.coupler * phi2_rate * math.cos(phi2 - phi3)
    ) / g.output_crank
    return phi2_rate - phi1_rate, phi3_rate


class PlatformStateTracker:
    """Drive states from raw CAN frames, and the platform's state from them.

    ``scalings`` and ``node_ids`` are keyed by the active joints (``yaw``, ``crank``).
    ``head_radius`` (m) is limits.head_radius; ``velocity_samples`` and ``max_sample_gap``
    (s) are state.*'s, and ``cycle_backlog`` (state.cycle_backlog) the closed cycles kept
    until :meth:`take_cycles`. Not thread-safe: the node feeds it from one thread and
    reads it under a lock.
    """

    def __init__(
        self,
        kinematics: PlatformKinematics,
        scalings: Mapping[str, JointScaling],
        node_ids: Mapping[str, int],
        head_radius: float,
        velocity_samples: int,
        max_sample_gap: float,
        cycle_backlog: int,
    ) -> None:
        if cycle_backlog < 1:
            raise ValueError(f'cycle_backlog must be at least 1, got {cycle_backlog}')
        if set(scalings) != set(ACTIVE_JOINTS) or set(node_ids) != set(ACTIVE_JOINTS):
            raise ValueError(f'need a scaling and a node id for each of {ACTIVE_JOINTS}')
        ids = [check_node_id(int(node_ids[j])) for j in ACTIVE_JOINTS]
        if len(set(ids)) != len(ids):
            raise ValueError(f'the drives need distinct node ids, got {dict(node_ids)}')
        if not (math.isfinite(head_radius) and head_radius > 0.0):
            raise ValueError(f'head_radius must be a positive length in m, got {head_radius}')
        self.kinematics = kinematics
        self.head_radius = float(head_radius)
        self.scalings = dict(scalings)
        self.drives = {j: DriveState(j, int(node_ids[j])) for j in ACTIVE_JOINTS}
        self._by_node = {d.node_id: d for d in self.drives.values()}
        self._velocity = {
            j: VelocityEstimator(velocity_samples, max_sample_gap) for j in ACTIVE_JOINTS
        }
        self.counters = FrameCounters()
        self._fresh: set[str] = set()  # drives that sent a TPDO1 in the open cycle
        self._cycles: deque[CycleSample] = deque(maxlen=cycle_backlog)
        self.cycles_closed = 0  #: cycles closed with both drives ready
        self.cycles_incomplete = 0  #: of those, cycles in which a drive sent no TPDO1
        self.cycles_dropped = 0  #: closed cycles pushed out of a full backlog, never taken

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> PlatformStateTracker:
        """Build from flat parameters (platform.yaml): geometry, limits, drives, state."""
        return cls(
            PlatformKinematics(LinkageGeometry.from_parameters(params)),
            {j: JointScaling.from_parameters(params, j) for j in ACTIVE_JOINTS},
            {j: int(params[f'drives.{j}.node_id']) for j in ACTIVE_JOINTS},
            float(params['limits.head_radius']),
            int(params['state.velocity_samples']),
            float(params['state.max_sample_gap']),
            int(params['state.cycle_backlog']),
        )

    # ------------------------------------------------------------------ frames
    def feed(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        timestamp: float,
        *,
        is_extended_id: bool = False,
        is_remote_frame: bool = False,
        is_error_frame: bool = False,
    ) -> FrameKind:
        """Take one frame (identifier, payload, timestamp in s); say what it was."""
        self.counters.frames += 1
        if is_error_frame or is_remote_frame:
            # A remote request (node guarding, a PDO request) carries no data of the
            # drive; an error frame carries none at all.
            return self._ignore('error_frame' if is_error_frame else 'remote_request')
        function, node_id = split_cob_id(arbitration_id, is_extended_id)
        if function is CobFunction.SYNC:
            if self._fresh:
                self._close_cycle()
            self.counters.used[FrameKind.SYNC] += 1
            return FrameKind.SYNC
        drive = self._by_node.get(node_id)
        handler = _HANDLERS.get(function)
        if drive is None or handler is None:
            return self._ignore(function.value)
        kind = handler(self, drive, bytes(data), float(timestamp))
        self.counters.used[kind] += 1
        return kind

    def feed_message(self, message: Any) -> FrameKind:
        """Take a ``can.Message`` (or anything with its attributes)."""
        return self.feed(
            message.arbitration_id,
            message.data,
            message.timestamp,
            is_extended_id=message.is_extended_id,
            is_remote_frame=message.is_remote_frame,
            is_error_frame=message.is_error_frame,
        )

    def _ignore(self, what: str) -> FrameKind:
        self.counters.ignored[what] += 1
        return FrameKind.IGNORED

    def _refuse(self, drive: DriveState, what: str, error: ValueError) -> FrameKind:
        drive.malformed += 1
        drive.last_malformed = f'{what}: {error}'
        logger.debug(
            'drive %s (node %d): refused %s', drive.joint, drive.node_id, drive.last_malformed
        )
        return FrameKind.MALFORMED

    def _on_tpdo1(self, drive: DriveState, data: bytes, timestamp: float) -> FrameKind:
        try:
            tpdo = decode_tpdo1(data)
        except FrameError as error:
            return self._refuse(drive, 'TPDO1', error)
        if not math.isfinite(timestamp):
            return self._refuse(drive, 'TPDO1', ValueError(f'timestamp {timestamp!r}'))
        try:
            drive.power_state = decode_state(tpdo.statusword)
        except Cia402Error:
            drive.power_state = None
            drive.unknown_statusword += 1
        position = float(self.scalings[drive.joint].to_rad(tpdo.position_counts))
        if drive.joint in self._fresh:
            self._close_cycle()  # its second TPDO1 with no SYNC between: a new cycle
        drive.timestamp = timestamp
        drive.statusword = tpdo.statusword
        drive.position_counts = tpdo.position_counts
        drive.position = position
        drive.tpdo_count += 1
        self._velocity[drive.joint].add(timestamp, position)
        self._fresh.add(drive.joint)
        if len(self._fresh) == len(self.drives):
            self._close_cycle()
        return FrameKind.TPDO1

    def _close_cycle(self) -> None:
        complete = len(self._fresh) == len(self.drives)
        self._fresh.clear()
        sample = self._current_sample(complete)
        if sample is None:
            return  # a drive has not been heard yet: no cycle of the platform
        if len(self._cycles) == self._cycles.maxlen:
            self.cycles_dropped += 1
        self._cycles.append(sample)
        self.cycles_closed += 1
        self.cycles_incomplete += not complete

    def _current_sample(self, complete: bool) -> CycleSample | None:
        active = self.active_joints()
        if active is None:
            return None
        return CycleSample(
            positions=active[0],
            velocities=active[1],
            velocity_valid=all(v.valid for v in self._velocity.values()),
            timestamp=max(float(d.timestamp or 0.0) for d in self.drives.values()),
            complete=complete,
        )

    def take_cycles(self) -> list[CycleSample]:
        """Hand over the cycles closed since the last call, oldest first."""
        cycles = list(self._cycles)
        self._cycles.clear()
        return cycles

    def _on_heartbeat(self, drive: DriveState, data: bytes, _timestamp: float) -> FrameKind:
        try:
            drive.nmt_state = decode_heartbeat(data)
        except FrameError as error:
            return self._refuse(drive, 'heartbeat', error)
        return FrameKind.HEARTBEAT

    def _on_emcy(self, drive: DriveState, data: bytes, _timestamp: float) -> FrameKind:
        try:
            drive.last_emcy = decode_emcy(data)
        except FrameError as error:
            return self._refuse(drive, 'EMCY', error)
        return FrameKind.EMCY

    # ------------------------------------------------------------------ state
    @property
    def ready(self) -> bool:
        """True once every drive has sent a good TPDO1."""
        return all(d.position is not None for d in self.drives.values())

    def velocity(self, joint: str) -> float:
        """Estimated velocity (rad/s) of an active joint; 0.0 before two samples."""
        return self._velocity[joint].velocity

    def active_joints(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """(positions rad, velocities rad/s) of ``yaw``, ``crank``; None until ready."""
        if not self.ready:
            return None
        positions = tuple(float(self.drives[j].position or 0.0) for j in ACTIVE_JOINTS)
        return positions, tuple(self.velocity(j) for j in ACTIVE_JOINTS)

    def platform_state(self) -> PlatformState | None:
        """Return the platform's state at the drives' last samples; None until :attr:`ready`.

        Raises :class:`~spheroplat_ros.core.motion.kinematics.UnreachableError` when the crank
        angle is one the linkage cannot take (a wrong zero offset or direction): the
        caller reports it rather than publishing a made-up pose.
        """
        sample = self._current_sample(complete=not self._fresh)
        return None if sample is None else self.state_of(sample)

    def state_of(self, sample: CycleSample) -> PlatformState:
        """Return the platform's state at a cycle's samples (errors as :meth:`platform_state`)."""
        (yaw, crank), (yaw_rate, crank_rate) = sample.positions, sample.velocities
        kin = self.kinematics
        coupler, output_crank = (float(v) for v in kin.passive_joints(crank))
        coupler_rate, output_rate = passive_joint_rates(kin, crank, crank_rate)
        head = kin.head_position(yaw, crank)
        quaternion = kin.chair_quaternion(yaw, crank)
        state = PlatformState(
            timestamp=sample.timestamp,
            positions=(yaw, crank, coupler, output_crank),
            velocities=(yaw_rate, crank_rate, coupler_rate, output_rate),
            velocity_valid=sample.velocity_valid,
            tilt=float(kin.tilt(crank)),
            head_position=(float(head[0]), float(head[1]), float(head[2])),
            chair_orientation=(
                float(quaternion[0]),
                float(quaternion[1]),
                float(quaternion[2]),
                float(quaternion[3]),
            ),
            head_deviation=float(kin.head_deviation(crank)),
            head_radius=self.head_radius,
        )
        numbers = (
            *state.positions,
            *state.velocities,
            state.tilt,
            *state.head_position,
            *state.chair_orientation,
            state.head_deviation,
        )
        if not all(math.isfinite(v) for v in numbers):  # pragma: no cover - a guard
            raise ValueError(f'non-finite platform state: {state}')
        return state

    def report(self) -> dict[str, str]:
        """Key/value lines for a diagnostic: each drive, and the frame counts."""
        lines: dict[str, str] = {
            'frames': str(self.counters.frames),
            'malformed frames': str(self.counters.malformed),
            'cycles': str(self.cycles_closed),
            'incomplete cycles': str(self.cycles_incomplete),
        }
        for joint, d in self.drives.items():
            prefix = f'{joint} (node {d.node_id})'
            lines[f'{prefix} TPDO1'] = str(d.tpdo_count)
            lines[f'{prefix} power state'] = d.power_state.value if d.power_state else '-'
            lines[f'{prefix} statusword'] = (
                f'0x{d.statusword:04X}' if d.statusword is not None else '-'
            )
            lines[f'{prefix} NMT'] = d.nmt_state.name if d.nmt_state is not None else '-'
            lines[f'{prefix} position counts'] = (
                str(d.position_counts) if d.position_counts is not None else '-'
            )
            lines[f'{prefix} malformed'] = str(d.malformed)
            if d.last_malformed:
                lines[f'{prefix} last malformed'] = d.last_malformed
            if d.last_emcy is not None:
                lines[f'{prefix} last EMCY'] = d.last_emcy.description
        for what, count in sorted(self.counters.ignored.items()):
            lines[f'ignored {what}'] = str(count)
        return lines


_HANDLERS = {
    CobFunction.TPDO1: PlatformStateTracker._on_tpdo1,
    CobFunction.HEARTBEAT: PlatformStateTracker._on_heartbeat,
    CobFunction.EMCY: PlatformStateTracker._on_emcy,
}
