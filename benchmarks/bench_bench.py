"""Bench benchmark: the closed loop through the serial rig and the network tracker against the
in-process simulated rig, on the same plan in the same run.

Run: ``python benchmarks/bench_bench.py [--repeats N] [--build-while-connected]``. Starts
``tacter rig-emulator --pty --tracker-port 0`` (serial protocol on a pty, EM tracker over
OpenIGTLink on loopback, 25 ms emulated tracker latency), then runs the paper configuration
OS-IN-L (10 samples, 3 s) closed loop

* once *cold* on the bench, first thing in this process (nothing imported or built yet: what
  ``tacter run --rig serial:...`` does; the closed loop is built before the rig connects, as
  there, unless ``--build-while-connected``), then per repeat
* in process: SimulatedRig + SimulatedTracker (baseline; simulated time, as fast as it goes),
  and again with the true tip and tracker in the base as mounted (what a registration gives:
  the in-process tracker reads in the nominal base, whose 0.4 mm axial mount offset this plan
  at the lower travel limits cannot take out);
* on the bench: SerialRig + IGTLTracker + RegisteredTracker (the emulator's hidden transform),
  scored against the emulator's true tip (``TrueTipToBase``).

Prints medians of: control ticks per wall second (and the ratio bench / in-process), tip
errors; the serial rig's heartbeat gaps (send to send, 50 ms nominal; the device holds past
200 ms) and FRAME gaps at the host (1 ms nominal), against the gaps a 50 ms thread sees during
the in-process run (the baseline: what the process itself lets a thread do); tracker sample ->
host read latency (header time to the ``read()`` that returned it, including the emulated
25 ms) for the samples read while the control loop runs (from the start hold on), and the share
read more than 100 ms late; sample -> setpoint latency (header time to the first rig command
sent after the read that returned the sample).
"""

from __future__ import annotations

import argparse
import json
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def start_emulator(truth: Path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "tacter_ctrl.cli.main", "rig-emulator", "--pty",
         "--tracker-port", "0", "--seed", "3", "--idle-exit", "900", "--duration", "1800",
         "--truth-file", str(truth)], stdout=subprocess.PIPE,
        stderr=open(truth.with_suffix(".log"), "w"), text=True)
    lines = []
    th = threading.Thread(target=lambda: lines.extend(proc.stdout.readline().strip()
                                                      for _ in range(2)), daemon=True)
    th.start()
    th.join(30)
    if len(lines) != 2:
        proc.kill()
        raise SystemExit(f"emulator did not start: {lines}")
    return proc, lines[0].split(" ", 1)[1], int(lines[1].rsplit(":", 1)[1])


class Ticker:
    """A thread that wakes every ``period`` s like the serial rig's heartbeat and keeps its
    wake times: the gaps a heartbeat would have had in this process (baseline)."""

    def __init__(self, period: float = 0.05):
        self.period, self.times = period, []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        nxt = time.monotonic()
        while not self._stop.is_set():
            self.times.append(time.monotonic())
            nxt += self.period
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    def __enter__(self):
        self._th.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._th.join()


def max_gap(times) -> float:
    """Largest interval between consecutive times, s (NaN with fewer than two)."""
    return float(np.max(np.diff(times))) if len(times) > 1 else float("nan")


def timed_classes():
    """IGTLTracker and SerialRig that keep read, command and heartbeat times (monotonic)."""
    from hardware.igtl_tracker import IGTLTracker
    from hardware.serial_rig import SerialRig

    class TimedTracker(IGTLTracker):
        def _read(self):
            frames = super()._read()
            now = time.monotonic()
            self.log.extend((now, f.t) for f in frames if f.valid)
            return frames

    class TimedRig(SerialRig):
        def command(self, *a, **k):
            self.cmd_times.append(time.monotonic())
            return super().command(*a, **k)

        def _heartbeat_message(self):
            self.hb_times.append(time.monotonic())
            return super()._heartbeat_message()
    return TimedTracker, TimedRig




