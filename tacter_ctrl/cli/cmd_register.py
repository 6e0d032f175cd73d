"""``tacter register``: tracker -> robot base from the robot's own motion, and image -> tracker
from 3D Slicer fiducials; one JSON file (``-o reg.json``) that commands read with
``--registration reg.json``; with ``--scenario`` also the patient's scenario registered (its
entry at the measured robot base, :mod:`tacter_ctrl.anatomy.registered`)."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "register", help="register the tracker to the robot base (and images to the tracker)",
        description="Drive the robot straight through a set of poses on the rig, record the "
                    "tracked tip, fit the tracker -> base rigid transform against the model's "
                    "tips, report FRE and held-out TRE (mm) and write one JSON file. With "
                    "--fiducials, also register an image (3D Slicer markups, LPS or RAS) to "
                    "the tracker from the same points touched with a tracked pointer; with "
                    "--scenario, write the patient's scenario registered (its entry at the "
                    "measured robot base).")
    p.add_argument("--robot", help="robot file (default: the shipped TACTER)")
    p.add_argument("--rig", help="'sim' or 'serial:PORT' (omit with --fiducials and "
                                 "--registration to add an image registration only)")
    p.add_argument("--tracker", default=None,
                   help="'sim' (with --rig sim), 'igtl:HOST:PORT' (PlusServer, rig-emulator) "
                        "or 'ndi[:PORT]'")
    from tacter_ctrl.cli.args import add_tracker_device_arg

    add_tracker_device_arg(p)
    p.add_argument("-o", "--out", required=True, help="registration JSON to write")
    p.add_argument("--rolls", type=int, default=5, help="base-roll stations (default 5)")
    p.add_argument("--roll-span-deg", type=float, default=60.0,
                   help="range of base roll visited, deg (default 60)")
    p.add_argument("--translations-mm", default="0",
                   help="inner translations visited, mm (comma list)")
    p.add_argument("--insertions-mm", default="0,10", help="base insertions visited, mm")
    p.add_argument("--hold-out", type=int, default=3,
                   help="every N-th pose is held out for the TRE (0: none)")
    p.add_argument("--fit-offset", action="store_true",
                   help="also fit the sensor's offset from the tip (x, y in the tip frame)")
    p.add_argument("--max-fre-mm", type=float, default=1.0, help="refuse a fit above this")
    p.add_argument("--max-tre-mm", type=float, default=1.5, help="refuse a fit above this")
    p.add_argument("--seed", type=int, default=0, help="--rig sim: noise seed")
    f = p.add_argument_group("image registration")
    for flag, kw in _IMAGE_ARGS:
        f.add_argument(flag, **kw)
    p.set_defaults(func=run)


#: The image-registration options: flag -> add_argument keywords.
_IMAGE_ARGS = (
    ("--fiducials", {"metavar": "FILE.mrk.json",
                     "help": "3D Slicer markups file of the fiducials (LPS or RAS)"}),
    ("--pointer", {"metavar": "FILE.json",
                   "help": "the same fiducials touched with a tracked pointer: JSON "
                           "{'points_mm': [[x, y, z], ...]} in the tracker frame, same order "
                           "(omit to record them now from --tracker, one Enter per fiducial)"}),
    ("--pointer-device", {"default": "PointerToTracker",
                          "help": "OpenIGTLink TRANSFORM name of the pointer (when recording)"}),
    ("--registration", {"metavar": "REG.json",
                        "help": "existing tracker -> base registration to add the image part "
                                "to"}),
    ("--scenario", {"metavar": "SCENARIO",
                    "help": "the patient's scenario in the images' coordinates (file, folder "
                            "or shipped name): also write it registered, its entry at the "
                            "measured robot base (default NAME.registered.yaml beside it; "
                            "the source is left as it is)"}),
    ("--scenario-out", {"metavar": "FILE.yaml",
                        "help": "name of the registered scenario (in the source scenario's "
                                "folder)"}),
)


def _floats_mm(text: str, flag: str) -> tuple[float, ...]:
    from tacter_ctrl.errors import InputError

    try:
        vals = tuple(float(x) * 1e-3 for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"{flag}: need a comma list of numbers (mm), got {text!r}") from None
    if not vals:
        raise InputError(f"{flag}: empty list")
    return vals


def _make_rig(spec: str, robot, seed: int):
    """The rig a ``--rig`` spec names (the shared factory)."""
    from hardware.factory import make_rig

    return make_rig(spec, robot, seed=seed)


def _make_tracker(spec: str | None, rig, device: str, seed: int):
    """The tracker a ``--tracker`` spec names (the shared factory); a pointer alone
    (``rig`` None) needs a real tracker."""
    from hardware.factory import default_tracker_spec, make_tracker, parse_tracker_spec
    from tacter_ctrl.errors import InputError

    if spec is None:
        if rig is None:
            raise InputError("--tracker: give 'igtl:HOST:PORT' or 'ndi[:PORT]' for the pointer")
        from hardware.capabilities import KnowsTrueTip

        spec = default_tracker_spec("sim" if isinstance(rig, KnowsTrueTip) else "serial:x")
    ts = parse_tracker_spec(spec)
    if ts.kind == "none":
        raise InputError("--tracker none: registration needs a tracker")
    if rig is None and ts.kind == "sim":
        raise InputError("--tracker sim needs --rig sim")
    return make_tracker(ts, rig, seed=seed + 1, igtl={"device": device})


def _pointer_points(args, n: int, labels):
    import json
    from pathlib import Path

    import numpy as np

    from tacter_ctrl.errors import InputError

    if args.pointer:
        try:
            P = np.array(json.loads(Path(args.pointer).read_text())["points_mm"], float)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"--pointer {args.pointer}: need JSON with 'points_mm' "
                             f"(n x 3, mm) ({type(exc).__name__}: {exc})") from None
        if P.shape != (n, 3) or not np.all(np.isfinite(P)):
            raise InputError(f"--pointer {args.pointer}: points_mm: need {n} x 3 finite "
                             f"numbers (one per fiducial), got shape {P.shape}")
        return P * 1e-3
    if not args.tracker or not args.tracker.startswith("igtl:"):
        raise InputError("--fiducials: give --pointer FILE.json, or --tracker igtl:HOST:PORT "
                         "to record the pointer now")
    import time

    tr = _make_tracker(args.tracker, None, args.pointer_device, 0)
    out = []
    with tr:
        for lab in labels:
            input(f"touch fiducial {lab} with the pointer, hold still, press Enter ")
            tr.read()
            t_end = time.monotonic() + 0.5
            pts = []
            while time.monotonic() < t_end:
                pts += [f.position for f in tr.read() if f.valid]
                time.sleep(0.01)
            if not pts:
                raise InputError(f"no valid pointer sample for {lab}: pointer out of view?")
            out.append(np.mean(pts, axis=0))
    return np.array(out)


def run(args) -> int:
    import math
    import sys
    import time

    from hardware.registration import (
        Registration,
        load_registration,
        read_markups,
        register_fiducials,
        register_tracker,
        robot_identity,
        save_registration,
    )
    from tacter_ctrl.errors import InputError
    from tacter_ctrl.robot_file import load_robot

    robot = load_robot(args.robot)
    for flag, v in (("--max-fre-mm", args.max_fre_mm), ("--max-tre-mm", args.max_tre_mm),
                    ("--roll-span-deg", args.roll_span_deg)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{flag} must be > 0, got {v}")
    if args.rolls < 1 or args.hold_out < 0:
        raise InputError("--rolls must be >= 1 and --hold-out >= 0")
    if (args.scenario or args.scenario_out) and not args.fiducials:
        raise InputError("--scenario: needs --fiducials (the image registration places the "
                         "scenario)")
    if args.scenario_out and not args.scenario:
        raise InputError("--scenario-out: give --scenario too")
    if args.rig is None and not (args.fiducials and args.registration):
        raise InputError("give --rig (tracker -> base registration), or --fiducials with "
                         "--registration REG.json (image registration only)")
    reg = None
    if args.registration:
        reg = load_registration(args.registration, robot)
    scen = _source_scenario(args) if args.scenario else None
    if args.rig is not None:
        from hardware.registration import default_poses
        from hardware.rig_config import rig_config
        from tacter_ctrl.model import TactModel

        cfg = rig_config(robot)
        poses = default_poses(cfg, args.rolls, math.radians(args.roll_span_deg),
                              _floats_mm(args.translations_mm, "--translations-mm"),
                              _floats_mm(args.insertions_mm, "--insertions-mm"))
        model = TactModel(robot)
        rig = _make_rig(args.rig, robot, args.seed)

        def progress(i, n):
            print(f"\rpose {i}/{n}", end="", file=sys.stderr, flush=True)

        with rig:
            tracker = _make_tracker(args.tracker, rig, args.tracker_device, args.seed)
            with tracker:
                reg = register_tracker(rig, tracker, model, robot, poses=poses,
                                       hold_out=args.hold_out, fit_offset=args.fit_offset,
                                       max_fre=args.max_fre_mm * 1e-3,
                                       max_tre=args.max_tre_mm * 1e-3, progress=progress)
            rig.stop()
        print(file=sys.stderr)
        tre = "n/a" if not math.isfinite(reg.tre) else f"{reg.tre * 1e3:.3f} mm"
        print(f"tracker -> base: FRE {reg.fre * 1e3:.3f} mm over {reg.n_poses} poses, "
              f"held-out TRE {tre} over {reg.n_held_out}")
        if args.fit_offset:
            print("sensor offset from the tip (tip frame): "
                  + " ".join(f"{x * 1e3:.3f}" for x in reg.tip_offset) + " mm")
    if args.fiducials:
        labels, P_img = read_markups(args.fiducials)
        Q = _pointer_points(args, len(P_img), labels)
        fr = register_fiducials(P_img, Q, labels)
        image = {"source": str(args.fiducials), "frame": "LPS",
                 "tracker_from_image_mm": _mm(fr.tracker_from_image),
                 "fre_mm": round(fr.fre * 1e3, 4),
                 "fiducial_errors_mm": {lab: round(float(e) * 1e3, 4)
                                        for lab, e in zip(labels, fr.errors, strict=True)},
                 "fle_estimate_mm": round(fr.fle_estimate * 1e3, 4),
                 "tre_centroid_mm": round(fr.tre_centroid * 1e3, 4)}
        M_bt = reg.base_from_tracker
        image["base_from_image_mm"] = _mm(M_bt @ fr.tracker_from_image)
        name, sha = robot_identity(robot)
        reg = Registration(reg.base_from_tracker, name, sha, reg.fre, reg.tre, reg.n_poses,
                           reg.n_held_out, reg.tip_offset, reg.per_pose_errors, image,
                           time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        print(f"image -> tracker: FRE {fr.fre * 1e3:.3f} mm over {len(labels)} fiducials, "
              f"TRE estimate at their centroid {fr.tre_centroid * 1e3:.3f} mm (Fitzpatrick)")
        for lab, e in zip(labels, fr.errors, strict=True):
            print(f"  {lab}: {e * 1e3:.3f} mm")
        if scen is not None:        # checked (it loads) and written before reg.json
            _write_scenario(args, scen, fr, reg)
    save_registration(reg, args.out)
    print(f"wrote {args.out}")
    return 0


def _source_scenario(args):
    """The ``--scenario`` to register, loaded (and its output name checked) before any
    pointer is recorded."""
    from tacter_ctrl.anatomy import load_scenario
    from tacter_ctrl.anatomy.registered import registered_output
    from tacter_ctrl.workflow import scenario_path

    src = scenario_path(args.scenario)
    registered_output(src, args.scenario_out)
    return load_scenario(src)


def _write_scenario(args, scen, fr, reg) -> None:
    """Write the registered scenario (entry = the measured robot base) and say where."""
    from pathlib import Path

    import numpy as np

    from hardware.registration import apply
    from tacter_ctrl.anatomy.registered import anatomy_from_lps, write_registered_scenario

    base_from_image = reg.base_from_tracker @ fr.tracker_from_image
    lps_from_anatomy = np.linalg.inv(anatomy_from_lps(scen))
    tre = {}
    if scen.targets:
        pts = apply(lps_from_anatomy, np.array([t.point for t in scen.targets]))
        tre = {t.name: round(float(e) * 1e3, 4)
               for t, e in zip(scen.targets, fr.tre_at(pts), strict=True)}
    img = reg.image
    prov = {"created": reg.created, "markups": str(Path(args.fiducials).resolve()),
            "pointer": (str(Path(args.pointer).resolve()) if args.pointer else
                        f"recorded from {args.tracker} ({args.pointer_device})"),
            "registration_file": str(Path(args.out).resolve()), "robot": reg.robot,
            "robot_sha256": reg.robot_sha256, "image_frame": "LPS",
            "base_from_image_mm": _mm(base_from_image),
            "fre_mm": img["fre_mm"], "fiducial_errors_mm": img["fiducial_errors_mm"],
            "fle_estimate_mm": img["fle_estimate_mm"],
            "tre_centroid_mm": img["tre_centroid_mm"], "tre_targets_mm": tre,
            "tracker_to_base_fre_mm": round(reg.fre * 1e3, 4),
            "tracker_to_base_tre_mm": (None if not np.isfinite(reg.tre)
                                       else round(reg.tre * 1e3, 4))}
    out, _, block = write_registered_scenario(
        scen.source, base_from_image, out=args.scenario_out, provenance=prov, scenario=scen)
    print(f"registered scenario: {out} (entry at the measured robot base, "
          f"{block['entry_shift_mm']:.2f} mm and {block['entry_tilt_deg']:.2f} deg from the "
          "planned one)")
    for name, e in tre.items():
        print(f"  TRE estimate at {name}: {e:.3f} mm")


def _mm(M):
    import numpy as np

    M = np.array(M, dtype=float)
    M[:3, 3] *= 1e3
    return M.tolist()
