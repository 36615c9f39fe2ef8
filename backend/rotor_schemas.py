"""The JSON of the blade-comparison kinds (issue 13) as the API serves it, field by field.

``rotor`` (rotor.json, :class:`RotorOut`), ``blades`` (:class:`BladesOut`) and ``tpp``
(tpp.json, :class:`TppOut`) are their typed objects' ``to_dict()``; their views (track,
track_harmonics, flap_blades, modes_blades, laws_blades, leadlag_blades) are served as rows,
one object per CSV row with exactly the CSV's columns: the row models are made from the
column lists in flapscope (the CSV and the JSON cannot drift apart), typed by what a column
holds. tests/unit/backend/test_result_contract.py checks them against the real pipeline's.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, create_model

from backend.result_schemas import LeadLagOut, ModeSetOut, TimeLawsOut
from flapscope.analysis.blade_results import FlapBlades, LawsBlades, LeadLagBlades, ModesBlades
from flapscope.analysis.tpp import TppCampaign
from flapscope.analysis.track_tables import BLADE_KEYS, TPP_KEYS, TrackHarmonics, TrackTable
from flapscope.formats.tables import Column, expand_columns

_INTS = {"azimuth_index", "marker_id", "n_used", "n_rejected", "blade", "k", "azimuths", "order", "n_markers",
         "dof", "n_boot", "n_samples", "blades"}  # fmt: skip
_FLAGS = {"within_noise", "split_within_noise", "lag_within_noise", "interpolated", "significant"}
_TEXTS = {"named_by", "label", "base_label", "collective_approach", "reason"}


class _Out(BaseModel):
    model_config = ConfigDict(extra="ignore")


def _type(name: str) -> Any:
    if name == "dominant" or name.endswith("_dominant"):  # the budget's largest part, by name
        return str | None
    if name in _INTS:
        return int | None
    if name in _FLAGS:
        return bool | None
    if name in _TEXTS:
        return str | None
    return float | None


def row_model(name: str, columns: tuple[Column, ...], doc: str) -> type[BaseModel]:
    """A model with one field per column, in the columns' order, each with its unit and meaning."""
    fields: dict[str, Any] = {
        c.name: (
            _type(c.name),
            Field(default=None, description=f"{c.description}" + (f" ({c.unit})" if c.unit else "")),
        )
        for c in columns
    }
    model = create_model(name, __base__=_Out, **fields)
    model.__doc__ = doc
    return model


TrackRow = row_model(
    "TrackRow", TrackTable.COLUMNS, "One row of track.csv: a blade at one place on the disk."
)
TrackHarmonicRow = row_model(
    "TrackHarmonicRow",
    TrackHarmonics.COLUMNS,
    "One row of track_harmonics.csv: a harmonic of a blade's split.",
)
RotorBladeOut = row_model("RotorBladeOut", BLADE_KEYS, "One blade of rotor.json (a row of rotor.csv).")
FlapBladeRow = row_model("FlapBladeRow", FlapBlades.COLUMNS, "One row of flap_blades.csv.")
ModesBladeRow = row_model(
    "ModesBladeRow",
    expand_columns(ModesBlades.COLUMNS, range(5)),
    "One row of modes_blades.csv (the default order 4: a0_mm .. a4_mm).",
)
LawsBladeRow = row_model("LawsBladeRow", LawsBlades.COLUMNS, "One row of laws_blades.csv.")
LeadLagBladeRow = row_model("LeadLagBladeRow", LeadLagBlades.COLUMNS, "One row of leadlag_blades.csv.")
TppRow = row_model("TppRow", TppCampaign.COLUMNS, "One row of tpp.csv: a session's tip-path plane.")


class TipPathPlaneOut(_Out):
    """rotor.json's tip_path_plane: every blade's flap angles fitted together (deg)."""

    cone_deg: float | None = None
    tilt_1c_deg: float | None = None
    tilt_1s_deg: float | None = None
    cone_u95_deg: float | None = None
    tilt_1c_u95_deg: float | None = None
    tilt_1s_u95_deg: float | None = None
    tilt_deg: float | None = Field(default=None, description="hypot(tilt_1c, tilt_1s)")
    tilt_u95_deg: float | None = None
    tilt_azimuth_deg: float | None = Field(default=None, description="where the plane is highest")


assert tuple(TipPathPlaneOut.model_fields) == TPP_KEYS


class U95Out(_Out):
    method: str
    revolutions: int


class RotorOut(_Out):
    """rotor: rotor.json (docs/formats.md), the session's marked blades compared."""

    format: str
    blades: list[RotorBladeOut]  # type: ignore[valid-type]
    tip_path_plane: TipPathPlaneOut
    station_r_mm: float
    station_r_over_R: float
    hinge_offset_mm: float
    tip_radius_mm: float
    blade_count: int
    azimuths_per_rev: int
    azimuth0_deg: float
    reference: str | int = Field(description='"mean", or the blade splits are taken against')
    u95: U95Out
    angles: str
    track: list[TrackRow]  # type: ignore[valid-type]
    harmonics: list[TrackHarmonicRow]  # type: ignore[valid-type]


class FlapTableOut(_Out):
    """A flap table's JSON (``FlapTable.to_dict()``): its columns as lists, with the standard errors."""

    tip_radius_mm: float
    azimuth_index: list[int]
    azimuth_deg: list[float]
    marker_id: list[int]
    r_mm: list[float]
    r_over_R: list[float]
    flap_mm: list[float]
    flap_std_mm: list[float]
    n_used: list[int]
    n_rejected: list[int]
    flap_se_mm: list[float]
    flap_se_prop_mm: list[float] | None = None


class BladeResultOut(_Out):
    blade: int
    flap: FlapTableOut
    modes: ModeSetOut | None = None
    laws: TimeLawsOut | None = None
    leadlag: LeadLagOut | None = None


class BladesOut(_Out):
    """blades: every marked blade's flap table, mode fits, time laws and lead-lag, and how the
    blade lines were named (``naming``: by, guide_frames, guide_disagrees, shift,
    frames_by_blade, warning; null with one marked blade)."""

    blade_count: int
    naming: dict[str, Any] | None = None
    blades: list[BladeResultOut]


class TppOut(_Out):
    """tpp: tpp.json, the campaign's tip-path planes, one entry a session (tpp.csv's rows)."""

    format: str
    sessions: list[TppRow]  # type: ignore[valid-type]


#: The response model of each blade-comparison kind's JSON route.
ROTOR_KIND_MODELS: dict[str, Any] = {
    "blades": BladesOut,
    "flap_blades": list[FlapBladeRow],  # type: ignore[valid-type]
    "modes_blades": list[ModesBladeRow],  # type: ignore[valid-type]
    "laws_blades": list[LawsBladeRow],  # type: ignore[valid-type]
    "leadlag_blades": list[LeadLagBladeRow],  # type: ignore[valid-type]
    "rotor": RotorOut,
    "track": list[TrackRow],  # type: ignore[valid-type]
    "track_harmonics": list[TrackHarmonicRow],  # type: ignore[valid-type]
    "tpp": TppOut,
}
