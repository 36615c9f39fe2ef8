"""The tiny synthetic campaign of the integration tests: the ``small`` preset's rig with
three of its states (the reference, 4 deg collective approached from below, and the same
with 1 deg cyclic) and two revolutions, so a whole campaign renders in seconds and
processes in well under a minute on two cores. Its blade has an aft partner for every third
marker and twists (flapscope.synth.torsion), so that every result kind, torsion's too, is
in it."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from flapscope.synth.campaign import write_campaign
from flapscope.synth.config import preset
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.torsion import with_torsion

LABELS = ("50rpm-col0", "750rpm-col4-down", "750rpm-col4-down-cyc1.0")


def write_tiny_campaign(
    out: Path, *, solved: bool = True, revolutions: int = 2, torsion: bool = True
) -> Path:
    """Render the tiny campaign into ``out``; ``solved`` points campaign.json at the true
    calibration.json (no calibration to solve) instead of calibration-images.json; ``torsion``
    False keeps the small preset's one line of markers."""
    p = preset("small")
    states = tuple(s for s in p.states if s.label in LABELS)
    rig = SyntheticRig(
        replace(p.rig, calibration_pairs=8 if not solved else 4),
        with_torsion(p.rotor) if torsion else p.rotor,
        p.flap,
        states,
        seed=0,
        name="synth-tiny",
        options=replace(p.options, revolutions=revolutions),
    )
    write_campaign(out, preset="small", revolutions=revolutions, seed=0, workers=2, rig=rig)
    if solved:
        spec = json.loads((out / "campaign.json").read_text())
        spec["calibration"] = "calibration.json"
        (out / "campaign.json").write_text(json.dumps(spec, indent=2) + "\n")
    return out
