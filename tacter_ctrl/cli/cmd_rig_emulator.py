"""``tacter rig-emulator``: serve the simulated rig on a pseudo-terminal (PROTOCOL.md)."""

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

    def announce(line: str) -> None:
        print(line, flush=True)
        print(f"serving {robot.name} ({args.truth} plant, {len(cfg.axes)} axes) - Ctrl-C "
              "to stop", file=sys.stderr, flush=True)

    n = serve_pty(device, duration=args.duration, idle_exit=args.idle_exit,
                  frame_rate=args.rate, announce=announce, link=args.link)
    print(f"sent {n} frames", file=sys.stderr)
    return 0
