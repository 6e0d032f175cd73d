"""Bench benchmark: the closed loop through the serial rig and the network tracker against the
in-process simulated rig, on the same plan in the same run.

Run: ``python benchmarks/bench_bench.py [--repeats N]``. Starts ``tacter rig-emulator --pty
--tracker-port 0`` (serial protocol on a pty, EM tracker over OpenIGTLink on loopback, 25 ms
emulated tracker latency), then per repeat runs the paper configuration OS-IN-L (10 samples,
3 s) closed loop

* in process: SimulatedRig + SimulatedTracker (baseline; simulated time, as fast as it goes);
* on the bench: SerialRig + IGTLTracker + RegisteredTracker (the emulator's hidden transform),
  scored against the emulator's true tip (``TrueTipToBase``).

Prints medians of: control ticks per wall second (and the ratio bench / in-process), tip
errors, tracker sample -> host read latency (header time to the ``read()`` that returned it,
including the emulated 25 ms; samples from after the run started), and sample -> setpoint
latency (header time to the first rig command sent after the read that returned the sample).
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
         "--tracker-port", "0", "--seed", "3", "--idle-exit", "120", "--duration", "900",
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


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    from hardware.emulator import TRUTH_DEVICE, EmulatorTruth
    from hardware.igtl_tracker import IGTLTracker
    from hardware.registration import RegisteredTracker
    from hardware.rig_config import rig_config
    from hardware.serial_rig import SerialRig
    from hardware.sim_rig import SimulatedRig
    from hardware.sim_tracker import SimulatedTracker
    from tacter_ctrl.control.executor import execute_plan
    from tacter_ctrl.experiments.trajectories import paper_configurations
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(None)
    model = TactModel(robot)
    cfg = rig_config(robot)
    plan = paper_configurations(model, n_poses=10, duration=3.0)["OS-IN-L"]
    tmp = Path(tempfile.mkdtemp(prefix="tacter-bench-"))
    proc, pty, port = start_emulator(tmp / "truth.json")
    truth = json.loads((tmp / "truth.json").read_text())

    def si(key):
        M = np.array(truth[key], dtype=float)
        M[:3, 3] *= 1e-3
        return M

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

    rates = {"in-process": [], "bench": []}
    errs = {"in-process": [], "bench": []}
    read_lat, set_lat = [], []
    try:
        for rep in range(args.repeats):
            with SimulatedRig(robot, cfg, seed=3 + rep) as srig, \
                    SimulatedTracker(srig, seed=4 + rep) as st:
                r = execute_plan(plan, srig, model, tracker=st)
            rates["in-process"].append(r.rate)
            errs["in-process"].append((r.mean_error, r.max_error))
            rig = TimedRig(pty, robot)
            rig.cmd_times = []
            with rig, TimedTracker("127.0.0.1", port) as em, \
                    IGTLTracker("127.0.0.1", port, device=TRUTH_DEVICE) as tt:
                em.log = []
                EmulatorTruth(tt, np.linalg.inv(si("base_from_robot_base_mm"))).attach(rig)
                time.sleep(0.1)
                reg = np.linalg.inv(si("tracker_from_robot_base_mm"))
                t_run = time.monotonic()       # samples queued before the run: not timed
                r = execute_plan(plan, rig, model,
                                 tracker=RegisteredTracker(em, reg, rig=rig).connect())
            rates["bench"].append(r.rate)
            errs["bench"].append((r.mean_error, r.max_error))
            cmds = np.array(rig.cmd_times)
            for t_read, t_sample in em.log:
                if t_sample < t_run:
                    continue
                read_lat.append(t_read - t_sample)
                k = np.searchsorted(cmds, t_read)
                if k < len(cmds):
                    set_lat.append(cmds[k] - t_sample)
            print(f"repeat {rep + 1}: in-process {rates['in-process'][-1]:.1f} ticks/s, "
                  f"bench {rates['bench'][-1]:.1f} ticks/s, bench completed {r.completed}"
                  + ("" if r.completed else f" ({'; '.join(r.notes[-1:])})"), flush=True)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
    med = statistics.median
    ri, rb = med(rates["in-process"]), med(rates["bench"])
    print(f"closed-loop rate, control ticks per wall second (median of {args.repeats}): "
          f"in-process {ri:.1f}, bench {rb:.1f}, ratio bench/in-process {rb / ri:.2f}")
    for k, v in errs.items():
        v = np.array(v) * 1e3
        print(f"tip error {k}: mean {med(v[:, 0]):.3f} mm, max {med(v[:, 1]):.3f} mm "
              "(median over repeats)")
    print(f"tracker sample -> host read: median {med(read_lat) * 1e3:.1f} ms "
          f"(emulated tracker latency 25 ms), p95 {np.percentile(read_lat, 95) * 1e3:.1f} ms, "
          f"n={len(read_lat)}; read more than 100 ms late: "
          f"{np.mean(np.array(read_lat) > 0.1) * 100:.1f} % of samples")
    print(f"tracker sample -> first setpoint after its read: median "
          f"{med(set_lat) * 1e3:.1f} ms, p95 {np.percentile(set_lat, 95) * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
