"""A tracker read over OpenIGTLink, the way labs read an NDI Aurora through PLUS (PlusServer).

PlusServer (or ``tacter rig-emulator --pty``) runs the OpenIGTLink server and streams one
TRANSFORM per tool and sample (device name ``<Tool>To<Reference>``, e.g. ``TipToTracker``),
translation in mm; this tracker is the client::

    with IGTLTracker("127.0.0.1", 18944, device="TipToTracker") as tr:   # waits for data
        frames = tr.read()          # TrackerFrame list: samples since the last read + gaps

* **Time.** ``t`` is the sample time from the message header (OpenIGTLink: seconds since
  1970), mapped onto this host's ``time.monotonic()`` clock; ``received`` is when the message
  arrived (same clock). If the header clock is more than ``max_clock_skew`` s away from this
  host's wall clock (another computer without NTP), the header time cannot be trusted: ``t``
  becomes ``received - latency`` and :attr:`clock` says ``"receipt"`` (logged once).
* **Gaps.** Samples are numbered from the header time at the nominal ``rate_hz``; a jump of
  k > 1 becomes k - 1 explicit gap frames (as the NDI adapter does with NDI's frame number).
  A sample that arrives after its number was reported as a gap (a stale tool, below, on a
  host late to read) still comes out, after the gap, with its own time.
  A TRANSFORM whose status metadata (PLUS: ``TransformStatus``) is not ``OK``, or whose
  matrix is not finite or not a rotation, is a gap frame. A tool that stays silent longer than
  ``stale_after`` gets gap frames up to now at each read (the estimator sees the sensor
  missing, not frozen).
* **Faults.** The receiving thread never dies silently: a dropped link (server gone, garbage
  or an oversize/stalled message; see :mod:`hardware.igtl_link`) or any exception in the
  thread latches a :class:`TrackerFault`, which the next :meth:`read` raises (a ``RigFault``
  too, so a run engine holds the rig). So does a link that sends nothing for ``timeout`` s.
  pyigtl's stderr noise goes to the ``tacter.igtl`` logger.
"""

from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

from hardware.errors import TrackerError, TrackerFault
from hardware.frames import TrackerFrame
from hardware.igtl_link import guarded_client_class, logger
from hardware.interfaces import Tracker

#: Largest |R^T R - I| entry accepted for a TRANSFORM's rotation (float32 on the wire).
ROTATION_TOLERANCE = 1e-3
#: Messages kept between two reads (at 40 Hz: 100 s; the oldest go first).
QUEUE_LENGTH = 4096


class _TrackerClient:
    """Mixin before :class:`hardware.igtl_link.Guarded`: keep every TRANSFORM of the wanted
    devices with its receipt time, latch the first link failure and end the thread there."""

    fault_text = ""
    last_message_wall = math.nan
    ever_connected = False

    def _setup(self, devices) -> None:
        self.devices = frozenset(devices)
        self.queue = collections.deque(maxlen=QUEUE_LENGTH)
        self.queue_lock = threading.Lock()
        self.seen: set = set()

    def _store(self, message) -> None:
        now = time.monotonic()
        self.last_message_wall = now
        self.seen.add(f"{message.message_type} {message.device_name}")
        if message.message_type == "TRANSFORM" and message.device_name in self.devices:
            with self.queue_lock:
                self.queue.append((now, message))

    def take(self) -> list:
        with self.queue_lock:
            out = list(self.queue)
            self.queue.clear()
        return out

    def _connect_once(self) -> bool:
        ok = super()._connect_once()
        if ok and not self.ever_connected:
            self.ever_connected = True
            self.last_message_wall = time.monotonic()
        return ok

    def _on_drop(self, text: str) -> bool:
        self.fault_text = f"link lost ({text})"
        return False

    def _client_thread_function(self):
        try:
            super()._client_thread_function()
        except BaseException as exc:  # noqa: BLE001 - a receiver bug becomes a typed fault
            self.fault_text = f"receiver thread failed ({type(exc).__name__}: {exc})"
            logger.error("OpenIGTLink %s:%s: %s", self.host, self.port, self.fault_text)
        finally:
            self.communication_thread_stopped = True


