"""Hardware-layer benchmark: serial link over a pty, and the simulated rig's step rate.

Run: ``python benchmarks/bench_hardware.py``. Prints medians and ratios against baselines
measured in the same run:

* raw pty echo round trip (a process echoing bytes) vs SerialRig SETPOINT -> ACK round trip
  through the emulator (protocol, framing, device state machine, simulation);
* FRAME stream rate received by SerialRig (emulator nominal 1 kHz);
* SimulatedRig steps per second: stiffness surrogate (baseline) vs the Cosserat model in the
  loop (exact affine stroke map, no load) vs the model with gravity (full solves at 100 Hz).
"""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ECHO = textwrap.dedent("""
    import os, select, sys, time, tty
    m, s = os.openpty(); tty.setraw(s)
    print(os.ttyname(s), flush=True)
    end = time.monotonic() + 60
    while time.monotonic() < end:
        r, _, _ = select.select([m], [], [], 0.1)
        if r:
            os.write(m, os.read(m, 4096))
""")


def pty_echo_rtt(n: int = 300) -> list[float]:
    import serial

    proc = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        ser = serial.Serial(path, timeout=1.0)
        msg = bytes(range(1, 17))
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            ser.write(msg)
            got = b""
            while len(got) < len(msg):
                got += ser.read(len(msg) - len(got))
            out.append(time.perf_counter() - t0)
        ser.close()
        return out
    finally:
        proc.kill()
        proc.wait()


def serial_rig(n: int = 300) -> tuple[list[float], float, int]:
    from hardware.serial_rig import SerialRig
    from tacter_ctrl.robot_file import load_robot

    proc = subprocess.Popen([sys.executable, "-m", "tacter_ctrl.cli.main", "rig-emulator",
                             "--pty", "--truth", "stiffness", "--duration", "120",
                             "--idle-exit", "10"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    try:
        path = proc.stdout.readline().split(" ", 1)[1].strip()
        with SerialRig(path, load_robot()) as rig:
            time.sleep(0.5)
            n0, t0 = rig.frames_received, time.monotonic()
            time.sleep(2.0)
            rate = (rig.frames_received - n0) / (time.monotonic() - t0)
            rtts = []
            for k in range(n):
                t = time.perf_counter()
                rig.command(positions={"outer": (k % 10) * 1e-5})
                rtts.append(time.perf_counter() - t)
            bad = rig.decoder_stats.bad_frames
        return rtts, rate, bad
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.kill()
        proc.wait()


def steps_per_second(truth: str, gravity=None, steps: int = 2000, repeats: int = 5) -> float:
    from hardware.sim_rig import SimulatedRig
    from tacter_ctrl.robot_file import load_robot

    rates = []
    with SimulatedRig(load_robot(), truth=truth, gravity=gravity) as rig:
        rig.command(positions={"outer": 0.8e-3, "inner_left": 1.5e-3,
                               "inner_translation": 10e-3})
        rig.step(200)                                    # warm up (model compile / cache)
        for _ in range(repeats):
            t = time.perf_counter()
            rig.step(steps)
            rates.append(steps / (time.perf_counter() - t))
    return statistics.median(rates)


def main() -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")
    print(f"hardware benchmark (medians; machine: {os.cpu_count()} cores)")
    echo = pty_echo_rtt()
    rtts, rate, bad = serial_rig()
    e, r = statistics.median(echo), statistics.median(rtts)
    print(f"  raw pty echo round trip (16 B, baseline) : {e * 1e6:8.1f} us")
    print(f"  SerialRig SETPOINT->ACK round trip      : {r * 1e6:8.1f} us  "
          f"(x{r / e:.1f} the raw echo; p90 {sorted(rtts)[int(0.9 * len(rtts))] * 1e6:.0f} us)")
    print(f"  FRAME stream rate received              : {rate:8.1f} Hz  (nominal 1000 Hz, "
          f"{bad} bad frames)")
    base = steps_per_second("stiffness")
    model = steps_per_second("model")
    grav = steps_per_second("model", gravity=(0.0, -9.81, 0.0), steps=300, repeats=3)
    print(f"  SimulatedRig steps/s, stiffness plant (baseline) : {base:9.0f}")
    print(f"  SimulatedRig steps/s, Cosserat model, no load    : {model:9.0f}  "
          f"(x{model / base:.2f} baseline; {model / 1000:.1f}x real time at 1 ms steps)")
    print(f"  SimulatedRig steps/s, Cosserat model + gravity   : {grav:9.0f}  "
          f"(x{grav / base:.3f} baseline; full solve every 10 steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
