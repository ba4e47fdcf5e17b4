"""The object dictionary of a simulated drive: its CiA 301/402 objects and power-on values.

:func:`drive_object_table` is the table the drive's SDO server
(:mod:`spheroplat_ros.core.can.sdo_server`) serves and its behaviour reads; a ``canopen``
client uses the same objects through :func:`drive_object_dictionary`. The option codes
below are the values of the objects that say how the drive reacts (0x6007, 0x1029:1,
0x605E).

>>> from spheroplat_ros.core.sim.drive import SimDriveConfig
>>> from spheroplat_ros.core.sim.motor import MotorModel
>>> table = drive_object_table(SimDriveConfig('yaw', 1, MotorModel(1e6, 4e6)))
>>> table[0x1000, 0].name, hex(table[0x1000, 0].default)
('Device type', '0x20192')
>>> table[0x1800, 1].name, hex(table[0x1800, 1].default)  # TPDO1 of node 1
('COB-ID used by TPDO', '0x181')
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING

import canopen.objectdictionary as cod

from spheroplat_ros.core.can.canopen_ids import CobFunction, cob_id
from spheroplat_ros.core.can.cia402 import FOLLOWING_ERROR_WINDOW_OFF, ObjectIndex, QuickStopOption
from spheroplat_ros.core.can.pdo import I32_MAX, I32_MIN
from spheroplat_ros.core.can.sdo_server import (
    Access,
    DataType,
    ObjectEntry,
    ObjectKey,
    to_canopen_od,
)

if TYPE_CHECKING:
    from spheroplat_ros.core.sim.drive import SimDriveConfig

#: Device type 0x1000 of a CiA 402 servo drive: profile 402 (0x192), type servo (0x0002).
DEVICE_TYPE_CIA402_SERVO = 0x00020192
#: 0x6502 supported drive modes: bit 7 = cyclic synchronous position (CiA 402-2 §7.4.6).
SUPPORTED_MODES_CSP = 0x00000080
#: 0x6007 abort connection option codes (CiA 402-2 §8.4.1).
ABORT_NO_ACTION, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3
#: 0x1029:1 communication error behaviour (CiA 301 §7.5.2.42).
ON_ERROR_PRE_OPERATIONAL, ON_ERROR_NO_CHANGE, ON_ERROR_STOPPED = 0, 1, 2
#: 0x605E fault reaction option codes (CiA 402-2 §7.4.2).
FAULT_REACTION_DISABLE, FAULT_REACTION_SLOW_DOWN, FAULT_REACTION_QUICK_STOP = 0, 1, 2


def drive_object_table(config: SimDriveConfig) -> dict[ObjectKey, ObjectEntry]:
    """Return the drive's object dictionary: (index, sub) -> entry, with power-on defaults.

    Names follow the CiA 301/402 object names, so a canopen node built from
    :func:`drive_object_dictionary` can write ``node.sdo['Modes of operation'].raw = 8``.
    The PDO mapping (RPDO1 0x6040 + 0x607A, TPDO1 0x6041 + 0x6064, synchronous) is fixed.
    """
    nid = config.node_id
    motor = config.motor
    u8, u16, u32 = DataType.UNSIGNED8, DataType.UNSIGNED16, DataType.UNSIGNED32
    i8, i16, i32 = DataType.INTEGER8, DataType.INTEGER16, DataType.INTEGER32
    ro, rw, const = Access.RO, Access.RW, Access.CONST
    o = ObjectIndex

    def record(
        index: int, name: str, members: Sequence[ObjectEntry]
    ) -> dict[ObjectKey, ObjectEntry]:
        entries = {
            (index, 0): ObjectEntry(
                'Highest sub-index supported', u8, const, len(members), record=name
            )
        }
        for sub, member in enumerate(members, start=1):
            entries[index, sub] = replace(member, record=name)
        return entries

    decel = min(int(motor.max_acceleration), I32_MAX)
    return {
        (o.DEVICE_TYPE, 0): ObjectEntry('Device type', u32, const, DEVICE_TYPE_CIA402_SERVO),
        (o.ERROR_REGISTER, 0): ObjectEntry('Error register', u8, ro, 0),
        (o.MANUFACTURER_DEVICE_NAME, 0): ObjectEntry(
            'Manufacturer device name',
            DataType.VISIBLE_STRING,
            const,
            f'spheroplat simulated CiA 402 drive ({config.name})',
        ),
        (o.MANUFACTURER_SOFTWARE_VERSION, 0): ObjectEntry(
            'Manufacturer software version',
            DataType.VISIBLE_STRING,
            const,
            'spheroplat_ros sim_drive 0.1.0',
        ),
        **record(
            o.CONSUMER_HEARTBEAT_TIME,
            'Consumer heartbeat time',
            [ObjectEntry('Consumer heartbeat time 1', u32, rw, 0, 0, 0x00FFFFFF)],
        ),
        (o.PRODUCER_HEARTBEAT_TIME, 0): ObjectEntry('Producer heartbeat time', u16, rw, 0),
        **record(
            o.IDENTITY,
            'Identity object',
            [
                ObjectEntry('Vendor-ID', u32, const, 0),
                ObjectEntry('Product code', u32, const, 0x5350_4431),  # 'SPD1'
                ObjectEntry('Revision number', u32, const, 0x0001_0000),
                ObjectEntry('Serial number', u32, const, config.serial_number),
            ],
        ),
        **record(
            o.ERROR_BEHAVIOUR,
            'Error behavior object',
            [ObjectEntry('Communication error', u8, rw, ON_ERROR_PRE_OPERATIONAL, 0, 2)],
        ),
        **record(
            o.RPDO1_COMMUNICATION,
            'RPDO1 communication parameter',
            [
                ObjectEntry('COB-ID used by RPDO', u32, ro, cob_id(CobFunction.RPDO1, nid)),
                ObjectEntry('Transmission type', u8, ro, 1),
            ],
        ),
        **record(
            o.RPDO1_MAPPING,
            'RPDO1 mapping parameter',
            [
                ObjectEntry('Application object 1', u32, ro, 0x60400010),
                ObjectEntry('Application object 2', u32, ro, 0x607A0020),
            ],
        ),
        **record(
            o.TPDO1_COMMUNICATION,
            'TPDO1 communication parameter',
            [
                ObjectEntry('COB-ID used by TPDO', u32, ro, cob_id(CobFunction.TPDO1, nid)),
                ObjectEntry('Transmission type', u8, ro, 1),
            ],
        ),
        **record(
            o.TPDO1_MAPPING,
            'TPDO1 mapping parameter',
            [
                ObjectEntry('Application object 1', u32, ro, 0x60410010),
                ObjectEntry('Application object 2', u32, ro, 0x60640020),
            ],
        ),
        (o.ABORT_CONNECTION_OPTION_CODE, 0): ObjectEntry(
            'Abort connection option code', i16, rw, ABORT_FAULT, 0, 3
        ),
        (o.ERROR_CODE, 0): ObjectEntry('Error code', u16, ro, 0),
        (o.CONTROLWORD, 0): ObjectEntry('Controlword', u16, rw, 0),
        (o.STATUSWORD, 0): ObjectEntry('Statusword', u16, ro, 0),
        (o.QUICK_STOP_OPTION_CODE, 0): ObjectEntry(
            'Quick stop option code', i16, rw, QuickStopOption.QUICK_STOP_RAMP, 0, 8
        ),
        (o.FAULT_REACTION_OPTION_CODE, 0): ObjectEntry(
            'Fault reaction option code', i16, rw, FAULT_REACTION_QUICK_STOP, 0, 2
        ),
        (o.MODES_OF_OPERATION, 0): ObjectEntry('Modes of operation', i8, rw, 0),
        (o.MODES_OF_OPERATION_DISPLAY, 0): ObjectEntry('Modes of operation display', i8, ro, 0),
        (o.POSITION_DEMAND_VALUE, 0): ObjectEntry('Position demand value', i32, ro, 0),
        (o.POSITION_ACTUAL_VALUE, 0): ObjectEntry('Position actual value', i32, ro, 0),
        (o.FOLLOWING_ERROR_WINDOW, 0): ObjectEntry(
            'Following error window', u32, rw, FOLLOWING_ERROR_WINDOW_OFF
        ),
        (o.FOLLOWING_ERROR_TIME_OUT, 0): ObjectEntry('Following error time out', u16, rw, 0),
        (o.VELOCITY_ACTUAL_VALUE, 0): ObjectEntry('Velocity actual value', i32, ro, 0),
        (o.TARGET_POSITION, 0): ObjectEntry('Target position', i32, rw, 0),
        **record(
            o.SOFTWARE_POSITION_LIMIT,
            'Software position limit',
            [
                ObjectEntry('Min position limit', i32, rw, I32_MIN),
                ObjectEntry('Max position limit', i32, rw, I32_MAX),
            ],
        ),
        (o.PROFILE_DECELERATION, 0): ObjectEntry('Profile deceleration', u32, rw, decel // 2, 1),
        (o.QUICK_STOP_DECELERATION, 0): ObjectEntry('Quick stop deceleration', u32, rw, decel, 1),
        **record(
            o.INTERPOLATION_TIME_PERIOD,
            'Interpolation time period',
            [
                ObjectEntry('Interpolation time period value', u8, rw, 1),
                ObjectEntry('Interpolation time index', i8, rw, -3, -6, 0),
            ],
        ),
        (o.FOLLOWING_ERROR_ACTUAL_VALUE, 0): ObjectEntry(
            'Following error actual value', i32, ro, 0
        ),
        (o.SUPPORTED_DRIVE_MODES, 0): ObjectEntry(
            'Supported drive modes', u32, const, SUPPORTED_MODES_CSP
        ),
    }


def drive_object_dictionary(config: SimDriveConfig) -> cod.ObjectDictionary:
    """Return the drive's objects as a ``canopen.ObjectDictionary`` (for RemoteNode)."""
    return to_canopen_od(drive_object_table(config))
