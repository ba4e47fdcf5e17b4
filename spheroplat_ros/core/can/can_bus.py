"""Open the platform's CAN bus from the ``can.interface`` / ``can.channel`` parameters.

Every node and tool opens its bus here, so one parameter pair names the same bus for
all of them. Three python-can interfaces are in use:

* ``socketcan``: the kernel's SocketCAN (``vcan0`` in tests, ``can0`` on the platform);
* ``udp_multicast``: python-can's CAN over UDP multicast, for separate processes on a
  host without SocketCAN (needs ``msgpack``). The channel is the IPv4 multicast group,
  optionally with the UDP port: ``239.74.163.1:43201``. Every socket on the host bound
  to a port gets the datagrams of every group joined there, so two runs side by side
  need different *ports*, not only different groups. A sender's own socket receives
  what it sends (multicast loop-back), so ``receive_own_messages`` is not needed (python-can
  refuses it for this interface) and is dropped;
* ``virtual``: python-can's in-process bus (unit tests, the one-process demo).

>>> bus_arguments('udp_multicast', '239.74.163.1:43201')
{'interface': 'udp_multicast', 'channel': '239.74.163.1', 'port': 43201}
>>> bus_arguments('socketcan', 'vcan0', receive_own_messages=True)
{'interface': 'socketcan', 'channel': 'vcan0', 'receive_own_messages': True}
>>> bus_arguments('udp_multicast', '239.74.163.1:0')
Traceback (most recent call last):
...
ValueError: udp_multicast channel '239.74.163.1:0': the port must be 1..65535
"""

from __future__ import annotations

import ipaddress
import logging
import socket
from typing import Any

import can

from spheroplat_ros.core.can.canopen_ids import NODE_ID_MAX, NODE_ID_MIN
from spheroplat_ros.core.parameters import ParameterSpec

logger = logging.getLogger(__name__)

#: ``can.interface`` and ``can.channel``: the bus every node and tool opens (read-only).
CAN_BUS_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'can.interface',
        str,
        '',
        'python-can interface: socketcan, udp_multicast, or virtual (one process)',
        read_only=True,
    ),
    ParameterSpec(
        'can.channel',
        str,
        '',
        'CAN channel: vcan0 (nothing real), can0 on the platform; udp_multicast: GROUP[:PORT]',
        read_only=True,
    ),
)
#: The CANopen cycle on that bus, which the driver keeps (read-only: cleanup, edit,
#: configure).
CAN_CYCLE_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        'can.cycle_period',
        float,
        's',
        'SYNC/RPDO cycle period (0.004: 250 Hz; 0.001 must work; up to 0.25 for the'
        ' emulated CPU of the vcan0 VM)',
        0.0005,
        0.25,
        read_only=True,
    ),
    ParameterSpec(
        'can.master_node_id',
        int,
        '',
        "the driver's CANopen node id (its heartbeat is 0x700 + id)",
        NODE_ID_MIN,
        NODE_ID_MAX,
        read_only=True,
    ),
    ParameterSpec(
        'can.master_heartbeat_period',
        float,
        's',
        "the driver's heartbeat period; the drives consume it (0x1016)",
        0.01,
        10.0,
        read_only=True,
    ),
    ParameterSpec(
        'can.drive_heartbeat_period',
        float,
        's',
        "each drive's heartbeat period (0x1017); lost after 3 periods",
        0.01,
        10.0,
        read_only=True,
    ),
    ParameterSpec(
        'can.tpdo_missing_cycles',
        int,
        'cycles',
        'SYNC cycles without a TPDO1 before the driver quick-stops',
        1,
        1000,
        read_only=True,
    ),
)

UDP_MULTICAST = 'udp_multicast'
#: python-can's default port of the udp_multicast interface.
UDP_DEFAULT_PORT = 43113


