"""Quick campaigns with every blade marked, for the tests of the blade comparisons.

A rig of the zoo at its small size with every blade marked (blade 0 with its guide marker),
the true calibration (these tests are about the rotor, not the calibration), two revolutions
of each state (type A U95 needs two), every azimuth (the tip-path plane and the track need
the whole revolution), no dropped frames.
"""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

from flapscope.synth.campaign import write_campaign
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.zoo import zoo_rig

REVOLUTIONS = 2


def blade_rig(
    name: str, labels: tuple[str, ...], *, seed: int = 5, revolutions: int = REVOLUTIONS
) -> SyntheticRig:
    """Zoo rig ``name`` (small) with every blade marked and the states ``labels``."""
    z = zoo_rig(name, "small", seed=seed, marked_blades=0)
    states = tuple(s for s in z.states if s.label in labels)
    return SyntheticRig(
        replace(z.rig, calibration_pairs=1, target_supersample=4),
        z.rotor,
        z.flap,
        states,
        seed=seed,
        name=f"blades-{name}",
        options=replace(z.options, revolutions=revolutions, drop_rate=0.0),
        blades=z.blades,
    )


def write_blade_campaign(
    out: Path, name: str, labels: tuple[str, ...], *, revolutions: int = REVOLUTIONS
) -> SyntheticRig:
    """Render the campaign into ``out``, its campaign.json pointing at the true calibration."""
    rig = blade_rig(name, labels, revolutions=revolutions)
    write_campaign(out, preset="small", revolutions=revolutions, seed=rig.seed, workers=2, rig=rig)
    camp = json.loads((out / "campaign.json").read_text())
    camp["calibration"] = "calibration.json"
    (out / "campaign.json").write_text(json.dumps(camp, indent=2))
    return rig


def rotor_truth(campaign: Path) -> dict[str, Any]:
    """truth/rotor.json by session label."""
    doc = json.loads((campaign / "truth" / "rotor.json").read_text())
    return {s["session"]: s for s in doc["sessions"]}


def track_truth(campaign: Path) -> dict[tuple[str, int, int], dict[str, str]]:
    """truth/track.csv's rows by (session, disk azimuth index, blade)."""
    with open(campaign / "truth" / "track.csv", newline="") as fh:
        return {(r["session"], int(r["azimuth_index"]), int(r["blade"])): r for r in csv.DictReader(fh)}
