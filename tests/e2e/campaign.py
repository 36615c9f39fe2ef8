"""The e2e campaign: the ``small`` preset's rig with four states and two revolutions (the
reference, 4 deg collective approached from below and from above, and 4 deg (down) with 1 deg
cyclic), so that it has cyclic deltas and a sweep with both approaches; and a fifth state,
8 deg collective, rendered beside them but left out of the campaign upload (the upload test
sends it through the page). Every blade is marked (blade 0 with its guide marker), so that the
pages compare them; campaign.json sets a track-split tolerance of ``TOLERANCE_MM``."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from flapscope.synth.campaign import write_campaign
from flapscope.synth.config import BladesConfig, State, preset
from flapscope.synth.measured import simulated_calibration
from flapscope.synth.rig import SyntheticRig

REFERENCE = "50rpm-col0"
DOWN = "750rpm-col4-down"
UP = "750rpm-col4-up"
CYCLIC = "750rpm-col4-down-cyc1.0"
UPLOADED = "750rpm-col8"  # rendered, but uploaded through the page by the upload test
STREAMED_FROM = UP  # its frames are streamed again, pair by pair, as a new session
REVOLUTIONS = 2
TOLERANCE_MM = 2.5


def write_e2e_campaign(out: Path) -> Path:
    """Render the e2e campaign into ``out``. campaign.json points at the true calibration.json,
    to which the covariance (and std) of a bundle adjustment of the same rig is added (solved
    from its 12 poses' true corners plus 0.04 px noise, without rendering): the platform then
    has a calibration whose uncertainty enters every result's budget, as a solved one does."""
    p = preset("small")
    states = (
        State.make(50, 0, role="reference"),
        State.make(750, 4, approach="down"),
        State.make(750, 4, approach="up"),
        State.make(750, 4, approach="down", cyclic_deg=1.0),
        State.make(750, 8),
    )
    rig = SyntheticRig(
        replace(p.rig, calibration_pairs=4),
        p.rotor,
        p.flap,
        states,
        seed=0,
        name="synth-e2e",
        options=replace(p.options, revolutions=REVOLUTIONS),
        blades=BladesConfig(marked=4),
    )
    write_campaign(out, preset="small", revolutions=REVOLUTIONS, seed=0, workers=2, rig=rig)
    spec = json.loads((out / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    spec["track"] = {"station_r_over_R": 0.95, "tolerance_mm": TOLERANCE_MM}
    (out / "campaign.json").write_text(json.dumps(spec, indent=2) + "\n")
    solved = simulated_calibration(rig, pairs=12, noise_px=0.04, rng=np.random.default_rng(0))
    true = json.loads((out / "calibration.json").read_text())
    assert solved.covariance is not None
    true["covariance"] = solved.covariance.to_dict()
    true["std"] = solved.parameter_std
    (out / "calibration.json").write_text(json.dumps(true, indent=2) + "\n")
    return out


def zip_tree(root: Path, *, skip: tuple[str, ...] = ()) -> bytes:
    """A zip of every file under ``root`` except truth/ and the paths starting with ``skip``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for p in sorted(root.rglob("*")):
            rel = p.relative_to(root).as_posix()
            if p.is_file() and not rel.startswith(("truth/", *skip)):
                zf.write(p, rel)
    return buf.getvalue()
