"""NDI Aurora (and other NDI trackers) through scikit-surgerynditracker, as a :class:`Tracker`.

``scikit-surgerynditracker`` is imported in ``connect()`` only (optional extra ``ndi``:
``pip install 'tacter[ndi]'``). Its ``NDITracker`` talks to the device in its constructor, so
this adapter builds it in ``connect()``. Positions arrive in mm and leave in m; the rotation
comes from NDI's quaternion (qw, qx, qy, qz). NDI's frame number advances at a constant rate:
a jump of k > 1 between two reads becomes k - 1 explicit gap frames; a tool reported MISSING
(NaN) is a gap frame too.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from hardware.errors import TrackerError
from hardware.frames import TrackerFrame
from hardware.interfaces import Tracker


def quaternion_to_matrix(q) -> np.ndarray:
    """(qw, qx, qy, qz) -> (3, 3) rotation (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class AuroraTracker(Tracker):
    """NDI Aurora EM tracker.

    Parameters
    ----------
    serial_port : str or None — e.g. ``/dev/ttyUSB0``; None probes the ports.
    romfiles : list of paths or None — tool definition files (Aurora tools usually identify
        themselves; give ROMs for tools that do not).
    rate_hz : nominal update rate (Aurora ~40 Hz), used for the gap bookkeeping.
    ports_to_probe : int. log : see :class:`Tracker`.
    """

    def __init__(self, serial_port: str | None = None, romfiles=None, *, rate_hz: float = 40.0,
                 ports_to_probe: int = 20, tool_names=None, log=None):
        super().__init__(log=log)
        self.serial_port = serial_port
        self.romfiles = [str(p) for p in (romfiles or [])]
        self.rate_hz = rate_hz
        self.ports_to_probe = ports_to_probe
        self.tool_names = list(tool_names or [])
        self._dev = None
        self._last_fn: dict = {}

    def configuration(self) -> dict:
        """The scikit-surgerynditracker configuration dict this adapter passes."""
        cfg = {"tracker type": "aurora", "ports to probe": self.ports_to_probe,
               "use quaternions": True}
        if self.serial_port is not None:
            cfg["serial port"] = self.serial_port
        if self.romfiles:
            cfg["romfiles"] = self.romfiles
        return cfg

    def _open(self) -> None:
        for rom in self.romfiles:
            if not Path(rom).is_file():
                raise TrackerError(f"tool definition (ROM) file not found: {rom}. Give the "
                                   "path of the .rom file NDI supplied with the sensor")
        try:
            from sksurgerynditracker.nditracker import NDITracker
        except ImportError:
            raise TrackerError("NDI trackers need scikit-surgerynditracker: "
                               "pip install 'tacter[ndi]'") from None
        try:
            self._dev = NDITracker(self.configuration())
            self._dev.start_tracking()
        except FileNotFoundError as exc:
            raise TrackerError(f"NDI tool definition missing: {exc}. Check the romfiles "
                               "paths") from None
        except (OSError, IOError) as exc:    # noqa: UP024 - the library raises IOError
            text = str(exc)
            hint = ""
            if "ermission" in text or "dialout" in text or "privilege" in text:
                hint = (" Serial-port permission: add yourself to the port's group "
                        "(Linux: sudo usermod -aG dialout $USER, then log in again).")
            port = self.serial_port or "any probed port"
            raise TrackerError(f"cannot connect to the NDI tracker on {port}: "
                               f"{text.strip()}.{hint}") from None
        except (KeyError, ValueError) as exc:
            raise TrackerError(f"NDI tracker configuration rejected: {exc}") from None

    def _close(self) -> None:
        if self._dev is not None:
            try:
                self._dev.stop_tracking()
            finally:
                self._dev.close()
                self._dev = None

    def _read(self) -> list[TrackerFrame]:
        ports, stamps, numbers, tracking, quality = self._dev.get_frame()
        out = []
        recv = time.monotonic()
        for i, port in enumerate(ports):
            tool = self.tool_names[i] if i < len(self.tool_names) else str(port)
            fn = int(numbers[i])
            last = self._last_fn.get(port)
            if last is not None and fn <= last:
                continue                                 # no new sample for this tool
            if last is not None:
                for k in range(last + 1, fn):
                    out.append(TrackerFrame(math.nan, k, np.full(3, np.nan),
                                            np.full((3, 3), np.nan), math.nan, valid=False,
                                            tool=tool, received=recv))
            self._last_fn[port] = fn
            row = np.asarray(tracking[i], dtype=float).ravel()
            q = float(quality[i]) if quality[i] is not None else math.nan
            if row.size < 7 or not np.all(np.isfinite(row[:7])):
                out.append(TrackerFrame(float(stamps[i]), fn, np.full(3, np.nan),
                                        np.full((3, 3), np.nan), math.nan, valid=False,
                                        tool=tool, received=recv))
                continue
            out.append(TrackerFrame(float(stamps[i]), fn, row[4:7] * 1e-3,
                                    quaternion_to_matrix(row[0:4]), q, valid=True, tool=tool,
                                    received=recv))
        return out
