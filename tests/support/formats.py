"""Small hand-built interchange files and campaign folders for format and CLI tests."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from flapscope.formats import write_json
from flapscope.formats.images import encode_png

CAMPAIGN: dict[str, Any] = {
    "format": "flapscope.campaign/1",
    "name": "tunnel-2026-hover",
    "rotor": {"tip_radius_mm": 2100.0, "hinge_offset_mm": 150.0, "blade_count": 4, "rotation": "ccw"},
    "markers": [
        {"id": 1, "blade": 0, "radius_mm": 580.0, "diameter_mm": 44.0},
        {"id": 2, "blade": 0, "radius_mm": 670.0, "diameter_mm": 44.0},
    ],
    "azimuths_per_rev": 18,
    "azimuth0_deg": 0.0,
    "calibration": "calibration.json",
}

CALIBRATION: dict[str, Any] = {
    "format": "flapscope.calibration/1",
    "image_size": [64, 48],
    "left": {
        "K": [[2200.0, 0.0, 31.5], [0.0, 2200.0, 23.5], [0.0, 0.0, 1.0]],
        "dist": [-0.05, 0.01, 0.0, 0.0, 0.0],
    },
    "right": {
        "K": [[2200.0, 0.0, 31.5], [0.0, 2200.0, 23.5], [0.0, 0.0, 1.0]],
        "dist": [-0.05, 0.01, 0.0, 0.0, 0.0],
    },
    "R": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    "T": [-1200.0, 0.0, 0.0],
    "rms_px": 0.12,
}

CALIBRATION_IMAGES: dict[str, Any] = {
    "format": "flapscope.calibration-images/1",
    "image_size": [64, 48],
    "target": {"type": "chessboard", "columns": 9, "rows": 6, "pitch_mm": 60.0},
    "pairs": [{"left": "calib/left_00.png", "right": "calib/right_00.png"}],
}


def session_dict(n_rev: int = 2, n_az: int = 3) -> dict[str, Any]:
    frames = [
        {
            "revolution": r,
            "azimuth_index": a,
            "left": f"left/r{r:04d}_a{a:02d}.png",
            "right": f"right/r{r:04d}_a{a:02d}.png",
            "time_s": 0.01 * (r * n_az + a),
        }
        for r in range(n_rev)
        for a in range(n_az)
    ]
    return {
        "format": "flapscope.session/1",
        "campaign": "tunnel-2026-hover",
        "label": "750rpm-col4-down-cyc1.0",
        "role": "measurement",
        "rotor_speed_rpm": 750.0,
        "collective_deg": 4.0,
        "collective_approach": "down",
        "cyclic_deg": 1.0,
        "azimuths_per_rev": n_az,
        "frames": frames,
    }


def png_bytes() -> bytes:
    return encode_png(np.full((48, 64), 30, dtype=np.uint8))


#: CAMPAIGN's markers with a partner aft of each (campaign.json markers[].chord_mm): two
#: torsion stations.
CHORDWISE_MARKERS: list[dict[str, Any]] = [
    {"id": 1, "blade": 0, "radius_mm": 580.0, "diameter_mm": 44.0},
    {"id": 2, "blade": 0, "radius_mm": 670.0, "diameter_mm": 44.0},
    {"id": 3, "blade": 0, "radius_mm": 580.0, "diameter_mm": 44.0, "chord_mm": -65.0},
    {"id": 4, "blade": 0, "radius_mm": 670.0, "diameter_mm": 44.0, "chord_mm": -65.0},
]


def write_campaign_folder(
    root: Path,
    *,
    sessions: dict[str, dict[str, Any]] | None = None,
    markers: list[dict[str, Any]] | None = None,
) -> Path:
    """A valid campaign folder with a solved calibration and the given sessions (label -> json);
    ``markers`` replaces CAMPAIGN's layout."""
    campaign = copy.deepcopy(CAMPAIGN)
    if markers is not None:
        campaign["markers"] = copy.deepcopy(markers)
    campaign["azimuths_per_rev"] = 3
    write_json(root / "campaign.json", campaign)
    write_json(root / "calibration.json", CALIBRATION)
    png = png_bytes()
    for label, sj in (sessions or {}).items():
        folder = root / "sessions" / label
        write_json(folder / "session.json", sj)
        for fr in sj["frames"]:
            for side in ("left", "right"):
                p = folder / fr[side]
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_bytes(png)
    return root


def labelled(label: str, role: str = "measurement") -> dict[str, Any]:
    sj = session_dict()
    sj["label"] = label
    sj["role"] = role
    return sj
