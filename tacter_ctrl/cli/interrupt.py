"""Ctrl-C that cannot be lost while a rig moves (not a command: no ``cmd_`` prefix).

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be when SIGINT
arrives; inside a finaliser (``__del__``, a weakref callback: the model's CasADi objects come
and go every control tick) the exception is printed as "Exception ignored" and lost, and the
robot would keep moving. :class:`Interrupts` keeps the default behaviour and also remembers the
signal, so a control loop calls :meth:`Interrupts.check` once per tick and stops there.
"""

from __future__ import annotations

import signal
import threading


class Interrupts:
    """Context manager: while active, SIGINT raises ``KeyboardInterrupt`` (as by default) and
    sets :attr:`hit`; :meth:`check` raises it again if the first one was swallowed. Inactive
    (a no-op) outside the main thread or when SIGINT is ignored or handled by someone else."""

    def __init__(self) -> None:
        self.hit = False
        self._prev = None
        self._active = False

    def _handler(self, signum, frame) -> None:
        self.hit = True
        raise KeyboardInterrupt

    def __enter__(self) -> Interrupts:
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self._prev = signal.signal(signal.SIGINT, self._handler)
            self._active = True
        return self

    def __exit__(self, *exc) -> None:
        if self._active:
            signal.signal(signal.SIGINT, self._prev)
            self._active = False

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if SIGINT arrived (call at a safe point of a loop)."""
        if self.hit:
            raise KeyboardInterrupt
