"""The ``flapscope`` command (../shared/spec/api.md, Commands).

Each subcommand lives in its own ``register_*`` function so that the parser stays a
table of contents; the work is done by the library, never here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import zipfile
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points
from pathlib import Path

from flapscope.formats import CalibrationImages, FormatError, read_campaign

Handler = Callable[[argparse.Namespace], int]

# Subcommands of the library's own modules: (module, register function name). Each
# function adds its subparser and sets ``handler``. The platform (serve, worker, token)
# adds its commands through the "flapscope.commands" entry-point group, so that this
# library never imports the web or queue layers.
_EXTENSIONS: tuple[tuple[str, str], ...] = (
    ("flapscope.synth.cli", "register"),
    ("flapscope.vision.cli", "register"),
    ("flapscope.pipeline_cli", "register"),
)
ENTRY_POINT_GROUP = "flapscope.commands"


def _cmd_validate(args: argparse.Namespace) -> int:
    root = Path(args.campaign_dir)
    if not root.exists():
        print(f"error: {root}: no such folder or archive", file=sys.stderr)
        return 2
    try:
        cb = read_campaign(root)
    except FormatError as exc:
        print(f"{root}: {len(exc.issues)} problem(s):", file=sys.stderr)
        for issue in exc.issues:
            print(f"  {issue}", file=sys.stderr)
        return 1
    except (FileNotFoundError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except zipfile.BadZipFile as exc:
        print(f"error: {root}: is not a readable zip archive ({exc})", file=sys.stderr)
        return 2
    c = cb.campaign
    r = c.rotor
    print(f"campaign {c.name!r}: valid")
    print(
        f"  rotor: R {r.tip_radius_mm:g} mm, hinge {r.hinge_offset_mm:g} mm, "
        f"{r.blade_count} blades, {r.rotation}"
    )
    blades = sorted({m.blade for m in c.markers})
    guides = [m for m in c.markers if m.guide]
    named = "".join(f"; guide marker {m.id} names blade {m.blade}" for m in guides)
    print(f"  markers: {len(c.markers)} on blade(s) {', '.join(map(str, blades))}{named}")
    print(f"  azimuths a revolution: {c.azimuths_per_rev}, azimuth 0 at {c.azimuth0_deg:g} deg")
    if isinstance(cb.calibration, CalibrationImages):
        t = cb.calibration.target
        print(
            f"  calibration: images to solve ({len(cb.calibration.pairs)} pairs of a "
            f"{t.type} {t.columns}x{t.rows}, pitch {t.pitch_mm:g} mm)"
        )
    else:
        rms = "" if cb.calibration.rms_px is None else f", RMS {cb.calibration.rms_px:.3f} px"
        print(f"  calibration: solved (baseline {cb.calibration.baseline_mm:.1f} mm{rms})")
    print(f"  sessions: {len(cb.sessions)}")
    for e in cb.sessions:
        s = e.session
        approach = f" ({s.collective_approach})" if s.collective_approach else ""
        print(
            f"    {s.label}: {s.role}, {s.rotor_speed_rpm:g} r/min, collective "
            f"{s.collective_deg:g} deg{approach}, cyclic {s.cyclic_deg:g} deg, "
            f"{len(s.frames)} frames over {s.revolutions} revolutions"
        )
    for w in cb.warnings:
        print(f"  warning: {w}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flapscope",
        description=(
            "Measure helicopter rotor blade flap from stereo images: validate and "
            "synthesise campaigns, calibrate the rig, process sessions, serve the platform."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    v = sub.add_parser(
        "validate",
        help="check a campaign folder against the interchange formats",
        description=(
            "Check a campaign folder or zip (campaign.json, its calibration file, "
            "sessions/<label>/session.json and every image they name) against "
            "formats.md. Prints a summary when it is valid; otherwise lists every "
            "problem as 'file: field: what is wrong' and exits 1."
        ),
    )
    v.add_argument("campaign_dir", metavar="CAMPAIGN_DIR", help="campaign folder or zip archive")
    v.set_defaults(handler=_cmd_validate)
    for module_name, func in _EXTENSIONS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and module_name.startswith(exc.name):
                continue
            raise
        getattr(module, func)(sub)
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            register = ep.load()
        except ModuleNotFoundError as exc:
            # The library installed without the platform's packages: its commands are absent.
            if exc.name is not None and ep.module.startswith(exc.name):
                continue
            raise
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except BrokenPipeError:
        # The reader went away (`flapscope validate ... | head`): not an error of ours.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
