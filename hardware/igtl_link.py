"""The guarded OpenIGTLink client shared by the Slicer bridge and the OpenIGTLink tracker.

pyigtl's own client prints a traceback to stderr for every malformed message and waits 5 s
for a body its header announces. :class:`Guarded` (mixed in front of
``pyigtl.OpenIGTLinkClient`` by :func:`guarded_client_class`) logs to the ``tacter.igtl``
logger instead, skips a message whose body does not unpack (``malformed``), drops the
connection on a header it cannot parse or one that announces a body over
:data:`MAX_BODY_BYTES` (``dropped``), and gives up on a stalled body after
:data:`BODY_TIMEOUT_S`. What it does after a drop is :meth:`Guarded._on_drop`'s choice
(reconnect, by default). pyigtl is imported only when a client class is first built.
"""

from __future__ import annotations

import logging
import socket
import time

logger = logging.getLogger("tacter.igtl")
logger.addHandler(logging.NullHandler())     # never Python's last-resort stderr handler

#: Largest message body accepted, bytes. What Slicer sends (POINT lists, TRANSFORMs) is a few
#: kB; a header announcing more is garbage or hostile, and waiting for it stalls the link.
MAX_BODY_BYTES = 1 << 20
#: Longest wait for the rest of a body once its header arrived, s (pyigtl: 5 s).
BODY_TIMEOUT_S = 0.5


class _LinkDropped(Exception):
    """The byte stream cannot be trusted any more: close the socket and reconnect."""


class Guarded:
    """Mixin over ``pyigtl.OpenIGTLinkClient``: a guarded receiver, logging, no stderr."""

    malformed = 0
    dropped = 0
    last_error = ""

    def _note(self, text: str, *, drop: bool) -> None:
        self.last_error = text
        if drop:
            self.dropped += 1
            logger.warning("OpenIGTLink %s:%s: %s; reconnecting", self.host, self.port, text)
            raise _LinkDropped(text)
        self.malformed += 1
        logger.warning("OpenIGTLink %s:%s: %s; skipped", self.host, self.port, text)

    def _recv_exact(self, sock, n: int, deadline: float | None) -> bytes | None:
        """``n`` bytes; None when nothing at all is waiting for a header (``deadline`` None).
        A started header or a body must complete within :data:`BODY_TIMEOUT_S`."""
        buf = b""
        while len(buf) < n:
            try:
                chunk = sock.recv(min(n - len(buf), 65536))
            except TimeoutError:
                if deadline is None and not buf:
                    return None                     # nothing waiting: not an error
                if deadline is None:                # a header has started: finish it
                    deadline = time.monotonic() + BODY_TIMEOUT_S
                elif time.monotonic() > deadline:
                    self._note(f"message stalled ({len(buf)} of {n} bytes in "
                               f"{BODY_TIMEOUT_S:g} s)", drop=True)
                continue
            if not chunk:
                raise _LinkDropped("connection closed by the server")
            buf += chunk
        return buf

    def _receive_message_from_socket(self, sock) -> bool:
        from pyigtl.messages import MessageBase

        header = self._recv_exact(sock, MessageBase.IGTL_HEADER_SIZE, None)
        if header is None:
            return False
        try:
            fields = MessageBase.parse_header(header)
        except Exception as exc:  # noqa: BLE001 - garbage on the link
            self._note(f"unreadable message header ({type(exc).__name__})", drop=True)
        size = int(fields["body_size"])
        if size > MAX_BODY_BYTES:
            self._note(f"{fields['message_type']!r} header announces a {size}-byte body "
                       f"(limit {MAX_BODY_BYTES})", drop=True)
        body = self._recv_exact(sock, size, time.monotonic() + BODY_TIMEOUT_S) if size else b""
        message = MessageBase.create_message(fields["message_type"])
        if not message:
            return True                              # a type we do not read: body skipped
        try:
            message.unpack(fields, body)
        except Exception as exc:  # noqa: BLE001 - one malformed message is skipped
            self._note(f"malformed {fields['message_type']} from {fields['device_name']!r} "
                       f"({type(exc).__name__}: {exc})", drop=False)
            return True
        self._store(message)
        return True

    def _store(self, message) -> None:
        """Keep a received message (pyigtl: the newest one per device name)."""
        with self.lock_incoming_messages:
            self.incoming_messages[message.device_name] = message

    def _drop_socket(self) -> None:
        self._communication_error_occurred()
        if self.socket is not None:
            try:
                self.socket.close()
            except OSError:
                pass
            self.socket = None

    def _connect_once(self) -> bool:
        if self.socket is None:
            self.socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.socket.settimeout(0.01)
            self._connected = False
        if self._connected:
            return True
        try:
            self.socket.connect((self.host, self.port))
            self._connected = True
        except OSError:
            self.socket.close()
            self.socket = None
            time.sleep(0.01)
        return self._connected

    def _on_drop(self, text: str) -> bool:
        """The link was dropped (``text`` says why). Return True to reconnect (default),
        False to end the client thread."""
        return True

    def _client_thread_function(self):   # pyigtl's loop, logging instead of printing
        while not self.communication_thread_stop_requested:
            if not self._connect_once():
                continue
            try:
                while self._receive_message_from_socket(self.socket):
                    pass
                while self._send_queued_message_from_socket(self.socket):
                    pass
            except _LinkDropped as exc:
                self._drop_socket()
                if not self._on_drop(str(exc)):
                    break
            except Exception as exc:  # noqa: BLE001 - any link error: log, reconnect
                self.last_error = f"{type(exc).__name__}: {exc}"
                logger.warning("OpenIGTLink %s:%s: %s; reconnecting", self.host, self.port,
                               self.last_error)
                self._drop_socket()
                if not self._on_drop(self.last_error):
                    break
        if self.socket is not None:
            self.socket.close()
            self.socket = None
        self.communication_thread_stopped = True


_CLIENTS: dict = {}


def guarded_client_class(mixin=None, error=None):
    """``pyigtl.OpenIGTLinkClient`` with :class:`Guarded`'s receiver, optionally under one more
    ``mixin`` (built on first use; pyigtl is imported only then). ``error``: exception class
    raised when pyigtl is missing (default :class:`ImportError`)."""
    key = mixin
    if key not in _CLIENTS:
        bases = ((mixin,) if mixin is not None else ()) + (Guarded, pyigtl_module(error)
                                                           .OpenIGTLinkClient)
        _CLIENTS[key] = type("GuardedClient", bases, {})
    return _CLIENTS[key]


def pyigtl_module(error=None):
    """Import pyigtl (optional heavy part: fails only when used) or raise ``error``."""
    try:
        import pyigtl
    except ImportError as exc:
        cls = error or ImportError
        raise cls("OpenIGTLink needs pyigtl: pip install pyigtl") from exc
    return pyigtl
