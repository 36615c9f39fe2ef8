"""``flapscope synth``: render synthetic campaigns with their ground truth."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from flapscope.synth.config import PRESETS
from flapscope.synth.zoo import rig_names


def _cmd_campaign(args: argparse.Namespace) -> int:
    from flapscope.synth.campaign import write_campaign
    from flapscope.synth.zoo import zoo_rig

    out = Path(args.out)
    # Only a campaign of several marked blades names them (the one-blade call is as it was).
    marked = {} if args.blades == 1 else {"marked_blades": args.blades}
    try:
        rig = zoo_rig(args.rig, args.preset, seed=args.seed, **marked)
        if args.torsion:
            from flapscope.synth.torsion import torsion_rig

            rig = torsion_rig(rig)
        write_campaign(
            out,
            preset=args.preset,
            revolutions=args.revolutions,
            seed=args.seed,
            workers=args.workers,
            progress=not args.quiet,
            rig=rig,
        )
    except (FileExistsError, ValueError) as exc:  # a bad --blades too
        print(f"error: {exc}", file=sys.stderr)
        return 2
    extra = ", with torsion" if args.torsion else ""
    blades = "" if args.blades == 1 else f", {args.blades or 'all'} blades marked"
    print(
        f"wrote {out} (rig {args.rig}{extra}, preset {args.preset}, seed {args.seed}{blades}); "
        f"truth in {out / 'truth'}"
    )
    return 0


def register(subparsers: Any) -> None:
    """Add ``synth`` and its ``campaign`` subcommand to the ``flapscope`` parser."""
    synth = subparsers.add_parser(
        "synth",
        help="render synthetic campaigns with ground truth",
        description=(
            "The synthetic rig: a stereo pair looking at a rotor that flaps by a physical "
            "model (the paper's rig under a 4-blade rotor, or another rig of the zoo), "
            "rendered by exact ray casting through the lens model, with every true "
            "position, flap and calibration written beside the images."
        ),
    )
    sub = synth.add_subparsers(dest="synth_command", metavar="SUBCOMMAND")
    sub.required = True
    c = sub.add_parser(
        "campaign",
        help="write a campaign folder with calibration images, sessions and truth",
        description=(
            "Write OUT in the Exports layout of formats.md: campaign.json, "
            "calibration-images.json with calib/*.png, the true calibration.json beside it, "
            "sessions/<label>/session.json with left/ and right/ PNGs, and truth/ "
            "(docs/synth-truth.md). Preset 'paper' is the paper's 15 states of Table 1 at "
            "2048 x 2048, 100 revolutions each (about 27,000 image pairs: pass --revolutions "
            "for less); 'small' is 5 states at 1024 x 1024, 2 revolutions, for tests and the "
            "demo. --rig picks another rig of the zoo (docs/synth-truth.md): the preset then "
            "gives its states and revolutions, and 'small' a reduced image size with the same "
            "field. The same seed gives the same bytes, whatever the number of workers."
        ),
    )
    c.add_argument("out", metavar="OUT", help="folder to create (must not exist or be empty)")
    c.add_argument("--preset", choices=PRESETS, default="small", help="size and states (default: small)")
    c.add_argument(
        "--rig",
        choices=rig_names(),
        default="paper",
        metavar="NAME",
        help=f"the rig: {', '.join(rig_names())} (default: paper, the paper's rig)",
    )
    c.add_argument(
        "--revolutions", type=int, default=None, help="revolutions a session (default: the preset's)"
    )
    c.add_argument(
        "--blades",
        type=int,
        default=1,
        metavar="N",
        help=(
            "mark N blades (default 1, blade 0 alone, as the paper; 0: every blade): each flies with its own "
            "pitch, lag and bending offsets, and blade 0 carries a guide marker (docs/synth-truth.md)"
        ),
    )
    c.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    c.add_argument("--workers", type=int, default=None, help="rendering processes (default: every core)")
    c.add_argument(
        "--torsion",
        action="store_true",
        help="add an aft partner to every third marker (campaign.json markers[].chord_mm) and let the "
        "blade twist: built-in and elastic twist, truth/torsion.csv (docs/synth-truth.md)",
    )
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(handler=_cmd_campaign)
