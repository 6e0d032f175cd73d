"""The rig emulator for bench tests: served in a thread of the test process (a pty, and an
OpenIGTLink tracker server when asked), or ``tacter rig-emulator --pty --tracker-port 0`` in
its own process, as a lab runs it."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from tolerances_hw import BENCH_START_S


@dataclass(frozen=True)
class Served:
    """A device served from a thread: its pty ``path``, the OpenIGTLink ``server`` (or None),
    the ``emulator`` (DeviceEmulator) and the serving ``thread``."""

    path: str
    server: object | None
    emulator: object
    thread: threading.Thread


@contextlib.contextmanager
def served(dev, *, tracker: bool = False, **emulator_kw) -> Iterator[Served]:
    """Serve ``dev`` (a SimDevice) on a new pty from a daemon thread, with a TrackerServer on
    127.0.0.1 when ``tracker``; ``emulator_kw`` go to DeviceEmulator. Stops the thread and
    closes the pty (and the server) on exit."""
    from hardware.emulator import DeviceEmulator, TrackerServer, open_pty

    master, slave, path = open_pty()
    server = TrackerServer(dev, 0) if tracker else None
    emu = DeviceEmulator(dev, master, tracker=server, **emulator_kw)
    stop = threading.Event()
    th = threading.Thread(target=emu.serve, kwargs={"stop": stop}, daemon=True)
    th.start()
    try:
        yield Served(path, server, emu, th)
    finally:
        stop.set()
        th.join(5)
        if server is not None:
            server.close()
        os.close(master)
        os.close(slave)


def slowed(dev, seconds: float):
    """``dev`` whose every device step first sleeps ``seconds`` (a loop slower than real
    time, as on a loaded machine); returns ``dev``."""
    step = dev.step

    def slow_step():
        time.sleep(seconds)
        step()
    dev.step = slow_step
    return dev


@contextlib.contextmanager
def emulator_process(truth: Path, *, duration: float, idle_exit: float, seed: int = 3,
                     stderr=subprocess.DEVNULL) -> Iterator[tuple[subprocess.Popen, str, int]]:
    """``tacter rig-emulator --pty --tracker-port 0`` (its hidden transforms written to
    ``truth``): yields (process, pty path, tracker port) once it has printed both; killed on
    exit (continued first, in case a test stopped it)."""
    import signal

    proc = subprocess.Popen(
        [sys.executable, "-m", "tacter_ctrl.cli.main", "rig-emulator", "--pty",
         "--tracker-port", "0", "--seed", str(seed), "--duration", str(duration),
         "--idle-exit", str(idle_exit), "--truth-file", str(truth)],
        stdout=subprocess.PIPE, stderr=stderr, text=True)
    lines: list[str] = []

    def read():
        for _ in range(2):
            lines.append(proc.stdout.readline().strip())
    th = threading.Thread(target=read, daemon=True)
    th.start()
    th.join(BENCH_START_S)
    try:
        assert len(lines) == 2 and lines[0].startswith("PTY ") and \
            lines[1].startswith("IGTL 127.0.0.1:"), lines
        yield proc, lines[0].split(" ", 1)[1], int(lines[1].rsplit(":", 1)[1])
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.kill()
        proc.wait(timeout=10)
