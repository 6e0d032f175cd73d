"""Device emulator: a :class:`~hardware.sim_device.SimDevice` served over a file descriptor.

``tacter rig-emulator --pty`` opens a pseudo-terminal (``os.openpty``), prints the path of its
slave side (``PTY /dev/pts/N``) and serves the protocol of ``PROTOCOL.md`` on the master side
in real time, so that :class:`hardware.serial_rig.SerialRig` is exercised byte for byte.

The device clock follows the wall clock (``time.monotonic``); the simulation steps in ``dt``
and streams one FRAME per ``1 / frame_rate`` of device time. When the host does not read, the
pty buffer fills and frames are dropped (counted), never blocking the device loop.

The emulator also serves the rest of the bench (:class:`TrackerServer`, ``--tracker-port``):
the true robot's tip seen by a simulated EM tracker (:class:`~hardware.sim_tracker.
SimulatedTracker`: 40 Hz, noise, latency, dropouts) as an OpenIGTLink server on 127.0.0.1,
PLUS-style: TRANSFORM ``TipToTracker`` in the tracker's own frame (an unknown rigid transform
from the robot base, :func:`tracker_pose`), translation in mm, header timestamp = the sample's
wall-clock time. A second TRANSFORM, ``TrueTipToBase``, carries the noiseless true tip in the
base frame at the same time stamp (every sample, dropouts included), so tests and benchmarks
measure errors against the truth.
"""

from __future__ import annotations

import collections
import errno
import json
import math
import os
import select
import socket
import sys
import time
import tty
from dataclasses import replace
from pathlib import Path

import numpy as np

from hardware import protocol
from hardware.protocol import AckStatus, MsgType, StreamDecoder
from hardware.sim_device import SimDevice
from hardware.sim_tracker import SimulatedTracker, TrackerOptions

#: TRANSFORM device names served by :class:`TrackerServer`.
TIP_DEVICE = "TipToTracker"
TRUTH_DEVICE = "TrueTipToBase"
#: The true tip in the tracker's frame *now* (no noise, no latency, 100 Hz): what a perfect
#: tracker would read. Mapped by a registration it scores a bench run in the registered base
#: frame (``tacter execute/run --truth igtl:HOST:PORT``), registration error included.
TRUTH_NOW_DEVICE = "TrueTipToTracker"
#: Sample period of :data:`TRUTH_NOW_DEVICE`, s.
TRUTH_NOW_PERIOD = 0.01
#: A client whose unsent bytes exceed this is dropped (it stopped reading).
CLIENT_BACKLOG_BYTES = 1 << 20


def _rotation_from_seed(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def tracker_pose(seed: int = 0, path: str | Path | None = None) -> np.ndarray:
    """The hidden tracker <- base transform, (4, 4), translation in m.

    From ``path`` (JSON ``{"tracker_from_base_mm": 4x4}``, a rigid matrix in mm) or else drawn
    from ``seed``: a uniform random rotation and a field-generator offset of 50-250 mm (an
    Aurora's working volume), so a registration has something to find.
    """
    if path is not None:
        from hardware.registration import check_rigid
        try:
            data = json.loads(Path(path).read_text())
            M = np.array(data["tracker_from_base_mm"], dtype=float)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: tracker transform: need JSON with a 4x4 "
                             f"'tracker_from_base_mm' ({type(exc).__name__}: {exc})") from None
        check_rigid(M, f"{path}: tracker_from_base_mm")
        M = M.copy()
        M[:3, 3] *= 1e-3
        return M
    rng = np.random.default_rng([seed, 7219])
    M = np.eye(4)
    M[:3, :3] = _rotation_from_seed(rng)
    d = rng.standard_normal(3)
    M[:3, 3] = d / np.linalg.norm(d) * rng.uniform(0.05, 0.25)
    return M


