"""The pipe bus between the runtime's process and the simulated robot's: a python-can bus over a socket pair."""

from __future__ import annotations

import threading

import can
import pytest

from simrobot.pipe_bus import PipeBus


@pytest.fixture
def pair():
    a, fd = PipeBus.pair()
    b = PipeBus(fd)
    yield a, b
    a.shutdown()
    b.shutdown()


def test_frames_cross_both_ways_with_their_flags(pair):
    a, b = pair
    assert b.recv(0) is None
    a.send(can.Message(arbitration_id=0x201, data=bytes(range(8)), is_extended_id=False))
    a.send(can.Message(arbitration_id=0x1ABCDEF, data=b"\x01", is_extended_id=True))
    a.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
    m1, m2, m3 = b.recv(0), b.recv(0), b.recv(0)
    assert (m1.arbitration_id, bytes(m1.data), m1.is_extended_id) == (0x201, bytes(range(8)), False)
    assert (m2.arbitration_id, bytes(m2.data), m2.is_extended_id) == (0x1ABCDEF, b"\x01", True)
    assert m3.is_error_frame and b.recv(0) is None
    b.send(can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=False))
    assert a.recv(0.1).arbitration_id == 0x200
    assert a.recv(0) is None  # no echo of its own frames


def test_recv_with_timeout_waits(pair):
    a, b = pair
    threading.Timer(0.05, lambda: a.send(can.Message(arbitration_id=0x100, data=b"", is_extended_id=False))).start()
    assert b.recv(1.0).arbitration_id == 0x100
    assert b.recv(0.02) is None


def test_closed_peer_is_a_can_error_and_flagged(pair):
    a, b = pair
    a.shutdown()
    with pytest.raises(can.CanError):
        b.recv(0.1)
    assert b.peer_closed
    with pytest.raises(can.CanError):
        b.send(can.Message(arbitration_id=0x200, data=bytes(8), is_extended_id=False))


def test_handshake_starts_both_ends(pair):
    a, b = pair
    got = []
    t = threading.Thread(target=lambda: got.append(b.ready_and_wait(5.0)))
    t.start()
    assert a.handshake(5.0)
    t.join(5.0)
    assert got == [True]
    assert not a.handshake(0.2)  # nobody says ready twice
