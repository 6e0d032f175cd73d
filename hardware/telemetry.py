"""Crash-safe telemetry of rig sessions: mcap logs of frames, commands, events, tracker samples.

Every message is JSON (SI units, see the ``to_dict`` of :mod:`hardware.frames`) on one of
four topics: ``/rig/frame``, ``/rig/command``, ``/rig/event``, ``/tracker/frame``. Log time is
the host's wall clock (ns); publish time is the rig clock (ns).

Crash safety: mcap's default chunking keeps up to a chunk (1 MiB) in memory and a killed process
loses it; :class:`TelemetryRecorder` calls ``Writer.flush()`` (which closes the chunk and writes
it through) every ``flush_period`` (0.5 s), so a SIGKILL loses at most the last 0.5 s. The
reader (:func:`read_log`) reads a log without its summary and stops cleanly at a torn tail.

Damage inside a log (a bad disk block, a copy gone wrong) costs only the chunk it hits: the
reader walks the top-level records itself, checks each chunk's CRC, skips a damaged chunk,
counts the messages it held (from the message index the writer puts after every chunk) and
re-synchronises on the next intact chunk when a record header itself is garbled.
:func:`summarize` (``tacter log show``) reports the damaged chunks and the lost messages.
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
    damaged: list = field(default_factory=list)     # one line per skipped chunk or record
    lost_messages: int = 0      # messages in skipped chunks (from their message indexes)
    lost_by_kind: dict = field(default_factory=dict)  # topic kind -> messages lost
    lost_unknown: int = 0       # skipped chunks whose message count is unknown (no index)


_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x02, 0x06, 0x07
_OP_MAX = 0x0F                  # highest opcode of the mcap 1.0 spec (DataEnd)


def _u64(b: bytes, at: int) -> int:
    return int.from_bytes(b[at:at + 8], "little")


#: An empty Footer record and the closing magic: ends the stream after one parsed record.
_END = bytes([_OP_FOOTER]) + (20).to_bytes(8, "little") + bytes(20) + _MAGIC


def _parse_one(record: bytes) -> list:
    """Records inside one top-level record (a chunk's messages); raises if it is damaged."""
    from mcap.stream_reader import StreamReader

    out = list(StreamReader(io.BytesIO(record + _END), skip_magic=True,
                            validate_crcs=True).records)
    return out[:-1]                  # without the closing Footer


def _resync(data: bytes, start: int) -> int | None:
    """Offset of the next intact chunk record at or after ``start`` (None: there is none)."""
    q = data.find(bytes([_OP_CHUNK]), start)
    while q != -1:
        end = q + 9 + _u64(data, q + 1)
        if q + 9 <= len(data) and end <= len(data):
            try:
                _parse_one(data[q:end])
                return q
            except Exception:  # noqa: BLE001 - not a chunk boundary
                pass
        q = data.find(bytes([_OP_CHUNK]), q + 1)
    return None


def _lost_after(data: bytes, pos: int, lost_on: dict) -> int | None:
    """Messages listed by the message indexes right after a chunk, added per channel id to
    ``lost_on`` (None: the writer wrote no index)."""
    n, seen = 0, False
    while pos + 9 <= len(data) and data[pos] == _OP_MESSAGE_INDEX:
        end = pos + 9 + _u64(data, pos + 1)
        if end > len(data) or end - pos < 15:
            break
        seen = True
        channel = int.from_bytes(data[pos + 9:pos + 11], "little")
        count = int.from_bytes(data[pos + 11:pos + 15], "little") // 16
        n += count
        lost_on[channel] = lost_on.get(channel, 0) + count
        pos = end
    return n if seen else None


def _scan(data: bytes, log: Log, lost_on: dict) -> list:
    """Walk the top-level records after the magic; returns the intact inner records and notes
    damage, torn tail and the footer in ``log``."""
    out, pos = [], 8
    while pos < len(data):
        if pos + 9 > len(data):
            log.torn = f"log ends inside a record header at byte {pos}"
            break
        op, end = data[pos], pos + 9 + _u64(data, pos + 1)
        if not 1 <= op <= _OP_MAX or end > len(data):
            nxt = _resync(data, pos + 1)
            if nxt is None:             # a torn tail (the writer was killed mid-record)
                log.torn = (f"record at byte {pos} runs past the end of the file"
                            if 1 <= op <= _OP_MAX else f"unreadable record at byte {pos}")
                break
            log.damaged.append(f"bytes {pos}-{nxt}: garbled record header, skipped to the "
                               "next intact chunk")
            log.lost_unknown += 1
            pos = nxt
            continue
        if op == _OP_FOOTER:
            log.complete = True
            break
        try:
            out.extend(_parse_one(data[pos:end]))
        except Exception as exc:  # noqa: BLE001 - a damaged record is skipped, not fatal
            what = "chunk" if op == _OP_CHUNK else f"record (opcode 0x{op:02x})"
            why = " ".join(f"{type(exc).__name__}: {exc}".split())[:100]
            log.damaged.append(f"byte {pos}: damaged {what} skipped ({why})")
            if op == _OP_CHUNK:
                n = _lost_after(data, end, lost_on)
                if n is None:
                    log.lost_unknown += 1
                else:
                    log.lost_messages += n
        pos = end
    return out


def read_log(path: str | Path) -> Log:
    """Read every intact message of an mcap log, also one whose writer was killed or whose
    middle is damaged (damaged chunks are skipped and counted in ``damaged`` /
    ``lost_messages``)."""
    from mcap.records import Channel, Message, Metadata

    path = Path(path)
    if not path.is_file():
        raise TelemetryError(f"{path}: no such log file")
    log = Log(path)
    data = path.read_bytes()
    if len(data) < 8:
        raise TelemetryError(f"{path}: not an mcap log ({len(data)} bytes)")
    if data[:8] != _MAGIC:
        raise TelemetryError(f"{path}: not an mcap log (no mcap magic at the start)")
    lost_on: dict = {}   # channel id -> messages in skipped chunks
    records = _scan(data, log, lost_on)
    # messages are classified after the scan: a channel record may come later (the summary
    # repeats them), e.g. when the damaged chunk is the first one
    topic_of = {r.id: r.topic for r in records if isinstance(r, Channel)}
    for r in records:
        if isinstance(r, Metadata):
            log.metadata.update(r.metadata)
    kind_of = {v: k for k, v in TOPICS.items()}
    lists = {"frame": log.frames, "command": log.commands, "event": log.events,
             "tracker": log.tracker}
    messages = [r for r in records if isinstance(r, Message)]
    orphans = 0
    for rec in messages:
        if rec.channel_id not in topic_of:
            orphans += 1
            continue
        kind = kind_of.get(topic_of[rec.channel_id])
        if kind is None:
            continue
        try:
            lists[kind].append(json.loads(rec.data))
        except ValueError:
            continue
        log.log_times[kind].append(rec.log_time * 1e-9)
    for channel, count in lost_on.items():
        kind = kind_of.get(topic_of.get(channel, ""), f"channel {channel}")
        log.lost_by_kind[kind] = log.lost_by_kind.get(kind, 0) + count
    if orphans:
        log.damaged.append(f"{orphans} messages on channels whose definition was lost")
        log.lost_messages += orphans
        log.lost_by_kind["unknown channel"] = orphans
    if not topic_of and not messages and (log.torn or log.damaged):
        raise TelemetryError(f"{path}: not a readable mcap log "
                             f"({log.torn or log.damaged[0]})")
    return log


def summarize(log: Log) -> str:
    """A few lines for a person: duration, rates, commands, events by code, tension ranges."""
    lines = [f"log {log.path}" + ("" if log.complete else
                                  f"  (no summary: writer did not close; {log.torn or 'cut'})")]
    if log.metadata:
        lines.append("  " + ", ".join(f"{k}={v}" for k, v in sorted(log.metadata.items())))
    if log.damaged:
        lost = f"{log.lost_messages} messages lost"
        if log.lost_by_kind:
            lost += " (" + ", ".join(f"{k} {n}" for k, n in sorted(log.lost_by_kind.items())) + ")"
        if log.lost_unknown:
            lost += f", and {log.lost_unknown} damaged part(s) whose message count is unknown"
        lines.append(f"  DAMAGED  {len(log.damaged)} part(s) of the log skipped, {lost}:")
        lines.extend(f"    {d}" for d in log.damaged[:10])
        if len(log.damaged) > 10:
            lines.append(f"    ... {len(log.damaged) - 10} more")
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
        # why the rig held: every fault (or estop) after the first ten, the last ten of them
        late = [e for e in log.events[10:] if e["severity"] in ("FAULT", "ESTOP")]
        for e in late[-10:]:
            lines.append(f"    t={e['t']:.3f} s {e['code']} {e['severity']}: {e['message']}")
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
    """PNG traces against rig time, events marked: linear axes (mm), angular axes
    (``base_roll``, ``*_rotation``: degrees, their own axes) and tensions (mN when every
    tension stays below 1 N, else N)."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not log.frames:
        return []
    t = [f["t"] for f in log.frames]
    names = list(log.frames[0]["axes"])
    angular = [i for i, a in enumerate(names) if a == "base_roll" or a.endswith("_rotation")]
    linear = [i for i in range(len(names)) if i not in angular]
    fig, axs = plt.subplots(3 if angular else 2, 1, sharex=True,
                            figsize=(9, 8 if angular else 6))
    ax1, ax2 = axs[0], axs[-1]
    for i in linear:
        ax1.plot(t, [f["positions"][i] * 1e3 for f in log.frames], label=names[i])
    if angular:
        for i in angular:
            axs[1].plot(t, [math.degrees(f["positions"][i]) for f in log.frames],
                        label=names[i])
        axs[1].set_ylabel("angle (deg)")
        axs[1].legend(fontsize=8)
    tens = [[f["tensions"][k] for f in log.frames]
            for k in range(len(log.frames[0]["sensor_axes"]))]
    small = all(abs(x) < 1.0 for row in tens for x in row)
    scale, unit = (1e3, "mN") if small else (1.0, "N")
    for k, a in enumerate(log.frames[0]["sensor_axes"]):
        ax2.plot(t, [x * scale for x in tens[k]], label=a)
    for e in log.events:
        for ax in axs:
            ax.axvline(e["t"], color="red", alpha=0.3, lw=0.8)
    ax1.set_ylabel("position (mm)")
    ax2.set_ylabel(f"tension ({unit})")
    ax2.set_xlabel("rig time (s)")
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=8)
    ax1.set_title(f"{log.path.name}: {len(log.frames)} frames, {len(log.events)} events")
    fig.tight_layout()
    p = out / f"{log.path.stem}_traces.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return [p]
