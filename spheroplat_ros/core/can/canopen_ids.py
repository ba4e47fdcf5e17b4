"""CANopen identifiers: the CiA 301 predefined connection set, NMT commands and states.

An 11-bit CAN identifier (COB-ID) of the predefined connection set (CiA 301 v4.2, §7.3.5,
Table 74) is a 4-bit function code followed by the 7-bit node id (1..127)::

    bits 10..7 function code | bits 6..0 node id

so the COB-ID of a node's object is ``base + node_id``. SYNC, TIME and NMT are
broadcast and carry no node id; SYNC and EMCY share the base 0x080 (SYNC is 0x080 itself,
EMCY is 0x081..0x0FF).

>>> hex(cob_id(CobFunction.TPDO1, 1))
'0x181'
>>> split_cob_id(0x702)
(<CobFunction.HEARTBEAT: 'heartbeat'>, 2)
"""

from __future__ import annotations

from enum import Enum, IntEnum

from spheroplat_ros.core.parameters import ParameterSpec

#: Lowest and highest node id of a CANopen slave (CiA 301 §7.3.5, node-ID 1..127).
NODE_ID_MIN = 1
NODE_ID_MAX = 127
#: Node id 0 in an NMT command addresses all nodes (CiA 301 §7.2.8.3.1.1).
NMT_ALL_NODES = 0
_NODE_ID_MASK = 0x7F
_STANDARD_ID_MAX = 0x7FF

#: ``drives.<joint>.node_id``: where each drive answers on the bus (read-only everywhere).
DRIVE_NODE_ID_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'drives.{joint}.node_id',
        int,
        '',
        'CANopen node id of the {joint} drive',
        NODE_ID_MIN,
        NODE_ID_MAX,
        read_only=True,
    ),
)


class CobFunction(Enum):
    """Communication objects of the CiA 301 predefined connection set (Table 74).

    ``UNKNOWN`` stands for an identifier outside the set (vendor traffic, 29-bit ids).
    """

    NMT = 'nmt'  #: network management, 0x000 (CiA 301 §7.2.8.3.1)
    SYNC = 'sync'  #: synchronisation, 0x080 (CiA 301 §7.2.5)
    EMCY = 'emcy'  #: emergency, 0x080 + node id (CiA 301 §7.2.7)
    TIME = 'time'  #: time stamp, 0x100 (CiA 301 §7.2.6)
    TPDO1 = 'tpdo1'  #: transmit PDO 1, 0x180 + node id (CiA 301 §7.2.2)
    RPDO1 = 'rpdo1'  #: receive PDO 1, 0x200 + node id
    TPDO2 = 'tpdo2'  #: 0x280 + node id
    RPDO2 = 'rpdo2'  #: 0x300 + node id
    TPDO3 = 'tpdo3'  #: 0x380 + node id
    RPDO3 = 'rpdo3'  #: 0x400 + node id
    TPDO4 = 'tpdo4'  #: 0x480 + node id
    RPDO4 = 'rpdo4'  #: 0x500 + node id
    SDO_TX = 'sdo_tx'  #: SDO server -> client (response), 0x580 + node id (CiA 301 §7.2.4)
    SDO_RX = 'sdo_rx'  #: SDO client -> server (request), 0x600 + node id
    HEARTBEAT = 'heartbeat'  #: NMT error control: heartbeat, boot-up, guarding, 0x700 + id
    LSS_SLAVE = 'lss_slave'  #: layer setting services, slave -> master, 0x7E4 (CiA 305)
    LSS_MASTER = 'lss_master'  #: master -> slave, 0x7E5 (CiA 305)
    UNKNOWN = 'unknown'  #: not in the predefined connection set

    @property
    def base(self) -> int:
        """The COB-ID of node 0 (the broadcast COB-ID for NMT, SYNC, TIME, LSS)."""
        return COB_ID_BASES[self]

    @property
    def per_node(self) -> bool:
        """True for objects that carry a node id (EMCY, PDOs, SDOs, heartbeat)."""
        return self in _PER_NODE


#: Function code bases (CiA 301 Table 74), COB-ID = base + node id for per-node objects.
COB_ID_BASES: dict[CobFunction, int] = {
    CobFunction.NMT: 0x000,
    CobFunction.SYNC: 0x080,
    CobFunction.EMCY: 0x080,
    CobFunction.TIME: 0x100,
    CobFunction.TPDO1: 0x180,
    CobFunction.RPDO1: 0x200,
    CobFunction.TPDO2: 0x280,
    CobFunction.RPDO2: 0x300,
    CobFunction.TPDO3: 0x380,
    CobFunction.RPDO3: 0x400,
    CobFunction.TPDO4: 0x480,
    CobFunction.RPDO4: 0x500,
    CobFunction.SDO_TX: 0x580,
    CobFunction.SDO_RX: 0x600,
    CobFunction.HEARTBEAT: 0x700,
    CobFunction.LSS_SLAVE: 0x7E4,
    CobFunction.LSS_MASTER: 0x7E5,
}

