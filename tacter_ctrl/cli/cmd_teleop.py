"""``tacter teleop --scenario FILE [--rig sim] [--input keyboard|script:FILE] [--frame base|camera]
[--igtl HOST:PORT]``: drive the tip by hand, closed loop, with the anatomy's virtual fixtures.

Keyboard (terminal UI, curses; ``tacter_ctrl.control.teleop.KEYS_HELP``): arrows x/y,
PgUp/PgDn z (advance/back), or a/d w/s r/f; +/- speed; c base/camera frame; space hold; q quit.
Releasing the keys holds the tip after 0.3 s. The keyboard UI needs a terminal (refused with
a one-line error otherwise). ``--duration`` stops the session that many seconds of rig time
after the estimator's settle, to the control tick. With
``--input script:FILE`` (JSON list of ``{"t0_s", "t1_s", "velocity_mm_s", "frame"}``) the
session runs headless unless ``--ui`` is given, printing a status line twice a second (the
estimated tip, the true tip where the rig knows it: the simulated rig, or the rig emulator
with ``--truth igtl:HOST:PORT``, and the setpoint the controller drives the tip to).
``--igtl`` streams the tip (TRANSFORM) and shape (POINT list) to a 3D Slicer OpenIGTLink
server and takes ``TACTER_Target`` POINT messages as targets (loopback: ``127.0.0.1:18944``).

A fault ends the session with the rig holding: a lost tracker (``TrackerFault``: the
OpenIGTLink server gone, a silent link), a rig fault, a failed input device. One line says
why (``teleop stopped, the rig holds: tracker fault: ...``; a tracker fault is also a TRACKER
event in the ``--log``), and the exit code is 1, as ``execute`` and ``run`` for a stopped run.
Ctrl-C holds too (exit 130).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from tacter_ctrl.cli.args import add_rig_args, igtl_options
from tacter_ctrl.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teleop", help="teleoperate the tip (terminal UI, closed loop)",
                       description="Tip velocity teleoperation on the rig (simulated by "
                       "default): closed loop on the EM tracker, virtual fixtures from the "
                       "scenario's anatomy, input timeout -> hold.")
    p.add_argument("--scenario", help="scenario file (YAML; anatomy for the virtual fixture) "
                                      "or a shipped phantom's name (typical, narrow, deviated)")
    add_rig_args(p, tracker_note="; teleop is closed loop and needs one", truth=True,
                 device=True)
    p.add_argument("--input", default="keyboard",
                   help="'keyboard' (terminal UI) or 'script:FILE' (JSON velocity segments)")
    p.add_argument("--frame", default="base", choices=["base", "camera"],
                   help="frame of the velocity commands (camera: the tip frame)")
    p.add_argument("--igtl", metavar="HOST:PORT",
                   help="stream to / take targets from a 3D Slicer OpenIGTLink server")
    p.add_argument("--speed", type=float, default=1.0, help="keyboard tip speed, mm/s")
    p.add_argument("--timeout", type=float, default=0.3, help="input timeout -> hold, s")
    p.add_argument("--duration", type=float, help="stop after this many s")
    p.add_argument("--ui", action="store_true", help="terminal UI with a scripted input too")
    p.add_argument("--robot", help="robot file (default: shipped TACTER)")
    p.add_argument("--seed", type=int, default=0, help="simulation seed")
    p.add_argument("--log", help="telemetry log (.mcap): frames, commands, events")
    p.add_argument("--translation", type=float, default=20.0,
                   help="start inner translation, mm (a straight robot cannot move sideways)")
    p.add_argument("--insertion", type=float, default=0.0, help="start base insertion, mm")
    p.set_defaults(func=run)
    from tacter_ctrl.cli.args import allow_negative_vectors

    allow_negative_vectors(p)       # negative values and vectors as they are (-5, -0.1,0,0)


def _parse_igtl(s: str):
    host, _, port = s.rpartition(":")
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise InputError(f"--igtl {s!r}: expected HOST:PORT, e.g. 127.0.0.1:18944") from None


def status_lines(st, width: int = 100) -> list[str]:
    """Text of the terminal UI for a :class:`TeleopStatus` (mm, N)."""
    from tacter_ctrl.control.teleop import KEYS_HELP

    if st is None:
        return ["starting..."]
    mm = lambda v: " ".join(f"{x * 1e3:8.2f}" for x in v)   # noqa: E731
    lines = [f"TACTER teleop  t {st.t:7.2f} s   frame {st.frame:6s}   "
             f"{'HOLD (no input)' if st.holding else 'moving'}",
             f"tip (est)  mm {mm(st.tip)}"]
    if st.tip_true is not None:
        lines.append(f"tip (true) mm {mm(st.tip_true)}")
    lines.append(f"setpoint   mm {mm(st.desired)}   tracking error {st.error * 1e3:6.2f} mm")
    c, k = st.clearance, st.critical
    far = "band" in st.critical_structure
    crit = (f"{'>' if far else ' '}{k * 1e3:6.2f} mm ({st.critical_structure})"
            if math.isfinite(k) else "n/a (no anatomy)")
    lines.append(f"clearance to the nearest critical structure: {crit}")
    lines.append(f"margin slack, any structure: "
                 f"{'n/a' if not math.isfinite(c) else f'{c * 1e3:6.2f} mm'}"
                 f"   limit: {st.reason} (scale {st.scale:4.2f})")
    lines.append("axes  " + "  ".join(f"{x * 1e3:7.3f}" for x in st.positions)
                 + "   (mm; roll in mrad)")
    lines.append("tension N " + " ".join(f"{x:5.2f}" for x in st.tensions))
    if st.target is not None:
        lines.append(f"target     mm {mm(st.target)}")
    lines.append("faults: " + ("; ".join(st.faults) if st.faults else "none"))
    if st.igtl is not None:
        lines.append(f"3D Slicer (OpenIGTLink): {st.igtl}")
    lines.append(f"keys: {KEYS_HELP}")
    return [ln[:width - 1] for ln in lines]


def run(args) -> int:
    from hardware.factory import default_tracker_spec, make_rig, make_tracker, preflight
    from hardware.rig_config import rig_config
    from tacter_ctrl.control.teleop import (
        KeyboardInput,
        ScriptedInput,
        TeleopOptions,
        TeleopSession,
    )
    from tacter_ctrl.model import TactModel
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    # bad specs, a missing port and a bad registration file fail before anything is built
    rig_spec, tracker_spec = preflight(args.rig, args.tracker or default_tracker_spec(args.rig),
                                       registration=args.registration, robot=robot)
    keyboard = args.input == "keyboard"
    if (keyboard or args.ui) and not _have_terminal():
        raise InputError(f"{'--input keyboard' if keyboard else '--ui'}: the terminal UI needs a "
                         "terminal (stdin and stdout are not one); run it in a terminal, or "
                         "use --input script:FILE without --ui for a headless session")
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration: must be > 0 s, got {args.duration:g}")
    if tracker_spec.kind == "none":
        raise InputError("teleop closes the loop on the tracked tip: --tracker none cannot run "
                         "it; use sim (simulated rig), ndi[:PORT] or igtl:HOST:PORT")
    scenario = None
    if args.scenario:
        from tacter_ctrl.anatomy import load_scenario
        from tacter_ctrl.cli.cmd_plan import scenario_path

        scenario = load_scenario(scenario_path(args.scenario))
    model = TactModel(robot)
    cfg = rig_config(robot)
    start = dict.fromkeys(cfg.axis_names, 0.0)
    if "inner_translation" in start:
        start["inner_translation"] = args.translation * 1e-3
    if "base_insertion" in start:
        start["base_insertion"] = args.insertion * 1e-3
    if not keyboard and not args.input.startswith("script:"):
        raise InputError(f"--input {args.input!r}: 'keyboard' or 'script:FILE'")
    keys: list[str] = []
    if keyboard:
        source = KeyboardInput(lambda: [keys.pop(0) for _ in range(len(keys))],
                               speed=args.speed * 1e-3, frame=args.frame)
    else:
        source = ScriptedInput.from_file(args.input[len("script:"):])
    bridge = None
    if args.igtl:
        from tacter_ctrl.control.igtl_bridge import IGTLBridge

        host, port = _parse_igtl(args.igtl)
        pose = None if scenario is None else scenario.entry.base_pose(0.0, 0.0)
        bridge = IGTLBridge(host, port, anatomy_T_base=pose).connect()
    opts = TeleopOptions(input_timeout=args.timeout)
    rig = make_rig(rig_spec, robot, cfg, seed=args.seed, log=args.log,
                   initial_positions=start)
    tracker = make_tracker(tracker_spec, rig, seed=args.seed + 1, igtl=igtl_options(args),
                           registration=args.registration, robot=robot, truth=args.truth)
    # built before the rig connects: its set-up must not run while a serial device's
    # heartbeat watchdog is armed (the device held before the first tick)
    session = TeleopSession(rig, model, tracker, scenario, source, opts, bridge=bridge)
    from tacter_ctrl.cli.interrupt import Interrupts

    with Interrupts() as intr, rig, tracker:
        try:
            _session(session, keyboard, keys, args, intr)
        except BaseException:
            # Ctrl-C (KeyboardInterrupt) or a bug: hold where the robot is, logged as a stop,
            # before the rig and its log close (main() prints the one line and exits 130)
            _stop_quietly(rig)
            raise
        finally:
            if bridge is not None:
                bridge.close()
    if session.stopped is not None:
        # one line: why the robot holds (a lost tracker, a rig fault); also in the log
        print(f"teleop stopped, the rig holds: {session.stopped}", flush=True)
    st = session.status
    if st is not None:
        ran = "" if session.started_at is None else (
            f" after {st.t - session.started_at:.3f} s of teleoperation"
            + ("" if args.duration is None else f" (--duration {args.duration:g})"))
        span = 0.0 if session.started_at is None else st.t - session.started_at
        rate = f" ({session.ticks / span:.0f}/s)" if span > 0 else ""
        late = ("" if not session.long_ticks else
                f"; {session.long_ticks} ticks longer than {opts.max_tick:g} s counted as "
                f"{opts.max_tick:g} s (host too slow)")
        print(f"teleop ended at t {st.t:.2f} s{ran}: tip {np.round(st.tip * 1e3, 2).tolist()} "
              f"mm, faults {len(session.faults)}; {session.ticks} ticks{rate}{late}")
    return 1 if session.stopped is not None or any("fault" in f for f in session.faults) else 0


def _stop_quietly(rig) -> None:
    try:
        rig.stop()
    except Exception:      # noqa: BLE001 - already faulted or the link is gone: it holds
        pass


def _session(session, keyboard: bool, keys: list, args, intr) -> None:
    """The session's loop: the terminal UI or headless; ``intr.check()`` every tick."""
    if keyboard or args.ui:
        import curses

        try:
            curses.wrapper(_ui, session, keys if keyboard else None, args.duration, intr)
        except curses.error as exc:
            raise InputError(f"the terminal UI could not start ({exc}); check TERM, or use "
                             "--input script:FILE for a headless session") from None
    else:
        _headless(session, args.duration, intr)


