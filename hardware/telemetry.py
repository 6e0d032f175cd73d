"""Crash-safe telemetry of rig sessions: mcap logs of frames, commands, events, tracker samples.

Every message is JSON (SI units, see the ``to_dict`` of :mod:`hardware.frames`) on one of
four topics: ``/rig/frame``, ``/rig/command``, ``/rig/event``, ``/tracker/frame``. Log time is
the host's wall clock (ns); publish time is the rig clock (ns).

Crash safety: mcap's default chunking keeps up to a chunk (1 MiB) in memory and a killed process
loses it; :class:`TelemetryRecorder` calls ``Writer.flush()`` (which closes the chunk and writes
it through) every ``flush_period`` (0.5 s), so a SIGKILL loses at most the last 0.5 s. The
reader (:func:`read_log`) reads a log without its summary and stops cleanly at a torn tail.
"""

from __future__ import annotations

import csv
import io
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from hardware.errors import TelemetryError

TOPICS = {"frame": "/rig/frame", "command": "/rig/command", "event": "/rig/event",
          "tracker": "/tracker/frame"}
_SCHEMA = json.dumps({"type": "object"}).encode()


class TelemetryRecorder:
    """Write an mcap log; thread-safe; flushed every ``flush_period`` seconds.

    Parameters
    ----------
    path : str or Path — created (parent folders too), overwritten.
    flush_period : s between flushes (<= 1 s keeps the crash-safety promise).
    """

    def __init__(self, path: str | Path, flush_period: float = 0.5):
        from mcap.writer import CompressionType, Writer

        if not 0 < flush_period <= 1.0:
            raise ValueError("flush_period must be in (0, 1] s")
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "wb")  # closed in close()
        except OSError as exc:
            raise TelemetryError(f"{self.path}: cannot create the log: {exc.strerror}") from None
        self._w = Writer(self._fh, compression=CompressionType.NONE, chunk_size=256 * 1024)
        self._w.start(profile="", library="tacter")
        sid = self._w.register_schema("tacter.json", "jsonschema", _SCHEMA)
        self._ch = {k: self._w.register_channel(topic, "json", sid) for k, topic in TOPICS.items()}
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self._lock = threading.Lock()
        self._closed = False
        self.counts = dict.fromkeys(TOPICS, 0)

    def _add(self, kind: str, t: float, payload: dict) -> None:
        data = json.dumps(payload, separators=(",", ":")).encode()
        with self._lock:
            if self._closed:
                return
            now_ns = time.time_ns()
            pub = int(t * 1e9) if math.isfinite(t) and t >= 0 else now_ns
            self._w.add_message(self._ch[kind], log_time=now_ns, data=data, publish_time=pub,
                                sequence=self.counts[kind])
            self.counts[kind] += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_period:
                self._w.flush()
                self._last_flush = now

    def frame(self, f) -> None:
        self._add("frame", f.t, f.to_dict())

    def command(self, c) -> None:
        self._add("command", c.t, c.to_dict())

    def event(self, e) -> None:
        self._add("event", e.t, e.to_dict())

    def tracker(self, f) -> None:
        self._add("tracker", f.t, f.to_dict())

    def metadata(self, values: dict[str, str]) -> None:
        with self._lock:
            if not self._closed:
                self._w.add_metadata("tacter", {k: str(v) for k, v in values.items()})

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                self._w.flush()
                self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary and close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._w.finish()
            finally:
                self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class Log:
    """A log read back: lists of JSON dicts per topic, plus each message's host log time (s)."""

    path: Path
    frames: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    events: list = field(default_factory=list)
    tracker: list = field(default_factory=list)
    log_times: dict = field(default_factory=lambda: {k: [] for k in TOPICS})
    metadata: dict = field(default_factory=dict)
    complete: bool = False      # the summary (footer) was there: the recorder closed cleanly
    torn: str = ""              # why reading stopped early, if it did


def read_log(path: str | Path) -> Log:
    """Read every intact message of an mcap log, also one whose writer was killed."""
    from mcap.records import Channel, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    path = Path(path)
    if not path.is_file():
        raise TelemetryError(f"{path}: no such log file")
    log = Log(path)
    topic_of = {}
    kind_of = {v: k for k, v in TOPICS.items()}
    lists = {"frame": log.frames, "command": log.commands, "event": log.events,
             "tracker": log.tracker}
    data = path.read_bytes()
    try:
        for rec in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            if isinstance(rec, Channel):
                topic_of[rec.id] = rec.topic
            elif isinstance(rec, Message):
                kind = kind_of.get(topic_of.get(rec.channel_id, ""))
                if kind is None:
                    continue
                try:
                    lists[kind].append(json.loads(rec.data))
                except ValueError:
                    continue
                log.log_times[kind].append(rec.log_time * 1e-9)
            elif isinstance(rec, Metadata):
                log.metadata.update(rec.metadata)
            elif isinstance(rec, Footer):
                log.complete = True
    except Exception as exc:   # noqa: BLE001 - a torn tail after a crash ends the log
        if len(data) < 8:
            raise TelemetryError(f"{path}: not an mcap log ({len(data)} bytes)") from None
        log.torn = f"{type(exc).__name__}: {exc}"
        if not log.frames and not log.commands and not log.events and not log.tracker \
                and not topic_of:
            raise TelemetryError(f"{path}: not a readable mcap log ({log.torn})") from None
    return log


