"""Every rig of the zoo at full size: calibration and flap against the truth, in one table.

Each rig of flapscope.synth.zoo is rendered at its full size (2 to 5 MP) with 20
calibration pairs, its reference session and two measurement states (4 deg of collective
from below and 8 deg), FLAPSCOPE_BENCH_REVOLUTIONS (8) revolutions each, into
var/bench/rigs/<rig>, measured, and removed again (up to 12 GB a rig at 8 revolutions;
FLAPSCOPE_BENCH_KEEP=1 keeps them for later runs). Then, per rig, in this run:

- the calibration from the rig's own images, ours (the stereo bundle adjustment) and
  OpenCV's plain default (calibrateCamera per camera, stereoCalibrate with
  CALIB_USE_INTRINSIC_GUESS) as the baseline, each against the true calibration: the worst
  focal length and principal point of the two cameras (px), R (deg), T (mm);
- flap RMS error against truth/flap.csv (flap_expected_mm: the mean of the rendered true
  flap over the revolutions) over every measurement session, from the rig's own
  calibration (ours) and from the true calibration.

Target (issue 9): every rig <= 0.25 mm from its own calibration images; aim 0.15 mm.
FLAPSCOPE_BENCH_RIGS picks rigs (comma-separated names).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flapscope.formats import read_campaign, write_json
from flapscope.process import process_campaign
from flapscope.synth.campaign import write_campaign
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.zoo import rig_names, zoo_rig
from flapscope.vision.calibration import calibrate_stereo_images

STATES = ("50rpm-col0", "750rpm-col4-down", "750rpm-col8")


def _rig(name: str, revolutions: int) -> SyntheticRig:
    z = zoo_rig(name, "paper", seed=11)
    states = tuple(s for s in z.states if s.label in STATES)
    return SyntheticRig(
        replace(z.rig, calibration_pairs=20),
        z.rotor,
        z.flap,
        states,
        seed=11,
        name=f"bench-{name}",
        options=replace(z.options, revolutions=revolutions),
    )


def _campaign(name: str, revolutions: int) -> tuple[Path, SyntheticRig]:
    rig = _rig(name, revolutions)
    root = Path("var/bench/rigs") / f"{name}-r{revolutions}"
    if not (root / "campaign.json").is_file():
        shutil.rmtree(root, ignore_errors=True)
        print(f"  rendering {name} into {root} (once) ...", file=sys.stderr, flush=True)
        write_campaign(root, preset="paper", revolutions=revolutions, seed=11, workers=None, rig=rig)
    return root, rig


def _errors(found: object, truth: object) -> tuple[float, float, float, float]:
    import cv2

    from flapscope.formats import Calibration

    assert isinstance(found, Calibration) and isinstance(truth, Calibration)
    f = max(
        abs(a.K[i][i] - b.K[i][i])
        for a, b in ((found.left, truth.left), (found.right, truth.right))
        for i in (0, 1)
    )
    c = max(
        float(np.hypot(a.K[0][2] - b.K[0][2], a.K[1][2] - b.K[1][2]))
        for a, b in ((found.left, truth.left), (found.right, truth.right))
    )
    r = float(np.degrees(np.linalg.norm(cv2.Rodrigues(found.R_array @ truth.R_array.T)[0])))
    t = float(np.linalg.norm(found.T_array - truth.T_array))
    return f, c, r, t


def _flap_rms(campaign: Path, out: Path, summary: dict) -> float:
    with open(campaign / "truth/flap.csv", newline="") as fh:
        truth = {
            (r["session"], int(r["azimuth_index"]), int(r["marker_id"])): float(r["flap_expected_mm"])
            for r in csv.DictReader(fh)
        }
    err: list[float] = []
    for s in summary["sessions"]:
        if s["role"] != "measurement" or "error" in s:
            continue
        with open(out / s["label"] / "flap.csv", newline="") as fh:
            err += [
                float(r["flap_mm"]) - truth[(s["label"], int(r["azimuth_index"]), int(r["marker_id"]))]
                for r in csv.DictReader(fh)
            ]
    return float(np.sqrt(np.mean(np.square(err)))) if err else float("nan")


def _process(campaign: Path, calibration: dict, tag: str) -> float:
    """Flap RMS error of the campaign processed with ``calibration`` (a calibration.json dict).

    The campaign folder points at it for the run (campaign.json is restored after): bundles
    follow no symlinked folder, so the rendered sessions cannot be linked from elsewhere.
    """
    spec_path = campaign / "campaign.json"
    original = spec_path.read_text()
    write_json(campaign / f"calibration-{tag}.json", calibration)
    spec = json.loads(original)
    spec["calibration"] = f"calibration-{tag}.json"
    try:
        spec_path.write_text(json.dumps(spec))
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "out"
            summary = process_campaign(campaign, out, progress=False)
            return _flap_rms(campaign, out, summary)
    finally:
        spec_path.write_text(original)


def main() -> None:
    revolutions = int(os.environ.get("FLAPSCOPE_BENCH_REVOLUTIONS", "8"))
    chosen = os.environ.get("FLAPSCOPE_BENCH_RIGS")
    names = [n for n in rig_names() if chosen is None or n in chosen.split(",")]
    print(f"zoo rigs at full size, {revolutions} revolutions, states {', '.join(STATES)}")
    print(
        f"{'rig':<14} {'image':>10} | {'focal px':>15} {'princ. px':>15} {'R deg':>15} {'T mm':>13} |"
        f" {'flap own':>8} {'flap true':>9} {'s':>5}"
    )
    print(f"{'':<14} {'':>10} | {'ours / OpenCV default':^62} | {'RMS error mm':^18}")
    for name in names:
        t0 = time.perf_counter()
        campaign, rig = _campaign(name, revolutions)
        cb = read_campaign(campaign, check_files=False)
        ours = calibrate_stereo_images(cb.calibration, cb.calibration_bundle)  # type: ignore[arg-type]
        default = calibrate_stereo_images(
            cb.calibration,  # type: ignore[arg-type]
            cb.calibration_bundle,
            method="opencv",
            refine_intrinsics=True,
        )
        e_ours = _errors(ours.calibration, rig.calibration)
        e_def = _errors(default.calibration, rig.calibration)
        own = _process(campaign, ours.calibration.to_dict(), "ours")
        true = _process(campaign, rig.calibration.to_dict(), "true")
        w, h = rig.rig.image_size
        cells = [
            f"{a:.3f}/{b:.3f}" if i < 3 else f"{a:.2f}/{b:.2f}"
            for i, (a, b) in enumerate(zip(e_ours, e_def, strict=True))
        ]
        if os.environ.get("FLAPSCOPE_BENCH_KEEP") != "1":
            shutil.rmtree(campaign)
        print(
            f"{name:<14} {f'{w}x{h}':>10} | {cells[0]:>15} {cells[1]:>15} {cells[2]:>15} {cells[3]:>13} |"
            f" {own:>8.3f} {true:>9.3f} {time.perf_counter() - t0:>5.0f}",
            flush=True,
        )
    print("target: flap from the rig's own calibration images <= 0.25 mm on every rig (aim 0.15 mm)")