def _headless(session, duration, intr) -> None:
    session.start()
    nxt = [0.0]

    def show(st):
        intr.check()
        if st.t >= nxt[0]:
            nxt[0] = st.t + 0.5
            c, k = st.clearance, st.critical
            link = "" if st.igtl is None else f" | Slicer {st.igtl}"
            true = ("" if st.tip_true is None else
                    f"true {np.round(st.tip_true * 1e3, 3).tolist()} mm ")
            print(f"t {st.t:6.2f} s tip {np.round(st.tip * 1e3, 2).tolist()} mm {true}"
                  f"setpoint {np.round(st.desired * 1e3, 3).tolist()} mm "
                  f"err {st.error * 1e3:.2f} mm slack "
                  f"{c * 1e3 if math.isfinite(c) else float('nan'):.2f} mm critical "
                  f"{'> ' if 'band' in st.critical_structure else ''}"
                  f"{k * 1e3 if math.isfinite(k) else float('nan'):.2f} mm "
                  f"{'HOLD' if st.holding else 'move'} {st.reason}{link}", flush=True)

    session.run(duration=duration, on_tick=show)


def _have_terminal() -> bool:
    import sys

    return sys.stdin.isatty() and sys.stdout.isatty()


def _key_name(curses, ch: int) -> str:
    """A key as :data:`~tacter_ctrl.control.teleop.KEYMAP` names it: the character, or the
    curses name of a special key (``KEY_LEFT``, ``KEY_PPAGE``, ...)."""
    if 0 <= ch < 256:
        return chr(ch)
    for name in ("KEY_LEFT", "KEY_RIGHT", "KEY_UP", "KEY_DOWN", "KEY_PPAGE", "KEY_NPAGE"):
        if ch == getattr(curses, name, None):
            return name
    try:
        return curses.keyname(ch).decode()
    except (ValueError, curses.error):
        return ""


def _ui(stdscr, session, keys, duration, intr) -> None:
    import curses

    curses.curs_set(0)
    stdscr.nodelay(True)
    stdscr.addstr(0, 0, "TACTER teleop: settling the estimator...")
    stdscr.refresh()
    session.start()
    wall0, sim0 = time.perf_counter(), session.rig.now()
    next_draw = 0.0
    while True:
        intr.check()
        while True:
            ch = stdscr.getch()
            if ch == -1:
                break
            if keys is not None:
                keys.append(_key_name(curses, ch))
        if not session.tick():
            break
        sim = session.rig.now() - sim0
        if duration is not None and sim >= duration - 1e-9:
            break
        lag = sim - (time.perf_counter() - wall0)       # pace the simulation to wall time
        if lag > 0:
            time.sleep(lag)
        if sim >= next_draw:
            next_draw = sim + 0.1
            h, w = stdscr.getmaxyx()
            stdscr.erase()
            for i, ln in enumerate(status_lines(session.status, w)[:h]):
                stdscr.addstr(i, 0, ln)
            stdscr.refresh()