def summarize(log: Log) -> str:
    """A few lines for a person: duration, rates, commands, events by code, tension ranges."""
    lines = [f"log {log.path}" + ("" if log.complete else
                                  f"  (no summary: writer did not close; {log.torn or 'cut'})")]
    if log.metadata:
        lines.append("  " + ", ".join(f"{k}={v}" for k, v in sorted(log.metadata.items())))
    fr = log.frames
    if fr:
        t0, t1 = fr[0]["t"], fr[-1]["t"]
        dur = t1 - t0
        rate = (len(fr) - 1) / dur if dur > 0 else float("nan")
        seqs = [f["seq"] for f in fr]
        lost = (max(seqs) - min(seqs) + 1) - len(set(seqs))
        lines.append(f"  frames   {len(fr)} over {dur:.3f} s of rig time ({rate:.1f} Hz), "
                     f"{lost} missing by frame number")
        axes = fr[0]["axes"]
        for i, a in enumerate(axes):
            xs = [f["positions"][i] for f in fr]
            lines.append(f"    {a:<18s} position {min(xs) * 1e3:8.3f} .. {max(xs) * 1e3:8.3f} mm")
        for k, a in enumerate(fr[0]["sensor_axes"]):
            ts = [f["tensions"][k] for f in fr]
            lines.append(f"    {a:<18s} tension  {min(ts):8.3f} .. {max(ts):8.3f} N")
    else:
        lines.append("  frames   none")
    kinds = {}
    for c in log.commands:
        kinds[c["kind"]] = kinds.get(c["kind"], 0) + 1
    lines.append(f"  commands {len(log.commands)}" +
                 (" (" + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())) + ")"
                  if kinds else ""))
    codes = {}
    for e in log.events:
        key = f"{e['code']}/{e['severity']}"
        codes[key] = codes.get(key, 0) + 1
    lines.append(f"  events   {len(log.events)}" +
                 (" (" + ", ".join(f"{k} x{n}" for k, n in sorted(codes.items())) + ")"
                  if codes else ""))
    for e in log.events[:10]:
        lines.append(f"    t={e['t']:.3f} s {e['code']} {e['severity']}: {e['message']}")
    if len(log.events) > 10:
        lines.append(f"    ... {len(log.events) - 10} more")
    if log.tracker:
        valid = sum(1 for f in log.tracker if f["valid"])
        lines.append(f"  tracker  {len(log.tracker)} samples, {len(log.tracker) - valid} gaps")
    return "\n".join(lines)


def export_csv(log: Log, out_dir: str | Path) -> list[Path]:
    """Write frames.csv, commands.csv, events.csv, tracker.csv (SI; mm nowhere) to out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def write(name, header, rows):
        p = out / name
        with open(p, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(rows)
        written.append(p)

    if log.frames:
        axes, sens = log.frames[0]["axes"], log.frames[0]["sensor_axes"]
        header = (["t_s", "seq", "state", "limit_flags", "fault_flags", "command_id"]
                  + [f"counts_{a}" for a in axes] + [f"position_{a}_m" for a in axes]
                  + [f"signal_{a}_v" for a in sens] + [f"tension_{a}_n" for a in sens])
        write("frames.csv", header,
              ([f["t"], f["seq"], f["state"], f["limit_flags"], f["fault_flags"],
                f["command_id"], *f["counts"], *f["positions"], *f["signals"],
                *f["tensions"]] for f in log.frames))
    write("commands.csv", ["t_s", "command_id", "kind", "axes", "modes", "values_si",
                           "requested_si"],
          ([c["t"], c["command_id"], c["kind"], " ".join(c["axes"]),
            " ".join(map(str, c["modes"])), " ".join(map(str, c["values"])),
            " ".join(map(str, c["requested"]))] for c in log.commands))
    write("events.csv", ["t_s", "code", "severity", "axis", "value_si", "limit_si", "source",
                         "message"],
          ([e["t"], e["code"], e["severity"], e["axis"] or "", e["value"], e["limit"],
            e["source"], e["message"]] for e in log.events))
    if log.tracker:
        write("tracker.csv", ["t_s", "frame_number", "valid", "x_m", "y_m", "z_m", "quality"],
              ([f["t"], f["frame_number"], int(f["valid"]), *f["position"], f["quality"]]
               for f in log.tracker))
    return written


def plot_traces(log: Log, out_dir: str | Path) -> list[Path]:
    """PNG traces: positions (mm) and tensions (N) against rig time, events marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not log.frames:
        return []
    t = [f["t"] for f in log.frames]
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for i, a in enumerate(log.frames[0]["axes"]):
        ax1.plot(t, [f["positions"][i] * 1e3 for f in log.frames], label=a)
    for k, a in enumerate(log.frames[0]["sensor_axes"]):
        ax2.plot(t, [f["tensions"][k] for f in log.frames], label=a)
    for e in log.events:
        for ax in (ax1, ax2):
            ax.axvline(e["t"], color="red", alpha=0.3, lw=0.8)
    ax1.set_ylabel("position (mm)")
    ax2.set_ylabel("tension (N)")
    ax2.set_xlabel("rig time (s)")
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=8)
    ax1.set_title(f"{log.path.name}: {len(log.frames)} frames, {len(log.events)} events")
    fig.tight_layout()
    p = out / f"{log.path.stem}_traces.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return [p]
