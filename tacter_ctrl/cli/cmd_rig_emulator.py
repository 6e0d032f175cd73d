"""``tacter rig-emulator``: serve the simulated rig on a pseudo-terminal (PROTOCOL.md).

With ``--tracker-port`` it also serves the EM tracker (OpenIGTLink); SIGUSR1 kills that
server (``kill -USR1 PID``: its clients see the link drop) while the rig keeps running, to
rehearse a lost tracker.
"""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "rig-emulator", help="serve the simulated rig over a pty (serial protocol)",
        description="Open a pseudo-terminal, print 'PTY <path>' and serve the simulated rig "
                    "on it in real time with the binary protocol of hardware/PROTOCOL.md. "
                    "Point SerialRig (or firmware tools) at the printed path.")
    p.add_argument("--pty", action="store_true", required=True,
                   help="serve on a new pseudo-terminal (the only transport)")
    p.add_argument("--robot", help="robot file (default: the shipped TACTER)")
    p.add_argument("--truth", choices=["model", "stiffness"], default="model",
                   help="plant: Cosserat model of the perturbed robot, or linear springs")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--rate", type=float, default=None, help="frame rate, Hz (default 1000)")
    p.add_argument("--duration", type=float, default=None,
                   help="exit after this many seconds (default: run until interrupted)")
    p.add_argument("--idle-exit", type=float, default=None,
                   help="exit when the host has sent nothing for this many seconds")
    p.add_argument("--link", help="also create a symlink with this path to the pty")
    t = p.add_argument_group("tracker (the bench's EM tracker, OpenIGTLink on 127.0.0.1)")
    t.add_argument("--tracker-port", type=int, default=None,
                   help="serve the true tip seen by a simulated EM tracker on this TCP port "
                        "of 127.0.0.1 (0: pick a free one; the line 'IGTL 127.0.0.1:PORT' "
                        "says which); TRANSFORMs TipToTracker (tracker frame) and "
                        "TrueTipToBase (truth, base frame), mm; SIGUSR1 kills this server "
                        "(rehearse a lost tracker), the rig keeps running")
    t.add_argument("--tracker-transform", metavar="FILE",
                   help="JSON {'tracker_from_base_mm': 4x4} placing the tracker (default: "
                        "drawn from --seed)")
    t.add_argument("--tracker-noise-mm", type=float, default=0.5, help="3-D RMS noise, mm")
    t.add_argument("--tracker-latency-ms", type=float, default=25.0, help="latency, ms")
    t.add_argument("--tracker-dropout", type=float, default=0.01,
                   help="probability a sample is missing")
    t.add_argument("--truth-file", metavar="FILE",
                   help="write the hidden transforms (JSON, atomically): tracker_from_base_mm "
                        "and tracker_from_robot_base_mm (including the robot's mounting "
                        "error), for tests")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys

    from hardware.emulator import serve_pty
    from hardware.rig_config import rig_config
    from hardware.sim_device import SimDevice
    from hardware.sim_rig import make_plant
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    cfg = rig_config(robot)
    plant = make_plant(robot, args.truth)
    device = SimDevice(cfg, plant, seed=args.seed,
                       heartbeat_timeout=cfg.safety.heartbeat_timeout)

    tracker = None
    if args.tracker_port is not None:
        tracker = _tracker_server(args, device, plant)
        import signal

        if hasattr(signal, "SIGUSR1"):    # rehearse a lost tracker: the server dies, the rig runs
            signal.signal(signal.SIGUSR1, lambda signum, frame: tracker.kill())

    def announce(line: str) -> None:
        print(line, flush=True)
        if line.startswith("PTY"):
            print(f"serving {robot.name} ({args.truth} plant, {len(cfg.axes)} axes) - Ctrl-C "
                  "to stop", file=sys.stderr, flush=True)

    n = serve_pty(device, duration=args.duration, idle_exit=args.idle_exit,
                  frame_rate=args.rate, announce=announce, link=args.link,
                  tracker=tracker)
    print(f"sent {n} frames", file=sys.stderr)
    return 0


def _tracker_server(args, device, plant):
    import json
    import math

    import numpy as np

    from hardware.emulator import TrackerServer, tracker_pose
    from hardware.errors import HardwareError
    from hardware.registration import RegistrationError
    from hardware.sim_tracker import TrackerOptions
    from tacter_ctrl.fileio import atomic_write

    for name, v, lo in (("--tracker-noise-mm", args.tracker_noise_mm, 0.0),
                        ("--tracker-latency-ms", args.tracker_latency_ms, 0.0)):
        if not (math.isfinite(v) and v >= lo):
            raise HardwareError(f"{name} must be >= {lo:g}, got {v}")
    if not 0.0 <= args.tracker_dropout < 1.0:
        raise HardwareError(f"--tracker-dropout must be in [0, 1), got {args.tracker_dropout}")
    if not 0 <= args.tracker_port < 65536:
        raise HardwareError(f"--tracker-port must be 0..65535, got {args.tracker_port}")
    try:
        T = tracker_pose(args.seed, args.tracker_transform)
    except ValueError as exc:
        raise HardwareError(str(exc)) from None
    except RegistrationError:
        raise
    opts = TrackerOptions(noise_rms=args.tracker_noise_mm * 1e-3,
                          latency=args.tracker_latency_ms * 1e-3,
                          dropout=args.tracker_dropout, distortion_rate=0.0)
    try:
        server = TrackerServer(device, args.tracker_port, T, opts, seed=args.seed)
    except OSError as exc:
        raise HardwareError(f"{exc.strerror}: choose another --tracker-port (0 picks a "
                            "free one)") from None
    if args.truth_file:
        Rb, pb = plant.perturbation.base_transform()
        B = np.eye(4)
        B[:3, :3], B[:3, 3] = Rb, pb

        def mm(M):
            M = np.array(M, dtype=float)
            M[:3, 3] *= 1e3
            return M.tolist()
        atomic_write(args.truth_file, json.dumps({
            "tracker_from_base_mm": mm(T), "base_from_robot_base_mm": mm(B),
            "tracker_from_robot_base_mm": mm(T @ B), "tip_device": "TipToTracker",
            "truth_device": "TrueTipToBase", "port": server.port}, indent=1) + "\n")
    return server
