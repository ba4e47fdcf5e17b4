"""Opening the platform's bus: python-can's udp_multicast between processes, by GROUP:PORT."""

import socket

import can
import pytest

from spheroplat_ros.cli.demo import free_udp_port
from spheroplat_ros.core.can.can_bus import (
    bus_arguments,
    enlarge_receive_buffer,
    open_bus,
    split_udp_channel,
)


def _free_port(not_this: int = 0) -> int:
    """A free port below DDS's (the demo's choice: cli/demo.py UDP_PORTS), not ``not_this``."""
    while (port := free_udp_port()) == not_this:
        pass
    return port


@pytest.mark.parametrize(
    'channel, why',
    [
        ('10.0.0.1:43200', 'not a multicast group'),
        ('239.74.163.1:70000', 'the port must be'),
        ('239.74.163.1:x', 'want an IPv4 multicast group'),
        ('vcan0', 'want an IPv4 multicast group'),
    ],
)
def test_a_udp_channel_that_is_not_group_and_port_is_refused_saying_why(channel, why):
    with pytest.raises(ValueError, match=why):
        split_udp_channel(channel)


def test_the_group_alone_takes_python_cans_default_port():
    assert split_udp_channel('239.74.163.1') == ('239.74.163.1', 43113)
    assert bus_arguments('virtual', 'x', receive_own_messages=True) == {
        'interface': 'virtual',
        'channel': 'x',
        'receive_own_messages': True,
    }


def test_two_processes_worth_of_buses_on_one_port_hear_each_other_and_not_another_port():
    port = _free_port()
    other = _free_port(not_this=port)
    a = open_bus('udp_multicast', f'239.74.163.9:{port}', receive_own_messages=True)
    b = open_bus('udp_multicast', f'239.74.163.9:{port}')
    c = open_bus('udp_multicast', f'239.74.163.9:{other}')
    try:
        a.send(can.Message(arbitration_id=0x080, data=b'', is_extended_id=False))
        heard = b.recv(2.0)
        assert heard is not None and heard.arbitration_id == 0x080
        # Multicast loops back to the sender's own socket (no receive_own_messages needed).
        assert a.recv(2.0).arbitration_id == 0x080
        assert c.recv(0.2) is None  # a run on another port hears nothing of this one
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_a_readers_receive_buffer_grows_on_its_own_socket_and_a_socketless_bus_is_left_alone():
    bus = open_bus('udp_multicast', f'239.74.163.77:{_free_port()}')
    virtual = can.Bus(interface='virtual', channel='receive-buffer-test')
    try:
        with socket.fromfd(bus.fileno(), socket.AF_INET, socket.SOCK_DGRAM) as sock:
            before = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        size = 4 * before
        got = enlarge_receive_buffer(bus, size)
        assert got >= size  # the kernel doubles what it is asked for (its bookkeeping)
        with socket.fromfd(bus.fileno(), socket.AF_INET, socket.SOCK_DGRAM) as sock:
            assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == got  # the bus's own
        assert enlarge_receive_buffer(virtual, size) == 0
    finally:
        bus.shutdown()
        virtual.shutdown()