class _DeviceTruth:
    """What :class:`SimulatedTracker` needs of a rig, from a :class:`SimDevice`: its clock and
    the true tip at a past device time (a 2 s history of the plant state, solved lazily)."""

    connected = True

    def __init__(self, device: SimDevice, history_s: float = 2.0):
        self.d = device
        self._hist: collections.deque = collections.deque(maxlen=int(history_s / device.dt)
                                                          + 1)
        self._cache: dict = {}
        self.record()

    def now(self) -> float:
        return self.d.t

    def record(self) -> None:
        d = self.d
        trans = {d.cfg.axes[i].target: float(d.x[i]) for i in d.translation_axes}
        self._hist.append((d.t, d.T_robot.copy(), trans, d.base_pose()))

    def true_tip_pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        h = self._hist
        k = len(h) - 1
        while k > 0 and h[k][0] > t + 1e-12:
            k -= 1
        key = round(h[k][0] / self.d.dt)
        hit = self._cache.get(key)
        if hit is None:
            _, T, trans, base = h[k]
            hit = self.d.plant.tip_pose(T, trans, base)
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = hit
        return hit[0].copy(), hit[1].copy()


class TrackerServer:
    """OpenIGTLink server on 127.0.0.1 streaming a simulated EM tracker of ``device``.

    Parameters
    ----------
    device : SimDevice — the emulated rig whose true tip is tracked.
    port : int — TCP port on 127.0.0.1 (0: pick a free one; see :attr:`port`).
    tracker_T_base : (4, 4) float, m — tracker <- base (default :func:`tracker_pose` (0)).
    options : TrackerOptions — rate, noise, latency, dropouts (its frame fields are replaced
        by ``tracker_T_base``; distortion off unless set).
    seed : int — the tracker's noise and dropout draws.

    Non-blocking: :meth:`poll` (called by the emulator loop) accepts clients, samples, sends.
    """

    def __init__(self, device: SimDevice, port: int = 0, tracker_T_base=None,
                 options: TrackerOptions | None = None, seed: int = 0):
        import pyigtl

        self._pyigtl = pyigtl
        self.T = np.array(tracker_pose(0) if tracker_T_base is None else tracker_T_base,
                          dtype=float)
        opts = options or TrackerOptions(distortion_rate=0.0)
        opts = replace(opts, tracker_rotation=tuple(map(tuple, self.T[:3, :3])),
                       tracker_translation=tuple(self.T[:3, 3]))
        self.truth = _DeviceTruth(device)
        self.tracker = SimulatedTracker(self.truth, opts, seed=seed, tool=TIP_DEVICE)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind(("127.0.0.1", int(port)))       # loopback only, never 0.0.0.0
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"tracker port {port} on 127.0.0.1: {exc.strerror}") \
                from None
        self.sock.listen(4)
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.clients: list[list] = []           # [socket, bytearray of unsent bytes]
        self.samples_sent = 0
        self._started = False
        self._next_truth_now = -math.inf
        self._killed = False

    def fileno(self) -> int:
        return self.sock.fileno()

    def start(self) -> None:
        self.tracker.connect()
        self._started = True

    def kill(self) -> None:
        """Fail at the next :meth:`poll`, as a tracker server that died (the emulator closes
        it, its clients see the link drop); safe from a signal handler or another thread.
        ``tacter rig-emulator`` does this on SIGUSR1, to rehearse a lost tracker."""
        self._killed = True

    def close(self) -> None:
        for c, _ in self.clients:
            c.close()
        self.clients = []
        self.sock.close()

    def _accept(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            c.setblocking(False)
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients.append([c, bytearray()])

    def _message(self, name: str, p, R, stamp: float) -> bytes:
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = np.asarray(p) * 1e3
        # whole microseconds: pyigtl rounds a fraction within 0.5 ns of 1 s up to 2^32,
        # which does not pack
        stamp = math.floor(stamp * 1e6) / 1e6
        return self._pyigtl.TransformMessage(M, timestamp=stamp, device_name=name).pack()

    def poll(self, wall_minus_dev: float) -> None:
        """Record the device state, accept clients, send every sample now due.
        ``wall_minus_dev``: Unix time minus device time, s (header time stamps)."""
        if self._killed:
            raise ConnectionAbortedError("killed (SIGUSR1 or kill())")
        if not self._started:
            self.start()
        self.truth.record()
        self._accept()
        frames = self.tracker.read()
        out = bytearray()
        if frames:
            for f in frames:
                stamp = f.t + wall_minus_dev
                if not (math.isfinite(stamp) and 0 <= stamp < 2 ** 32):
                    raise ValueError(f"sample time {f.t!r} s + clock offset "
                                     f"{wall_minus_dev!r} s is no OpenIGTLink time stamp")
                if f.valid:
                    out += self._message(TIP_DEVICE, f.position, f.rotation, stamp)
                p, R = self.truth.true_tip_pose(f.t)
                out += self._message(TRUTH_DEVICE, p, R, stamp)
            self.samples_sent += len(frames)
        t_dev = self.truth.now()
        if self.clients and t_dev >= self._next_truth_now:
            self._next_truth_now = (max(self._next_truth_now, t_dev - TRUTH_NOW_PERIOD)
                                    + TRUTH_NOW_PERIOD)
            p, R = self.truth.true_tip_pose(t_dev)
            out += self._message(TRUTH_NOW_DEVICE, self.T[:3, :3] @ p + self.T[:3, 3],
                                 self.T[:3, :3] @ R, t_dev + wall_minus_dev)
        if out:
            for cl in self.clients:
                cl[1] += out
        alive = []
        for c, buf in self.clients:
            try:
                while buf:
                    n = c.send(buf)
                    del buf[:n]
                # discard what a client sends (PLUS clients may send STATUS/GET_ messages)
                while c.recv(65536):
                    pass
                c.close()                       # orderly shutdown by the client
                continue
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:
                c.close()
                continue
            if len(buf) > CLIENT_BACKLOG_BYTES:
                c.close()
                continue
            alive.append([c, buf])
        self.clients = alive


def open_pty() -> tuple[int, int, str]:
    """(master fd, slave fd, slave path), slave in raw mode (no echo, no line editing)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class DeviceEmulator:
    """Serve ``device`` on ``fd`` (non-blocking, e.g. a pty master).

    Parameters
    ----------
    device : SimDevice — its ``heartbeat_timeout`` is the host watchdog (200 ms default here).
    fd : int — read/write file descriptor.
    frame_rate : Hz of FRAME streaming (default the rig file's, 1 kHz).
    tracker : TrackerServer or None — the bench's EM tracker, served from the same loop.
    max_catch_up : steps run in one go when the loop fell behind (then the lost time is
        dropped: the device clock falls behind the wall clock). Kept well under the host
        watchdog less the heartbeat period (200 - 50 ms): heartbeats read before a catch-up
        count at the device time it starts from, so a longer catch-up would trip the watchdog
        on a host that sent every heartbeat.
    service_period : s of wall time between link services (read host bytes, write queued
        ones) during a catch-up.
    """

    def __init__(self, device: SimDevice, fd: int, *, frame_rate: float | None = None,
                 max_catch_up: int = 50, tracker: TrackerServer | None = None,
                 service_period: float = 0.005):
        self.device = device
        self.tracker = tracker
        if device.heartbeat_timeout is None:
            device.heartbeat_timeout = device.cfg.safety.heartbeat_timeout
        self.fd = fd
        self.frame_rate = frame_rate or device.cfg.frame_rate
        self.decoder = StreamDecoder()
        self.seq = 0
        self.streaming = False
        self.frames_sent = 0
        self.frames_dropped = 0
        self.max_catch_up = max_catch_up
        self.service_period = service_period
        self._out = bytearray()
        self.last_host_wall = None
        self.host_seq: int | None = None    # seq of the last accepted host packet
        self.stale_seq = 0                  # replayed / out-of-order host packets refused

    def _send(self, msg) -> None:
        self._out += protocol.encode(msg, self.seq)
        self.seq = (self.seq + 1) & 0xFFFF

    def _flush(self) -> bool:
        """Write what is queued; True if everything went out."""
        while self._out:
            try:
                n = os.write(self.fd, self._out)
            except BlockingIOError:
                return False
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    return False
                raise
            del self._out[:n]
        return True

    def _fresh(self, seq: int) -> bool:
        """True if ``seq`` is newer than the last accepted host packet (serial-number
        arithmetic mod 2^16: 1 <= seq - last < 32768), so replays and reordering are refused."""
        if self.host_seq is None:
            return True
        return 1 <= (seq - self.host_seq) % 65536 < 32768

    def handle(self, seq: int, msg) -> None:
        """Apply one host message to the device (PROTOCOL.md, sections 2 and 3)."""
        d = self.device
        t = msg.TYPE
        self.last_host_wall = time.monotonic()
        if t == MsgType.HELLO:
            # A new session starts clean: what was queued for a host that went away (FRAMEs,
            # the HOST_WATCHDOG fault of the gap between sessions) is dropped, as a USB
            # device's transmit buffer is when the port closes; the new host would otherwise
            # read a fault of the gap and hold at once. The 0x00 ends a packet the last write
            # may have cut in two (the host skips empty packets): without it the tail of that
            # packet would swallow the VERSION.
            self._out[:] = b"\x00"
            v = d.hello(msg.proto_major, msg.heartbeat_timeout_ms, msg.frame_rate_hz)
            if msg.proto_major == protocol.PROTOCOL_MAJOR:
                self.streaming = True
                self.frame_rate = float(v.frame_rate_hz)
                self.host_seq = seq                 # a new session starts its own count
            self._send(protocol.Version(v.proto_major, v.proto_minor, v.fw_major, v.fw_minor,
                                        v.fw_patch, v.n_axes, v.n_sensors, v.frame_rate_hz,
                                        v.heartbeat_timeout_ms, "tacter-emu"))
            return
        if t in (MsgType.STOP, MsgType.ESTOP):
            pass                                    # stopping is always safe: never refused
        elif not self._fresh(seq):
            self.stale_seq += 1
            if t in (MsgType.SETPOINT, MsgType.CLEAR):
                d._fault(protocol.FaultCode.COMMAND_REJECTED, protocol.Severity.WARNING,
                         value=seq, text=f"stale seq {seq} refused")
                cid = msg.command_id if t == MsgType.SETPOINT else 0
                self._send(protocol.Ack(int(t), seq, int(AckStatus.STALE_SEQ), cid))
            return                                  # a stale HEARTBEAT does not re-arm
        if self._fresh(seq):
            self.host_seq = seq
        d.host_seen()
        if t == MsgType.SETPOINT:
            st = d.setpoint(msg.command_id, msg.modes, msg.values)
            self._send(protocol.Ack(int(t), seq, int(st), msg.command_id))
        elif t == MsgType.STOP:
            self._send(protocol.Ack(int(t), seq, int(d.stop())))
        elif t == MsgType.ESTOP:
            self._send(protocol.Ack(int(t), seq, int(d.estop(msg.reason))))
        elif t == MsgType.CLEAR:
            self._send(protocol.Ack(int(t), seq, int(d.clear(msg.mask))))
        elif t == MsgType.HEARTBEAT:
            pass
        else:                                   # device-to-host types sent to the device
            self._send(protocol.Ack(int(t), seq, int(AckStatus.BAD_REQUEST)))

    def _read_host(self) -> None:
        """Apply whatever the host sent (non-blocking)."""
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno != errno.EIO:       # EIO: no process has the slave open
                raise
            return
        if data:
            for seq, msg in self.decoder.feed(data):
                self.handle(seq, msg)

    def serve(self, duration: float | None = None, stop=None, idle_exit: float | None = None):
        """Run until ``duration`` s passed, ``stop.is_set()``, or no host byte for
        ``idle_exit`` s after the first one. Returns the number of frames sent."""
        d = self.device
        wall0 = time.monotonic()
        dev0 = d.t
        frame_period = 1.0 / self.frame_rate
        next_frame = d.t
        while True:
            now = time.monotonic()
            if duration is not None and now - wall0 >= duration:
                break
            if stop is not None and stop.is_set():
                break
            if (idle_exit is not None and self.last_host_wall is not None
                    and now - self.last_host_wall > idle_exit):
                break
            self._read_host()
            frame_period = 1.0 / self.frame_rate
            # advance the simulation to the wall clock
            target = dev0 + (now - wall0)
            steps = 0
            served = time.monotonic()
            while d.t + d.dt <= target + 1e-9 and steps < self.max_catch_up:
                if time.monotonic() - served >= self.service_period:
                    # catching up takes wall time too: keep the link served meanwhile (as
                    # firmware does in its interrupts), else the host sees no FRAME and the
                    # device no heartbeat for the whole catch-up
                    self._flush()
                    self._read_host()
                    frame_period = 1.0 / self.frame_rate
                    served = time.monotonic()
                d.step()
                steps += 1
                for f in d.pop_faults():
                    self._send(f)
                if self.streaming and d.t + 1e-9 >= next_frame:
                    next_frame += frame_period
                    if next_frame < d.t:
                        next_frame = d.t + frame_period
                    if len(self._out) < 16384:
                        self._send(d.frame())
                        self.frames_sent += 1
                    else:
                        self.frames_dropped += 1
                        d.frame_seq = (d.frame_seq + 1) & 0xFFFFFFFF
            if d.t + d.dt <= target and steps >= self.max_catch_up:
                dev0 -= target - d.t            # fell too far behind: drop the lost time
            if self.tracker is not None:
                try:
                    self.tracker.poll(time.time() - (dev0 + time.monotonic() - wall0))
                except Exception as exc:  # noqa: BLE001 - the rig keeps running; clients
                    # see the link drop (a TrackerFault on the host)
                    print(f"tracker server stopped: {type(exc).__name__}: {exc}",
                          file=sys.stderr, flush=True)
                    self.tracker.close()
                    self.tracker = None
            self._flush()
            # wait for input or the next step
            wait = max(0.0, (d.t + d.dt) - (dev0 + time.monotonic() - wall0))
            try:
                select.select([self.fd], [], [], min(wait, 0.005))
            except (OSError, ValueError):
                break
        self._flush()
        return self.frames_sent


def serve_pty(device: SimDevice, *, duration: float | None = None, idle_exit: float | None =
              None, frame_rate: float | None = None, announce=print, link: str | None = None,
              tracker: TrackerServer | None = None):
    """Open a pty, announce its path (``PTY <path>``, then ``IGTL 127.0.0.1:<port>`` when a
    tracker is served), serve until done. Returns frames sent."""
    master, slave, path = open_pty()
    try:
        if link:
            if os.path.lexists(link):
                os.unlink(link)
            os.symlink(path, link)
        announce(f"PTY {path}")
        if tracker is not None:
            announce(f"IGTL 127.0.0.1:{tracker.port}")
        emu = DeviceEmulator(device, master, frame_rate=frame_rate, tracker=tracker)
        return emu.serve(duration=duration, idle_exit=idle_exit)
    finally:
        if tracker is not None:
            tracker.close()
        if link and os.path.islink(link):
            os.unlink(link)
        os.close(master)
        os.close(slave)


class EmulatorTruth:
    """The emulator's true tip (``TrueTipToBase``), for tests and benchmarks.

    ``truth`` : a connected :class:`hardware.igtl_tracker.IGTLTracker` on ``TRUTH_DEVICE``;
    ``frame`` : (4, 4) m applied to the truth (e.g. the inverse of the truth file's
    ``base_from_robot_base`` to score in a registered robot-base frame), default identity.
    :meth:`attach` gives a rig a ``true_tip_pose()`` so a run engine scores against it.
    """

    def __init__(self, truth, frame=None):
        self.truth = truth
        self.M = np.eye(4) if frame is None else np.asarray(frame, dtype=float)
        self._last = None

    def pose(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Newest true tip (position (3,) m, rotation (3, 3)); ``t`` is ignored (newest)."""
        for f in self.truth.read():
            if f.valid:
                self._last = f
        if self._last is None:
            raise RuntimeError("no TrueTipToBase sample yet")
        R, p = self.M[:3, :3], self.M[:3, 3]
        return R @ self._last.position + p, R @ self._last.rotation

    def attach(self, rig):
        """Give ``rig`` a ``true_tip_pose`` (instance attribute). Returns the rig."""
        rig.true_tip_pose = self.pose
        return rig
