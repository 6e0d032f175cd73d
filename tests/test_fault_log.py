"""Telemetry corruption (issue 19, finding 7): a damaged mcap chunk costs only its own
messages; the loss is counted and shown by ``tacter log show``."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.errors import TelemetryError
from hardware.frames import RigFrame
from hardware.telemetry import TelemetryRecorder, read_log
from tacter_ctrl.cli.main import main

CHUNKS, PER_CHUNK = 8, 50


def _frame(n: int) -> RigFrame:
    return RigFrame(t=n * 1e-3, seq=n, axes=("outer",), counts=np.array([n]),
                    positions=np.array([n * 1e-6]), signals=np.zeros(1), forces=np.zeros(1),
                    tensions=np.zeros(1), sensor_axes=("outer",))


@pytest.fixture(scope="module")
def log_bytes(tmp_path_factory):
    """A closed log of CHUNKS flushed chunks of PER_CHUNK frames, and its chunk offsets."""
    p = tmp_path_factory.mktemp("log") / "session.mcap"
    with TelemetryRecorder(p) as rec:
        n = 0
        for _ in range(CHUNKS):
            for _ in range(PER_CHUNK):
                n += 1
                rec.frame(_frame(n))
            rec.flush()
    data = p.read_bytes()
    offsets, i = [], 8
    while i + 9 <= len(data) and data[i] != 0x0F:          # up to DataEnd
        if data[i] == 0x06:
            offsets.append(i)
        i += 9 + int.from_bytes(data[i + 1:i + 9], "little")
    assert len(offsets) == CHUNKS
    return data, offsets


def test_each_damaged_chunk_costs_only_its_frames(log_bytes, tmp_path):
    data, offsets = log_bytes
    total = CHUNKS * PER_CHUNK
    for k, off in enumerate(offsets):
        bad = bytearray(data)
        bad[off + 80:off + 300] = bytes(range(220))          # inside the chunk's records
        p = tmp_path / f"bad{k}.mcap"
        p.write_bytes(bytes(bad))
        log = read_log(p)
        seqs = [f["seq"] for f in log.frames]
        # (the first chunk also holds the channel records: the summary's copies stand in)
        lost_seq = set(range(k * PER_CHUNK + 1, (k + 1) * PER_CHUNK + 1))
        assert seqs == [s for s in range(1, total + 1) if s not in lost_seq], k
        assert log.lost_messages == PER_CHUNK and log.lost_by_kind == {"frame": PER_CHUNK}
        assert len(log.damaged) == 1 and log.complete


def test_garbled_record_header_resyncs_on_the_next_chunk(log_bytes, tmp_path):
    data, offsets = log_bytes
    bad = bytearray(data)
    bad[offsets[3] + 1:offsets[3] + 9] = (2**62).to_bytes(8, "little")   # absurd length
    p = tmp_path / "resync.mcap"
    p.write_bytes(bytes(bad))
    log = read_log(p)
    seqs = [f["seq"] for f in log.frames]
    assert seqs == [s for s in range(1, CHUNKS * PER_CHUNK + 1)
                    if not 3 * PER_CHUNK < s <= 4 * PER_CHUNK]
    assert log.lost_unknown == 1 and "garbled record header" in log.damaged[0]


def test_log_show_reports_the_loss(log_bytes, tmp_path, capsys):
    data, offsets = log_bytes
    bad = bytearray(data)
    bad[offsets[2] + 80:offsets[2] + 300] = bytes(220)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(bad))
    assert main(["log", "show", str(p), "--no-png"]) == 0
    out = capsys.readouterr().out
    assert "DAMAGED  1 part(s) of the log skipped, 50 messages lost (frame 50)" in out
    assert f"frames   {CHUNKS * PER_CHUNK - PER_CHUNK} over" in out
    assert "50 missing by frame number" in out
    # torn tail (killed writer) still reads up to the cut, without a damage report
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:offsets[5] + 100])
    log = read_log(cut)
    assert len(log.frames) == 5 * PER_CHUNK and not log.damaged and log.torn
    # a killed writer has no summary: with its first chunk lost, the frames are counted
    bad = bytearray(data[:offsets[5] + 100])
    bad[offsets[0] + 80:offsets[0] + 300] = bytes(220)
    cut.write_bytes(bytes(bad))
    log = read_log(cut)
    assert log.frames == [] and log.lost_by_kind["unknown channel"] == 4 * PER_CHUNK
    cut.write_bytes(b"\x89MCAP0\r\n" + bytes(64))
    with pytest.raises(TelemetryError, match="not a readable mcap log"):
        read_log(cut)
