"""A python-can bus between two processes on one machine: one end of a Unix ``SOCK_SEQPACKET`` socket pair.

The simulated robot runs in its own process by default (``python -m simrobot.run``): the runtime and the MuJoCo
robot then share no GIL, and each can busy-wait the tail of its millisecond without starving the other.
:class:`PipeBus` is a :class:`can.BusABC`, so the runtime uses it exactly as it uses SocketCAN or python-can's
``virtual`` bus (which only works inside one process). One CAN frame is one datagram of 16 bytes (id + flags,
dlc, 8 data bytes): no serialisation library, one ``send`` / ``recv`` system call per frame, no broker thread.

``PipeBus.pair()`` returns the parent's bus and the file descriptor to hand to the child (``pass_fds``); the child
wraps it with ``PipeBus(fd)``. :meth:`PipeBus.handshake` / :meth:`PipeBus.ready_and_wait` synchronise the start
(the child builds its model first). Both ends see the other's frames only (like two nodes on a bus without
``receive_own_messages``).
"""

from __future__ import annotations

import os
import select
import socket
import struct
import time

import can

_FRAME = struct.Struct("<IB8s3x")  # id (bit 31: extended, bit 30: error frame, bit 29: remote), dlc, data
_EXT, _ERR, _RTR = 1 << 31, 1 << 30, 1 << 29
_READY, _GO = b"ODD-READY", b"ODD-GO"


class PipeBus(can.BusABC):
    """One end of a socket pair as a CAN bus. ``channel``: the socket's file descriptor (int) or a socket."""

    def __init__(self, channel: int | socket.socket, **kwargs) -> None:
        sock = channel if isinstance(channel, socket.socket) else socket.socket(fileno=int(channel))
        sock.setblocking(False)
        self._sock = sock
        self.peer_closed = False
        self.channel_info = f"pipe fd {sock.fileno()}"
        super().__init__(channel=sock.fileno(), **kwargs)

    @classmethod
    def pair(cls) -> tuple[PipeBus, int]:
        """The parent's bus and the child's end as an inheritable file descriptor."""
        a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        fd = b.detach()
        os.set_inheritable(fd, True)
        return cls(a), fd

    # ------------------------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        fid = msg.arbitration_id | (_EXT if msg.is_extended_id else 0) | (_ERR if msg.is_error_frame else 0) \
            | (_RTR if msg.is_remote_frame else 0)
        data = bytes(msg.data)
        try:
            self._sock.send(_FRAME.pack(fid, len(data), data))
        except BlockingIOError:
            raise can.CanOperationError("pipe bus: transmit buffer full (the other end does not read)") from None
        except OSError as exc:
            raise can.CanOperationError(f"pipe bus: {exc}") from None

    def _recv_internal(self, timeout: float | None):
        try:
            raw = self._sock.recv(64)
        except BlockingIOError:
            if timeout == 0:
                return None, False
            r, _, _ = select.select([self._sock], [], [], timeout)
            if not r:
                return None, False
            try:
                raw = self._sock.recv(64)
            except BlockingIOError:
                return None, False
        except OSError as exc:
            self.peer_closed = True
            raise can.CanOperationError(f"pipe bus: {exc}") from None
        if len(raw) != _FRAME.size:
            if not raw:
                self.peer_closed = True
                raise can.CanOperationError("pipe bus: the other end closed")
            return None, False  # a handshake datagram late or a stray packet: not a frame
        fid, dlc, data = _FRAME.unpack(raw)
        msg = can.Message(arbitration_id=fid & 0x1FFFFFFF, is_extended_id=bool(fid & _EXT),
                          is_error_frame=bool(fid & _ERR), is_remote_frame=bool(fid & _RTR), data=data[:dlc],
                          timestamp=time.time(), check=False)
        return msg, False

    def shutdown(self) -> None:
        super().shutdown()
        try:
            self._sock.close()
        except OSError:  # pragma: no cover
            pass

    # ------------------------------------------------------------------------------------------
    def ready_and_wait(self, timeout: float = 60.0) -> bool:
        """Child side: say ready, then wait for the parent's go (True) or ``timeout`` s (False)."""
        self._sock.send(_READY)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            r, _, _ = select.select([self._sock], [], [], max(0.0, end - time.monotonic()))
            if r:
                try:
                    raw = self._sock.recv(64)
                except BlockingIOError:
                    continue
                if raw == _GO:
                    return True
                if not raw:
                    return False
        return False

    def handshake(self, timeout: float = 60.0, alive=None) -> bool:
        """Parent side: wait up to ``timeout`` s for the child's ready (``alive()`` returning False ends the wait
        early, e.g. the child exited), then send go. Returns whether the child was ready."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if alive is not None and not alive():
                return False
            r, _, _ = select.select([self._sock], [], [], 0.1)
            if r:
                try:
                    raw = self._sock.recv(64)
                except BlockingIOError:
                    continue
                if raw == _READY:
                    self._sock.send(_GO)
                    return True
                if not raw:
                    return False
        return False


__all__ = ["PipeBus"]