def is_foreign_datagram(exc: BaseException) -> bool:
    """Whether a receive error is a datagram that is not a frame, the bus itself fine.

    python-can's udp_multicast raises ``CanOperationError('could not unpack received
    message')``, from the decoding error, for any datagram on its port that is not one
    of its frames: another program's traffic on that port (seen: a DDS participant's
    discovery announcements, every 3 s). A reader counts it and reads on, as a CAN
    controller drops a frame it cannot receive; a socket error (the interface gone) has
    an ``OSError`` behind it, or none.
    """
    cause = exc.__cause__
    return (
        isinstance(exc, can.CanOperationError)
        and cause is not None
        and not isinstance(cause, OSError)
    )


class ForeignDatagrams:
    """Counts the datagrams a reader dropped as no frame, saying so at 1, 10, 100, 1000."""

    def __init__(self, reader: str) -> None:
        self.reader = reader  #: who reads the bus, for the warning
        self.count = 0

    def dropped(self, exc: BaseException) -> bool:
        """Count ``exc`` and return True if it is a foreign datagram (read on), else False."""
        if not is_foreign_datagram(exc):
            return False
        self.count += 1
        if self.count in (1, 10, 100, 1000):
            logger.warning(
                '%s: not a CAN frame, dropped (%d so far): %s',
                self.reader,
                self.count,
                exc.__cause__,
            )
        return True


def split_udp_channel(channel: str) -> tuple[str, int]:
    """(multicast group, port) of a ``udp_multicast`` channel ``GROUP[:PORT]``."""
    group, _, port_text = channel.partition(':')
    try:
        address = ipaddress.IPv4Address(group)
        port = int(port_text) if port_text else UDP_DEFAULT_PORT
    except ValueError as exc:
        raise ValueError(
            f'{UDP_MULTICAST} channel {channel!r}: want an IPv4 multicast '
            f'group and optionally a port, e.g. 239.74.163.1:43201 ({exc})'
        ) from exc
    if not address.is_multicast:
        raise ValueError(
            f'{UDP_MULTICAST} channel {channel!r}: {group} is not a multicast group (224.0.0.0/4)'
        )
    if not 1 <= port <= 65535:
        raise ValueError(f'{UDP_MULTICAST} channel {channel!r}: the port must be 1..65535')
    return group, port


def bus_arguments(interface: str, channel: str, **options: Any) -> dict[str, Any]:
    """Return the keyword arguments of ``can.Bus`` ``interface`` / ``channel``."""
    if interface == UDP_MULTICAST:
        group, port = split_udp_channel(channel)
        options.pop('receive_own_messages', None)
        return {'interface': interface, 'channel': group, 'port': port, **options}
    return {'interface': interface, 'channel': channel, **options}


def open_bus(interface: str, channel: str, **options: Any) -> can.BusABC:
    """Open the bus (see :func:`bus_arguments`); python-can's errors pass through."""
    return can.Bus(**bus_arguments(interface, channel, **options))


#: <asm-generic/socket.h>: SO_RCVBUF past net.core.rmem_max, for CAP_NET_ADMIN (Linux;
#: Python's socket module does not name it).
SO_RCVBUFFORCE = 33
#: bytes: the receive buffer a bus reader that may fall behind asks for (the recorder).
#: The kernel's default (net.core.rmem_default, 212 992 here) holds about 0.2 s of the
#: chain's frames as udp_multicast datagrams (each costs its bookkeeping too); beside a
#: busy loop the recorder fell that far behind and can.log lost 1.2 s of frames in 60 s.
RECORDER_RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024


def enlarge_receive_buffer(bus: can.BusABC, size_bytes: int) -> int:
    """Ask for a ``size_bytes`` receive buffer on ``bus``'s socket; return what it has.

    Through the socket python-can hands out (``bus.fileno()``, public API), duplicated
    so the bus keeps its own. ``SO_RCVBUFFORCE`` where permitted (CAP_NET_ADMIN), else
    ``SO_RCVBUF``, which the kernel caps at ``net.core.rmem_max``. A bus without a
    socket (python-can's ``virtual``) returns 0 and is left as it is.
    """
    try:
        fd = bus.fileno()
    except NotImplementedError:
        return 0
    if fd < 0:
        return 0
    with socket.fromfd(fd, socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, size_bytes)
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
