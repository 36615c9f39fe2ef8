"""`flapscope process CAMPAIGN_DIR --out OUT_DIR` (formats.md, Exports) and `flapscope doctor CAMPAIGN_DIR`."""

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
            station_r_over_R=args.track_station,
            reference_blade=None if args.track_reference in (None, "mean") else int(args.track_reference),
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


def _cmd_doctor(args: argparse.Namespace) -> int:
    from flapscope.doctor import diagnose
    from flapscope.formats import CalibrationImages, FormatError, read_campaign
    from flapscope.formats.images import ImageError, read_image
    from flapscope.pipeline import probe_frames, solve_calibration

    try:
        cb = read_campaign(Path(args.campaign_dir), check_files=False)
    except FormatError as exc:
        print(f"{args.campaign_dir}: {len(exc.issues)} problem(s):", file=sys.stderr)
        for issue in exc.issues:
            print(f"  {issue}", file=sys.stderr)
        return 1
    except (FileNotFoundError, NotADirectoryError, zipfile.BadZipFile) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    calibration, error = None, None
    if isinstance(cb.calibration, CalibrationImages):
        try:
            calibration, _ = solve_calibration(cb.calibration, cb.calibration_bundle)
        except ValueError as exc:
            error = str(exc)
    else:
        calibration = cb.calibration
    ref = cb.reference
    frames = []
    problems = []
    if ref is not None:
        for f in probe_frames(ref.session.frames, cb.campaign.azimuths_per_rev, count=args.frames):
            try:
                frames.append((f.left, read_image(ref.bundle, f.left), read_image(ref.bundle, f.right)))
            except ImageError as exc:
                problems.append(str(exc))
    d = diagnose(
        cb.campaign, calibration, None if ref is None else ref.session, frames, calibration_error=error
    )
    if args.json:
        print(json.dumps({**d.to_dict(), "unreadable": problems}, indent=2))
    else:
        print(d.text())
        for p in problems:
            print(f"warning: {p}")
    return 0 if d.ok else 1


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


def _station(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text}: the station r/R must be in (0, 1]")
    return v


def _reference(text: str) -> str:
    if text == "mean" or (text.isdigit() and int(text) >= 0):
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: give a blade number (0, 1, ...) or 'mean'")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "process",
        help="process a campaign folder: calibration, hub frame, flap, fits",
        description=(
            "Process the reference session and then every measurement session of a "
            "campaign folder (formats.md, Exports layout). Calibrates from the images when "
            "the campaign has no solved calibration. Writes OUT_DIR/<label>/flap.csv (the "
            "spec's columns), modes.csv, laws.json, leadlag.csv and points.csv for each "
            "session (with several marked blades, each blade's in flap_blades.csv and friends, "
            "and the blades compared in track.csv and rotor.json), and OUT_DIR/cyclic.csv, "
            "tpp.csv, hub_frame.json and summary.json. Bad frames are reported and skipped."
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
    p.add_argument(
        "--track-station",
        type=_station,
        default=None,
        metavar="R_OVER_R",
        help="the station r/R of track heights and flap angles (default: campaign.json track, or 0.95)",
    )
    p.add_argument(
        "--track-reference",
        type=_reference,
        default=None,
        metavar="BLADE|mean",
        help="split the track against this blade, or 'mean' the blades' mean (default: campaign.json track, or mean)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(handler=_cmd_process)
    d = sub.add_parser(
        "doctor",
        help="check a campaign before processing it: rig geometry, first reference frames, warnings",
        description=(
            "Check that a campaign will work before processing it: the rig's geometry from its "
            "calibration (solved from its images if need be: baseline, the angle between the optical "
            "axes and where they cross), the scene measured from the first reference frames (marker "
            "sizes in pixels, depths, the depth resolution at the rotor), each probed frame's markers "
            "and pairs, and a plain warning for anything that will not work. Exits 1 if something will "
            "not work."
        ),
    )
    d.add_argument("campaign_dir", metavar="CAMPAIGN_DIR", help="campaign folder or zip archive")
    d.add_argument("--frames", type=_at_least_one, default=8, help="reference frames to probe (default 8)")
    d.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    d.set_defaults(handler=_cmd_doctor)
