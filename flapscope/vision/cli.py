"""``flapscope calibrate``: solve a stereo rig, or check one lens, from images of a target.

Prints the JSON report (flapscope.vision.calibration_report) on stdout; progress and errors
go to stderr. Exit codes: 0 solved; 1 refused (too few usable views, RMS over the bound:
the report says what was seen, stderr what to do); 2 bad input (a malformed option, a
file that is missing, unreadable or not of the spec).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from flapscope.formats import (
    CalibrationImages,
    FolderBundle,
    FormatError,
    Target,
    read_calibration_file,
    write_json,
)
from flapscope.formats.images import Image, ImageError, read_image
from flapscope.formats.models import TargetType
from flapscope.vision.calibration import (
    MAX_RMS_PX,
    MIN_VIEWS,
    CalibrationError,
    CameraCalibration,
    DistortionModel,
    Method,
    calibrate_camera_images,
    calibrate_stereo_images,
)

CAMERA_FORMAT = "flapscope.camera/1"
_TARGET_TYPES = ("chessboard", "circles", "acircles")
_DISTORTIONS = ("k1k2", "k1k2p1p2", "k1k2p1p2k3", "rational")

_DESCRIPTION = """\
Calibrate a stereo rig from a calibration-images file (formats.md): each camera with
cv2.calibrateCamera, then the pair with cv2.stereoCalibrate, then (--method bundle, the
default) a stereo bundle adjustment that refines both cameras' intrinsics and
distortion, R, T and every view's pose together (docs/calibration.md). Views whose
target is not found, or whose RMS reprojection error stands out (> 3 x the median and
> 0.5 px), are dropped and the report says why; so are single corners whose residual is
over 5 robust sigmas (view, camera, corner index and residual in "corners_dropped").
The report gives each rig parameter's standard deviation ("std"). The solved
calibration is written to --out (formats.md calibration.json, rms_px = the RMS of the
final solve, with the optional "covariance" and "std" of docs/calibration.md).
--method opencv stops at cv2.stereoCalibrate with the intrinsics fixed (or refined
there with --refine-intrinsics), every corner kept and no covariance.

With --camera-only, the arguments are images of one camera and --target says what they
show; --out then receives {"format": "flapscope.camera/1", "image_size", "K", "dist",
"rms_px"}.

