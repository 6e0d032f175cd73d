"""``tacter log show FILE`` / ``tacter log export FILE``: rig-session telemetry (mcap)."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser("log", help="inspect and export rig-session logs (mcap)",
                              description="Summarise, plot and export telemetry logs written "
                                          "by rig sessions (frames, commands, events).")
    sub = p.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    s = sub.add_parser("show", help="print a summary and write PNG traces")
    s.add_argument("file", help="mcap log")
    s.add_argument("--png-dir", default=None,
                   help="folder for the PNG traces (default: next to the log)")
    s.add_argument("--no-png", action="store_true", help="summary only")
    s.set_defaults(func=run)
    e = sub.add_parser("export", help="export to CSV files (SI units)")
    e.add_argument("file", help="mcap log")
    e.add_argument("--csv", required=True, help="output folder for frames/commands/events.csv")
    e.set_defaults(func=run)
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from hardware.telemetry import export_csv, plot_traces, read_log, summarize

    log = read_log(args.file)
    if args.log_command == "show":
        print(summarize(log))
        if not args.no_png:
            out = Path(args.png_dir) if args.png_dir else Path(args.file).parent
            for p in plot_traces(log, out):
                print(f"wrote {p}")
    else:
        for p in export_csv(log, args.csv):
            print(f"wrote {p}")
    return 0