class IGTLTracker(Tracker):
    """Tip TRANSFORMs from an OpenIGTLink server (PlusServer, the rig emulator) as a Tracker.

    Parameters
    ----------
    host : str — server address (default loopback). port : int — 1..65535 (PLUS: 18944).
    device : str — TRANSFORM device name of the tip sensor (PLUS: ``<Tool>To<Reference>``).
    rate_hz : float, Hz — the server's nominal sample rate (numbering and gap bookkeeping).
    latency : float, s — assumed sample-to-receipt delay when header times cannot be used.
    stale_after : float, s or None — a silent tool gets gap frames after this (default
        3 sample periods).
    timeout : float, s — nothing at all on the link for this long latches a TrackerFault.
    connect_timeout : float, s — ``connect()`` waits this long for the first TRANSFORM.
    max_clock_skew : float, s — largest header-vs-host wall clock difference trusted.
    log : see :class:`Tracker`.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 18944, *,
                 device: str = "TipToTracker", rate_hz: float = 40.0, latency: float = 0.0,
                 stale_after: float | None = None, timeout: float = 1.0,
                 connect_timeout: float = 2.0, max_clock_skew: float = 1.0, log=None):
        super().__init__(log=log)
        try:
            port = int(port)
        except (TypeError, ValueError):
            raise TrackerError(f"OpenIGTLink port must be a number 1..65535, got {port!r}") \
                from None
        if not 0 < port < 65536:
            raise TrackerError(f"OpenIGTLink port must be 1..65535, got {port}")
        if not device:
            raise TrackerError("OpenIGTLink tracker: give the TRANSFORM device name "
                               "(PLUS: <Tool>To<Reference>, e.g. TipToTracker)")
        for name, v in (("rate_hz", rate_hz), ("timeout", timeout),
                        ("connect_timeout", connect_timeout)):
            if not (math.isfinite(v) and v > 0):
                raise TrackerError(f"OpenIGTLink tracker: {name} must be > 0, got {v}")
        self.host, self.port, self.device = str(host), port, str(device)
        self.rate_hz = float(rate_hz)
        self.latency = float(latency)
        self.stale_after = 3.0 / self.rate_hz if stale_after is None else float(stale_after)
        self.timeout = float(timeout)
        self.connect_timeout = float(connect_timeout)
        self.max_clock_skew = float(max_clock_skew)
        self.clock = "header"
        self._client = None
        self._fault: TrackerFault | None = None

    @property
    def where(self) -> str:
        return f"OpenIGTLink {self.host}:{self.port}"

    # -- lifecycle ---------------------------------------------------------------------------
    def _open(self) -> None:
        cls = guarded_client_class(_TrackerClient, error=TrackerError)
        client = cls(host=self.host, port=self.port, start_now=False)
        client._setup([self.device])
        self._client = client
        self._fault = None
        self._k0_time = None         # header time of sample number 0 (host monotonic)
        self._last_k = -1            # highest frame number handed out (sample or gap)
        self._last_sample_k = -1     # highest frame number handed out as a sample
        self.late_samples = 0        # samples that came after their gap was reported
        self._last_sample_wall = math.nan
        self._lag: float | None = None   # running mean of receipt - sample time, s
        self._wall_minus_mono = time.time() - time.monotonic()
        client.start()
        deadline = time.monotonic() + self.connect_timeout
        first = None
        while time.monotonic() < deadline:
            if client.fault_text:
                break
            with client.queue_lock:
                if client.queue:
                    first = client.queue[0]
                    break
            time.sleep(0.005)
        if first is None:
            text = client.fault_text
            seen = ", ".join(sorted(client.seen)) or "nothing"
            self._stop_client()
            if text:
                raise TrackerError(f"{self.where}: {text} while waiting for TRANSFORM "
                                   f"{self.device!r}")
            if not client.ever_connected:
                raise TrackerError(f"cannot connect to the OpenIGTLink server at {self.host}:"
                                   f"{self.port} within {self.connect_timeout:g} s: is "
                                   "PlusServer (or tacter rig-emulator) running on that port?")
            raise TrackerError(f"{self.where} sent no TRANSFORM {self.device!r} within "
                               f"{self.connect_timeout:g} s (received: {seen}); check the "
                               "tool's device name (--tracker-device) and that it is in view")
        recv, msg = first
        skew = float(msg.timestamp) - (recv + self._wall_minus_mono)
        if not (math.isfinite(skew) and abs(skew) <= self.max_clock_skew):
            self.clock = "receipt"
            logger.warning("%s: header clock is %.3g s off this host's clock; using receipt "
                           "time minus %.3g s latency", self.where, skew, self.latency)

    def _stop_client(self) -> None:
        if self._client is not None:
            self._client.communication_thread_stop_requested = True
            self._client.stop() if self._client._started else None
            self._client = None

    def _close(self) -> None:
        self._stop_client()

    # -- reading -----------------------------------------------------------------------------
    def _sample_time(self, recv: float, msg) -> float:
        if self.clock == "header":
            return float(msg.timestamp) - self._wall_minus_mono
        return recv - self.latency

    def _gap(self, k: int, t: float, recv: float) -> TrackerFrame:
        return TrackerFrame(t, k, np.full(3, np.nan), np.full((3, 3), np.nan), math.nan,
                            valid=False, tool=self.device, received=recv)

    def _frame(self, k: int, t: float, recv: float, msg) -> TrackerFrame:
        status = str(getattr(msg, "metadata", {}).get("TransformStatus", "OK")).upper()
        M = np.asarray(msg.matrix, dtype=float)
        R = M[:3, :3]
        ok = (status == "OK" and M.shape == (4, 4) and bool(np.all(np.isfinite(M)))
              and float(np.max(np.abs(R.T @ R - np.eye(3)))) < ROTATION_TOLERANCE
              and np.linalg.det(R) > 0)
        if not ok:
            return self._gap(k, t, recv)
        return TrackerFrame(t, k, M[:3, 3] * 1e-3, R.copy(), math.nan, valid=True,
                            tool=self.device, received=recv)

    def _raise_fault(self, text: str) -> None:
        self._fault = TrackerFault(f"{self.where}, tracker {self.device!r}: {text}; the run "
                                   "holds. Restart the tracker server, then reconnect")
        raise self._fault

    def _read(self) -> list[TrackerFrame]:
        if self._fault is not None:
            raise self._fault
        client = self._client
        out: list[TrackerFrame] = []
        period = 1.0 / self.rate_hz
        for recv, msg in client.take():
            t = self._sample_time(recv, msg)
            if self._k0_time is None:
                self._k0_time = t
            k = int(round((t - self._k0_time) / period))
            if k <= self._last_sample_k:
                continue                     # repeated
            if k <= self._last_k:
                # reported as a gap while it was still on its way (this host was late to
                # read: a loaded machine); the sample is real, so it still goes out (it
                # used to be dropped: with 100 ms ticks, a sixth of the samples)
                self.late_samples += 1
            for j in range(self._last_k + 1, k):
                if self._last_k >= 0:
                    out.append(self._gap(j, self._k0_time + j * period, recv))
            self._last_k = max(self._last_k, k)
            self._last_sample_k = k
            self._last_sample_wall = recv
            self._lag = recv - t if self._lag is None else 0.9 * self._lag + 0.1 * (recv - t)
            out.append(self._frame(k, t, recv, msg))
        now = time.monotonic()
        if client.fault_text:
            self._raise_fault(client.fault_text)
        if now - client.last_message_wall > self.timeout:
            self._raise_fault(f"nothing received for {now - client.last_message_wall:.2f} s "
                              f"(timeout {self.timeout:g} s)")
        if self._k0_time is not None and now - self._last_sample_wall > self.stale_after:
            newest = now - max(0.0, self._lag or 0.0)     # samples still in flight: not gaps
            k_now = int(math.floor((newest - self._k0_time) / period))
            for j in range(self._last_k + 1, k_now + 1):
                out.append(self._gap(j, self._k0_time + j * period, now))
            self._last_k = max(self._last_k, k_now)
        return out

    @property
    def fault(self) -> TrackerFault | None:
        """The latched fault, or None."""
        return self._fault