_PER_NODE = frozenset(
    {
        CobFunction.EMCY,
        CobFunction.TPDO1,
        CobFunction.RPDO1,
        CobFunction.TPDO2,
        CobFunction.RPDO2,
        CobFunction.TPDO3,
        CobFunction.RPDO3,
        CobFunction.TPDO4,
        CobFunction.RPDO4,
        CobFunction.SDO_TX,
        CobFunction.SDO_RX,
        CobFunction.HEARTBEAT,
    }
)
_BROADCAST_IDS = {
    COB_ID_BASES[f]: f
    for f in (
        CobFunction.NMT,
        CobFunction.SYNC,
        CobFunction.TIME,
        CobFunction.LSS_SLAVE,
        CobFunction.LSS_MASTER,
    )
}
#: Function code (bits 10..7) -> per-node object; EMCY shares its code with SYNC.
_PER_NODE_BY_CODE = {COB_ID_BASES[f] >> 7: f for f in _PER_NODE}

#: COB-IDs that are not per node, as named constants.
NMT_COB_ID = COB_ID_BASES[CobFunction.NMT]
SYNC_COB_ID = COB_ID_BASES[CobFunction.SYNC]
TIME_COB_ID = COB_ID_BASES[CobFunction.TIME]


class NmtCommand(IntEnum):
    """NMT command specifiers, byte 0 of the NMT frame (CiA 301 §7.2.8.3.1, Table 79)."""

    START = 0x01  #: start remote node -> operational
    STOP = 0x02  #: stop remote node -> stopped
    ENTER_PRE_OPERATIONAL = 0x80  #: -> pre-operational
    RESET_NODE = 0x81  #: reset application (and communication), then boot-up
    RESET_COMMUNICATION = 0x82  #: reset the communication objects, then boot-up


class NmtState(IntEnum):
    """NMT states as a heartbeat carries them in bits 6..0 (CiA 301 §7.2.8.3.2, Table 80)."""

    BOOT_UP = 0x00  #: the boot-up message (initialisation finished)
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def check_node_id(node_id: int) -> int:
    """Return ``node_id`` if it is a valid slave node id (1..127), else raise ValueError."""
    if not (isinstance(node_id, int) and NODE_ID_MIN <= node_id <= NODE_ID_MAX):
        raise ValueError(f'CANopen node id must be {NODE_ID_MIN}..{NODE_ID_MAX}, got {node_id!r}')
    return node_id


def cob_id(function: CobFunction, node_id: int = 0) -> int:
    """COB-ID of ``function`` for ``node_id`` (1..127; ignored, and must be 0, for broadcasts).

    >>> hex(cob_id(CobFunction.SDO_RX, 2))
    '0x602'
    >>> hex(cob_id(CobFunction.SYNC))
    '0x80'
    """
    if function is CobFunction.UNKNOWN:
        raise ValueError('CobFunction.UNKNOWN has no COB-ID')
    if function.per_node:
        return function.base + check_node_id(node_id)
    if node_id != 0:
        raise ValueError(f'{function.name} is a broadcast object: node id must be 0')
    return function.base


def split_cob_id(arbitration_id: int, is_extended_id: bool = False) -> tuple[CobFunction, int]:
    """Classify a CAN identifier: ``(function, node_id)``.

    ``node_id`` is 0 for broadcast objects (NMT, SYNC, TIME, LSS) and for
    :attr:`CobFunction.UNKNOWN` (identifiers outside the predefined connection set, 29-bit
    identifiers, node id 0 on a per-node object).

    >>> split_cob_id(0x081)
    (<CobFunction.EMCY: 'emcy'>, 1)
    >>> split_cob_id(0x10A)
    (<CobFunction.UNKNOWN: 'unknown'>, 0)
    """
    if is_extended_id or not 0 <= arbitration_id <= _STANDARD_ID_MAX:
        return CobFunction.UNKNOWN, 0
    broadcast = _BROADCAST_IDS.get(arbitration_id)
    if broadcast is not None:
        return broadcast, 0
    node_id = arbitration_id & _NODE_ID_MASK
    function = _PER_NODE_BY_CODE.get(arbitration_id >> 7)
    if function is None or node_id == 0:
        return CobFunction.UNKNOWN, 0
    return function, node_id
