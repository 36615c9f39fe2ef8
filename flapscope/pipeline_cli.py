"""`flapscope process CAMPAIGN_DIR --out OUT_DIR` (formats.md, Exports)."""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from pathlib import Path
from typing import Any


def _cmd_process(args: argparse.Namespace) -> int:
    from flapscope.formats import FormatError
    from flapscope.pipeline import ProcessingError
    from flapscope.process import process_campaign
    from flapscope.vision.calibration_report import CalibrationError

    try:
        summary = process_campaign(
            Path(args.campaign_dir),
            Path(args.out),
            workers=args.workers,
            progress=not args.quiet,
            mode_order=args.order,
        )
    except FormatError as exc:
        print(f"{args.campaign_dir}: cannot be processed, {len(exc.issues)} problem(s):", file=sys.stderr)
        for issue in exc.issues:
            print(f"  {issue}", file=sys.stderr)
        return 1
    except (ProcessingError, CalibrationError) as exc:
        print(f"{args.campaign_dir}: cannot be processed: {exc}", file=sys.stderr)
        return 1
    except (FileNotFoundError, NotADirectoryError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except zipfile.BadZipFile as exc:
        print(f"error: {args.campaign_dir}: is not a readable zip archive ({exc})", file=sys.stderr)
        return 2
    failed = _print_summary(summary)
    if failed:
        print(f"{failed} session(s) could not be processed; see above", file=sys.stderr)
        return 1
    return 0


def _print_summary(summary: dict[str, Any]) -> int:
    """Print each session's outcome; the number of sessions that failed."""
    failed = 0
    for s in summary["sessions"]:
        skipped = s["frames_skipped"]
        extra = f", {len(skipped)} frame(s) skipped" if skipped else ""
        print(f"{s['label']}: {s['role']}, {s['frames_used']} frames used{extra}")
        for sk in skipped:
            print(f"  skipped {sk['frame']}: {sk['reason']}")
        for w in (s.get("hub_frame") or {}).get("warnings", []):
            print(f"  warning: {w}")
        if "error" in s:
            failed += 1
            print(f"  failed: {s['error']}", file=sys.stderr)
    print(json.dumps({"out": summary["out"], "wall_s": summary["wall_s"]}))
    return failed


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is less than 1")
    return value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "process",
        help="process a campaign folder: calibration, hub frame, flap, fits",
        description=(
            "Process the reference session and then every measurement session of a "
            "campaign folder (formats.md, Exports layout). Calibrates from the images when "
            "the campaign has no solved calibration. Writes OUT_DIR/<label>/flap.csv (the "
            "spec's columns), modes.csv, laws.json, leadlag.csv and points.csv for each "
            "session, and OUT_DIR/cyclic.csv, hub_frame.json and summary.json. Bad frames "
            "are reported and skipped."
        ),
    )
    p.add_argument("campaign_dir", metavar="CAMPAIGN_DIR", help="campaign folder or zip archive")
    p.add_argument("--out", required=True, metavar="OUT_DIR", help="folder to write the exports into")
    p.add_argument(
        "--workers", type=_at_least_one, default=None, help="processes measuring frames (default: every core)"
    )
    p.add_argument(
        "--order", type=_at_least_one, default=4, help="polynomial order of the flap mode fits (default 4)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(handler=_cmd_process)
