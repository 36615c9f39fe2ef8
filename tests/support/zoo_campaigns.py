"""Quick campaigns of the synthetic rig zoo (flapscope.synth.zoo) for the rig-generality tests.

Each rig at its small size, 8 calibration pairs, its reference session at 6 azimuths and
its 8 deg collective state at 4, one revolution each: about 20 stereo pairs a rig, so
that every rig of the zoo renders, calibrates and processes in a few seconds.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np

from flapscope.synth.campaign import write_campaign
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.zoo import zoo_rig

CALIBRATION_PAIRS = 8
STATES = ("50rpm-col0", "750rpm-col8")
REFERENCE_AZIMUTHS = 6
MEASURED_AZIMUTHS = 4


def quick_rig(name: str, *, seed: int = 7) -> SyntheticRig:
    """The zoo rig ``name`` at its small size with the quick campaign's states and options."""
    z = zoo_rig(name, "small", seed=seed)
    states = tuple(s for s in z.states if s.label in STATES)
    options = replace(z.options, revolutions=1, drop_rate=0.0)
    return SyntheticRig(
        replace(z.rig, calibration_pairs=CALIBRATION_PAIRS, target_supersample=8),
        z.rotor,
        z.flap,
        states,
        seed=seed,
        name=name,
        options=options,
    )


def azimuths(n_az: int, count: int) -> tuple[int, ...]:
    """``count`` azimuth indices spread over a revolution of ``n_az``."""
    return tuple(int(i) for i in np.unique(np.round(np.linspace(0, n_az, count, endpoint=False)).astype(int)))


def write_quick_campaign(out: Path, name: str, *, seed: int = 7) -> SyntheticRig:
    """Render the quick campaign of rig ``name`` into ``out`` (calibration images to solve)."""
    rig = quick_rig(name, seed=seed)
    n_az = rig.rotor.azimuths_per_rev
    # The reference's azimuths; the measured state's are a subset of them (flap needs both).
    ref = azimuths(n_az, REFERENCE_AZIMUTHS)
    write_campaign(out, preset="small", revolutions=1, seed=seed, workers=2, rig=rig, azimuths=ref)
    return rig


def truth_flap(campaign: Path) -> dict[tuple[str, int, int], float]:
    """flap_expected_mm of truth/flap.csv by (session, azimuth index, marker id)."""
    with open(campaign / "truth/flap.csv", newline="") as fh:
        return {
            (r["session"], int(r["azimuth_index"]), int(r["marker_id"])): float(r["flap_expected_mm"])
            for r in csv.DictReader(fh)
        }
