"""The synthetic rig with chordwise marker pairs and a twisting blade, and the twist's truth.

:func:`with_torsion` adds to a rotor's layout a second marker aft of every third marker of the
pitch-axis line (from the tip inwards), as far aft as the blade's trailing edge allows
(:func:`aft_chord_mm`: 62.3 mm on the paper's 130 mm chord), and the twist model of :class:`~flapscope.synth.config.
TorsionConfig`; :func:`torsion_rig` gives a SyntheticRig so changed. Nothing else moves: the
flap model, the cameras, the states and every random draw are the rig's, so the markers on
the pitch axis render as in the one-line rig (their disks tilt with the sections' pitch).

``truth/torsion.csv`` (:func:`write_torsion_truth`): per session, azimuth index and torsion
station, the twist a perfect pipeline measures (docs/synth-truth.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from flapscope.rotor.torsion_layout import torsion_stations
from flapscope.synth.config import RotorConfig, State, TorsionConfig
from flapscope.synth.flap import BladeShape, section_pitch_deg
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.truth import FrameTruth

TORSION_COLUMNS = (
    "session,azimuth_index,azimuth_deg,station,radius_mm,fore_marker_id,aft_marker_id,commanded_deg,"
    "twist_model_deg,elastic_model_deg,n_frames,pitch_frames_mean_deg,reference_frames_mean_deg,"
    "twist_expected_deg"
)


def aft_chord_mm(rotor: RotorConfig) -> float:
    """Where an aft marker goes (mm from the pitch axis, negative: aft): its rim max(12 mm, 0.3
    diameters) inside the trailing edge (three quarters of the chord aft of the pitch axis), as
    the pitch-axis markers keep from the leading edge (flapscope.synth.zoo.with_markers): 62.3 mm
    on the paper's 130 mm chord with 44 mm markers, 18 mm of blade between the pair's rims.
    Raises ValueError when the chord leaves no such gap between the two markers either."""
    d = rotor.marker_diameter_mm
    clearance = max(12.0, 0.3 * d)
    aft = 0.75 * rotor.chord_mm - d / 2.0 - clearance
    if aft - d < clearance:
        raise ValueError(f"a {rotor.chord_mm:g} mm chord has no room for a second {d:g} mm marker across it")
    return -aft


def with_torsion(
    rotor: RotorConfig, *, every: int = 3, torsion: TorsionConfig | None = None, aft_mm: float | None = None
) -> RotorConfig:
    """``rotor`` with an aft partner for every ``every``-th marker of its line, from the outermost
    inwards, ``aft_mm`` aft of the pitch axis (default :func:`aft_chord_mm`), and the twist model
    ``torsion`` (default :class:`TorsionConfig`'s)."""
    radii = rotor.marker_radii_mm()[::-1][::every][::-1]
    aft = aft_chord_mm(rotor) if aft_mm is None else -abs(aft_mm)
    return replace(
        rotor, chord_markers=tuple((float(r), aft) for r in radii), torsion=torsion or TorsionConfig()
    )


def torsion_rig(rig: SyntheticRig, **kwargs: object) -> SyntheticRig:
    """``rig`` with :func:`with_torsion`'s rotor (``kwargs`` go to it), named ``<name>-torsion``."""
    return SyntheticRig(
        rig.rig,
        with_torsion(rig.rotor, **kwargs),  # type: ignore[arg-type]
        rig.flap,
        rig.states,
        seed=rig.seed,
        name=f"{rig.name}-torsion",
        options=rig.options,
        blades=rig.blades,
    )


def commanded_deg(state: State, psi_deg: float) -> float:
    """The state's commanded pitch at nominal azimuth psi: collective + cyclic cos psi (no backlash)."""
    return state.collective_deg + state.cyclic_deg * math.cos(math.radians(psi_deg))


def _frame_shape(t: FrameTruth) -> BladeShape:
    return BladeShape(0.0, 0.0, t.lag_deg, t.pitch_deg, t.blade_azimuth_deg, t.twist_tip_deg)


def torsion_truth(rig: SyntheticRig, frames: Sequence[FrameTruth]) -> list[dict[str, float | int | str]]:
    """The rows of ``truth/torsion.csv`` (:data:`TORSION_COLUMNS`) of the rendered ``frames``.

    Per measurement session, azimuth index and torsion station: the commanded pitch; the
    noise-free model's twist (section pitch minus the reference model's minus the command: the
    elastic twist plus the backlash's offset of the collective) and its elastic part; over the
    frames, the mean section pitch less the command, the reference session's mean section pitch,
    and their difference ``twist_expected_deg``: what a perfect pipeline's mean twist (before
    its 2-sigma rejection) converges to. No rows for a layout without stations. Blade 0's
    stations only (every marked blade carries them, but torsion.csv is blade 0's, as flap.csv).
    """
    stations = torsion_stations(rig.campaign.markers, blade=0)
    if not stations:
        return []
    index = {int(m): j for j, m in enumerate(rig.marker_ids)}
    # A station's markers sit at one radius here: the section they measure is at its arc length.
    arcs = np.array([rig.marker_arc[index[st.fore_id]] for st in stations])
    n_az = rig.rotor.azimuths_per_rev
    sums: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    by_label = {s.label: s for s in rig.states}
    for t in frames:
        state = by_label[t.label]
        total, count = sums.setdefault(t.label, (np.zeros((n_az, len(stations))), np.zeros(n_az)))
        pitch = section_pitch_deg(rig.rotor, _frame_shape(t), arcs)
        total[t.azimuth_index] += pitch - commanded_deg(state, rig.rotor.azimuth_deg(t.azimuth_index))
        count[t.azimuth_index] += 1
    ref_total, ref_count = sums.get(rig.reference.label, (np.zeros((n_az, len(stations))), np.zeros(n_az)))
    ref_mean = ref_total / np.maximum(ref_count, 1)[:, None]
    span = rig.rotor.blade_span_mm
    rows: list[dict[str, float | int | str]] = []
    for state in rig.states:
        if state.role == "reference" or state.label not in sums:
            continue
        total, count = sums[state.label]
        mean = total / np.maximum(count, 1)[:, None]
        for az in range(n_az):
            psi = rig.rotor.azimuth_deg(az)
            cmd = commanded_deg(state, psi)
            shape = rig.model_shape(state, az)
            model = section_pitch_deg(rig.rotor, shape, arcs) - cmd
            model_ref = section_pitch_deg(rig.rotor, rig.model_shape(rig.reference, az), arcs)
            elastic = shape.twist_tip_deg * np.sin(0.5 * np.pi * arcs / span)
            for k, st in enumerate(stations):
                rows.append(
                    {
                        "session": state.label,
                        "azimuth_index": az,
                        "azimuth_deg": psi,
                        "station": st.station,
                        "radius_mm": st.radius_mm,
                        "fore_marker_id": st.fore_id,
                        "aft_marker_id": st.aft_id,
                        "commanded_deg": cmd,
                        "twist_model_deg": float(model[k] - model_ref[k]),
                        "elastic_model_deg": float(elastic[k]),
                        "n_frames": int(count[az]),
                        "pitch_frames_mean_deg": float(mean[az, k]),
                        "reference_frames_mean_deg": float(ref_mean[az, k]),
                        "twist_expected_deg": float(mean[az, k] - ref_mean[az, k]),
                    }
                )
    return rows


def write_torsion_truth(path: Path, rig: SyntheticRig, frames: Sequence[FrameTruth]) -> None:
    """Write ``truth/torsion.csv`` (:func:`torsion_truth`), nothing for a layout without stations."""
    rows = torsion_truth(rig, frames)
    if not rows:
        return
    names = TORSION_COLUMNS.split(",")

    def cell(v: float | int | str) -> str:
        return f"{v:.9f}" if isinstance(v, float) else str(v)

    lines = [TORSION_COLUMNS] + [",".join(cell(r[n]) for n in names) for r in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