def report(args, rates, errs, gaps, read_lat, set_lat) -> None:
    """Print the medians (see the module docstring)."""
    med = statistics.median
    ri, rb = med(rates["in-process"]), med(rates["bench"])
    print(f"closed-loop rate, control ticks per wall second (median of {args.repeats}): "
          f"in-process {ri:.1f}, bench {rb:.1f}, ratio bench/in-process {rb / ri:.2f}")
    for k, v in errs.items():
        v = np.array(v) * 1e3
        print(f"tip error {k}: mean {med(v[:, 0]):.3f} mm, max {med(v[:, 1]):.3f} mm "
              "(median over repeats)")
    gi, gb = med(gaps["in-process"]), med(gaps["bench"])
    print(f"largest gap of a 50 ms thread (median over repeats): serial heartbeat {gb * 1e3:.0f}"
          f" ms, in-process baseline {gi * 1e3:.0f} ms, ratio {gb / gi:.2f}; FRAME gap at the "
          f"host {med(gaps['frames']) * 1e3:.0f} ms (device watchdog and host frame timeout: "
          "200 ms)")
    rl = np.array(read_lat)
    print(f"tracker sample -> host read while the loop runs: median {med(rl) * 1e3:.1f} ms "
          f"(emulated tracker latency 25 ms), p95 {np.percentile(rl, 95) * 1e3:.1f} ms, "
          f"n={len(rl)}; read more than 100 ms late: {np.mean(rl > 0.1) * 100:.1f} % of samples")
    print(f"tracker sample -> first setpoint after its read: median "
          f"{med(set_lat) * 1e3:.1f} ms, p95 {np.percentile(set_lat, 95) * 1e3:.1f} ms")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--build-while-connected", action="store_true",
                    help="build the closed loop after the serial rig connected (execute_plan "
                         "on a connected rig; the order before prepare_run), for comparison")
    args = ap.parse_args(argv)

    t_import = time.monotonic()
    from hardware.emulator import TRUTH_DEVICE, EmulatorTruth
    from hardware.igtl_tracker import IGTLTracker
    from hardware.registration import RegisteredTracker
    from hardware.rig_config import rig_config
    from tacter_ctrl.experiments.trajectories import paper_configurations
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(None)
    model = TactModel(robot)
    cfg = rig_config(robot)
    plan = paper_configurations(model, n_poses=10, duration=3.0)["OS-IN-L"]
    print(f"set-up (imports, model, plan): {time.monotonic() - t_import:.1f} s", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="tacter-bench-"))
    proc, pty, port = start_emulator(tmp / "truth.json")
    truth = json.loads((tmp / "truth.json").read_text())

    def si(key):
        M = np.array(truth[key], dtype=float)
        M[:3, 3] *= 1e-3
        return M

    TimedTracker, TimedRig = timed_classes()

    loop_start = []

    def mark_loop_start():
        """The control loop runs from the end of ClosedLoop.start (stale samples dropped)."""
        from tacter_ctrl.control.loop import ClosedLoop

        start = ClosedLoop.start

        def timed(self, a0):
            start(self, a0)
            loop_start.append(time.monotonic())
        ClosedLoop.start = timed

    def bench_run():
        from tacter_ctrl.control.engine import prepare_run, run_prepared
        from tacter_ctrl.control.executor import execute_plan

        rig = TimedRig(pty, robot)
        rig.cmd_times, rig.hb_times = [], []
        em, tt = TimedTracker("127.0.0.1", port), IGTLTracker("127.0.0.1", port,
                                                              device=TRUTH_DEVICE)
        em.log = []
        EmulatorTruth(tt, np.linalg.inv(si("base_from_robot_base_mm"))).attach(rig)
        reg = RegisteredTracker(em, np.linalg.inv(si("tracker_from_robot_base_mm")), rig=rig)
        n0 = len(loop_start)
        if not args.build_while_connected:      # as tacter execute/run do
            prep = prepare_run(plan, rig, model, tracker=reg)
        with rig, reg, tt:
            time.sleep(0.1)
            if args.build_while_connected:
                r = execute_plan(plan, rig, model, tracker=reg)
            else:
                r = run_prepared(prep)
        t_loop = loop_start[n0] if len(loop_start) > n0 else float("inf")
        cmds = np.array(rig.cmd_times)
        rl, sl = [], []
        for t_read, t_sample in em.log:
            if t_sample < t_loop:
                continue
            rl.append(t_read - t_sample)
            k = np.searchsorted(cmds, t_read)
            if k < len(cmds):
                sl.append(cmds[k] - t_sample)
        return r, max_gap(rig.hb_times), max_gap(list(rig.frame_times)), rl, sl

    rates = {"in-process": [], "bench": []}
    errs = {"in-process": [], "in-process, registered": [], "bench": []}

    gaps = {"in-process": [], "bench": [], "frames": []}
    read_lat, set_lat = [], []
    try:
        t0 = time.monotonic()
        mark_loop_start()
        cold, hb, fr, rl, sl = bench_run()
        print(f"cold bench run (first thing in the process): {time.monotonic() - t0:.1f} s, "
              f"completed {cold.completed}"
              + ("" if cold.completed else f" ({'; '.join(cold.notes[-1:])})")
              + f"; heartbeat gap max {hb * 1e3:.0f} ms, FRAME gap max {fr * 1e3:.0f} ms; "
              f"samples read > 100 ms late {np.mean(np.array(rl) > 0.1) * 100:.1f} % "
              f"(n={len(rl)}); sample -> setpoint p95 "
              f"{np.percentile(sl, 95) * 1e3 if sl else float('nan'):.0f} ms", flush=True)
        from hardware.sim_rig import SimulatedRig, report_true_tip_in_mounted_base
        from hardware.sim_tracker import SimulatedTracker
        from tacter_ctrl.control.executor import execute_plan

        for rep in range(args.repeats):
            for registered in (False, True):
                with Ticker() as tick, SimulatedRig(robot, cfg, seed=3 + rep) as srig:
                    if registered:
                        report_true_tip_in_mounted_base(srig)
                    with SimulatedTracker(srig, seed=4 + rep) as st:
                        r = execute_plan(plan, srig, model, tracker=st)
                key = "in-process, registered" if registered else "in-process"
                errs[key].append((r.mean_error, r.max_error))
                if not registered:
                    rates[key].append(r.rate)
                    gaps[key].append(max_gap(tick.times))
            r, hb, fr, rl, sl = bench_run()
            rates["bench"].append(r.rate)
            errs["bench"].append((r.mean_error, r.max_error))
            gaps["bench"].append(hb)
            gaps["frames"].append(fr)
            read_lat += rl
            set_lat += sl
            print(f"repeat {rep + 1}: in-process {rates['in-process'][-1]:.1f} ticks/s, "
                  f"bench {rates['bench'][-1]:.1f} ticks/s, bench completed {r.completed}"
                  + ("" if r.completed else f" ({'; '.join(r.notes[-1:])})")
                  + f"; heartbeat gap max {hb * 1e3:.0f} ms (50 ms thread in process "
                  f"{gaps['in-process'][-1] * 1e3:.0f} ms)", flush=True)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
    report(args, rates, errs, gaps, read_lat, set_lat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