A calibration with fewer than --min-views usable views (pairs) or an RMS over --max-rms
px is refused: exit code 1, the report on stdout, what to do on stderr.
"""


def parse_target(text: str) -> Target:
    """A target from TYPE:COLUMNS:ROWS:PITCH_MM, e.g. ``chessboard:9:6:25``."""
    parts = text.split(":")
    example = (
        "expected TYPE:COLUMNS:ROWS:PITCH_MM, e.g. chessboard:9:6:25 (TYPE chessboard, circles or acircles)"
    )
    if len(parts) != 4:
        raise argparse.ArgumentTypeError(f"{text!r}: {example}")
    kind, cols, rows, pitch = parts
    if kind not in _TARGET_TYPES:
        raise argparse.ArgumentTypeError(f"{text!r}: unknown target type {kind!r}; {example}")
    try:
        columns, nrows, pitch_mm = int(cols), int(rows), float(pitch)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: COLUMNS and ROWS must be whole numbers; {example}"
        ) from None
    if columns < 2 or nrows < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: COLUMNS and ROWS must be at least 2")
    if not pitch_mm > 0 or pitch_mm == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: PITCH_MM must be a positive number of millimetres")
    return Target(cast(TargetType, kind), columns, nrows, pitch_mm)


def register(subparsers: Any) -> None:
    """Add the ``calibrate`` subcommand to the ``flapscope`` parser."""
    p = subparsers.add_parser(
        "calibrate",
        help="solve the stereo calibration from target images (or check one camera)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="CALIBRATION_IMAGES_JSON, a calibration-images file; with --camera-only, IMAGES of one camera",
    )
    p.add_argument("--out", metavar="FILE", help="where to write the solved calibration (JSON)")
    p.add_argument("--camera-only", action="store_true", help="calibrate one camera from the images given")
    p.add_argument(
        "--target",
        type=parse_target,
        metavar="TYPE:COLUMNS:ROWS:PITCH_MM",
        help="the target in --camera-only images, e.g. chessboard:9:6:25 (inner corners) or acircles:4:11:20",
    )
    p.add_argument(
        "--max-rms",
        type=float,
        default=MAX_RMS_PX,
        metavar="PX",
        help=f"refuse a calibration whose RMS reprojection error is over PX (default {MAX_RMS_PX:g})",
    )
    p.add_argument(
        "--min-views",
        type=int,
        default=MIN_VIEWS,
        metavar="N",
        help=f"refuse a calibration with fewer than N usable views or pairs (default {MIN_VIEWS})",
    )
    p.add_argument(
        "--distortion",
        choices=_DISTORTIONS,
        default="k1k2p1p2k3",
        help="distortion model (default k1k2p1p2k3, OpenCV's 5 coefficients)",
    )
    p.add_argument(
        "--method",
        choices=("bundle", "opencv"),
        default=None,
        help="bundle: stereo bundle adjustment with covariance (the default); "
        "opencv: cv2.stereoCalibrate after each camera's own calibration",
    )
    intrinsics = p.add_mutually_exclusive_group()
    intrinsics.add_argument(
        "--refine-intrinsics",
        action="store_true",
        help="refine each camera's intrinsics in the stereo solve (what --method bundle does anyway; "
        "with --method opencv: cv2.CALIB_USE_INTRINSIC_GUESS)",
    )
    intrinsics.add_argument(
        "--fix-intrinsics",
        action="store_true",
        help="keep each camera's own intrinsics and solve only R, T (what --method opencv does by default)",
    )
    p.set_defaults(handler=run)


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _progress(what: str) -> Callable[[int, int], None] | None:
    if not sys.stderr.isatty():
        return None

    def show(done: int, total: int) -> None:
        end = "\n" if done == total else ""
        print(f"\r{what}: {done}/{total}", end=end, file=sys.stderr, flush=True)

    return show


def _print_report(report: dict[str, Any]) -> None:
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")


def run(args: argparse.Namespace) -> int:
    """Handle ``flapscope calibrate``; returns the exit code."""
    if args.max_rms is None or not args.max_rms > 0:
        return _error(f"--max-rms must be a positive number of pixels, not {args.max_rms}")
    if args.min_views < 3:
        return _error(f"--min-views must be at least 3, not {args.min_views}")
    options: dict[str, Any] = {
        "distortion": cast(DistortionModel, args.distortion),
        "min_views": args.min_views,
        "max_rms_px": args.max_rms,
    }
    if args.camera_only:
        return _run_camera(args, options)
    if args.target is not None:
        return _error("--target is for --camera-only; a calibration-images file names its own target")
    if len(args.inputs) != 1:
        return _error(
            f"expected one calibration-images file, got {len(args.inputs)} arguments "
            "(use --camera-only to calibrate one camera from images)"
        )
    return _run_stereo(Path(args.inputs[0]), args, options)


def _run_stereo(path: Path, args: argparse.Namespace, options: dict[str, Any]) -> int:
    if not path.is_file():
        return _error(f"{path}: no such file")
    bundle = FolderBundle(path.parent)
    try:
        images = read_calibration_file(bundle, path.name, display=str(path))
    except FormatError as exc:
        print(f"{path}: {len(exc.issues)} problem(s):", file=sys.stderr)
        for issue in exc.issues:
            print(f"  {issue}", file=sys.stderr)
        return 2
    if not isinstance(images, CalibrationImages):
        return _error(f"{path}: is a solved calibration already, not a calibration-images file")
    try:
        result = calibrate_stereo_images(
            images,
            bundle,
            unreadable="raise",
            progress=_progress("detecting the target"),
            method=cast(Method, args.method or "bundle"),
            refine_intrinsics=True if args.refine_intrinsics else False if args.fix_intrinsics else None,
            **options,
        )
    except ImageError as exc:
        return _error(str(exc))
    except CalibrationError as exc:
        if exc.report is not None:
            _print_report(exc.report.to_dict())
        print(f"refused: {exc}", file=sys.stderr)
        return 1
    report = result.report.to_dict()
    if args.out:
        write_json(args.out, result.calibration.to_dict())
        report["written"] = str(args.out)
    _print_report(report)
    return 0


def _read_images(paths: list[str]) -> list[tuple[str, Image]] | str:
    images: list[tuple[str, Image]] = []
    for name in paths:
        p = Path(name)
        if not p.is_file():
            return f"{name}: no such file"
        try:
            images.append((name, read_image(FolderBundle(p.parent), p.name)))
        except ImageError as exc:
            return f"{name}: cannot be read as an image ({exc})"
    return images


def _run_camera(args: argparse.Namespace, options: dict[str, Any]) -> int:
    if args.target is None:
        return _error("--camera-only needs --target TYPE:COLUMNS:ROWS:PITCH_MM, e.g. chessboard:9:6:25")
    for flag, given in (
        ("--refine-intrinsics", args.refine_intrinsics),
        ("--fix-intrinsics", args.fix_intrinsics),
        ("--method", args.method is not None),
    ):
        if given:
            return _error(f"{flag} is for the stereo solve, not --camera-only")
    images = _read_images(list(args.inputs))
    if isinstance(images, str):
        return _error(images)
    try:
        result: CameraCalibration = calibrate_camera_images(
            images, args.target, progress=_progress("detecting the target"), **options
        )
    except CalibrationError as exc:
        if exc.report is not None:
            _print_report(exc.report.to_dict())
        print(f"refused: {exc}", file=sys.stderr)
        return 1
    report = result.report.to_dict()
    report["target"] = args.target.to_dict()
    if args.out:
        write_json(
            args.out,
            {
                "format": CAMERA_FORMAT,
                "image_size": list(result.image_size),
                **result.model.to_dict(),
                "rms_px": result.rms_px,
            },
        )
        report["written"] = str(args.out)
    _print_report(report)
    return 0
