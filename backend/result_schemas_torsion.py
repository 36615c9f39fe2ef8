"""The JSON of the torsion kind (``TorsionTable.to_dict()``, torsion.json), field by field.

Kept beside :mod:`backend.result_schemas` (which lists it among the kinds' models) so that
neither file grows past a readable size. A value the CSV leaves empty is ``null``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class _Out(BaseModel):
    # As backend.result_schemas: a key the pipeline adds later must not break a read.
    model_config = ConfigDict(extra="ignore")


class TorsionStationOut(_Out):
    station: int = Field(description="1, 2, ... from the hub outwards on its blade")
    blade: int
    radius_mm: float = Field(description="the radius of the section it measures (from the layout), mm")
    marker_ids: list[int] = Field(description="its markers, most forward first")
    chord_mm: list[float] = Field(description="their chord positions, mm, positive towards the leading edge")
    marker_radius_mm: list[float]


class CommandedPitchOut(_Out):
    collective_deg: float
    cyclic_deg: float


class TorsionRowsOut(_Out):
    """One entry per station and azimuth in each list (torsion.csv's rows); null: unknown."""

    azimuth_index: list[int]
    station: list[int]
    r_mm: list[float]
    theta_deg: list[float]
    theta_ref_deg: list[float]
    commanded_deg: list[float]
    twist_deg: list[float]
    twist_std_deg: list[float]
    twist_u_deg: list[float | None] = Field(description="standard uncertainty (type A), deg")
    twist_u95_deg: list[float | None]
    twist_dof: list[float | None] = Field(description="its effective degrees of freedom (up to 1e6)")
    n_used: list[int]
    n_rejected: list[int]
    flap_axis_mm: list[float]
    flap_axis_u95_mm: list[float | None]
    inplane_mm: list[float]
    inplane_u95_mm: list[float | None]
    chord_scale: list[float]


class TorsionSamplesOut(_Out):
    """One entry per frame and station in each list."""

    revolution: list[int]
    azimuth_index: list[int]
    station: list[int]
    theta_deg: list[float]
    twist_deg: list[float]
    flap_axis_mm: list[float]
    inplane_mm: list[float]
    used: list[bool] = Field(description="kept by the 2-sigma rejection of its station and azimuth")


class OneRevOut(_Out):
    """a cos psi + b sin psi = A sin(psi + phi), deg."""

    a_cos_deg: float
    b_sin_deg: float
    amplitude_deg: float
    phase_deg: float
    amplitude_se_deg: float
    phase_se_deg: float
    amplitude_u95_deg: float | None


class TwistHarmonicOut(_Out):
    k: int
    a_cos_deg: float
    b_sin_deg: float
    amplitude_deg: float
    phase_deg: float
    a_cos_se_deg: float
    b_sin_se_deg: float
    amplitude_se_deg: float
    phase_se_deg: float
    amplitude_u95_deg: float | None


class TwistFitOut(_Out):
    model: str
    offset_deg: float
    offset_se_deg: float
    harmonics: list[TwistHarmonicOut]
    rms_deg: float
    n_samples: int
    n_rejected: int
    dof: int
    cond: float


class StationLawOut(_Out):
    station: int
    failure: str | None = Field(description="why the station has no harmonic fit; null when it has one")
    commanded_1rev: OneRevOut = Field(description="the commanded cyclic's 1/rev, against the reference's")
    pitch_1rev: OneRevOut | None = Field(description="the measured pitch's 1/rev (twist plus command)")
    fit: TwistFitOut | None


class SpanFitOut(_Out):
    """twist(r) = root_deg + tip_deg sin(pi x / 2), x = (r - hinge) / (R - hinge), at one azimuth."""

    azimuth_index: int
    azimuth_deg: float
    n_stations: int
    root_deg: float | None
    tip_deg: float | None
    root_se_deg: float | None
    tip_se_deg: float | None
    root_u95_deg: float | None
    tip_u95_deg: float | None
    rms_deg: float | None
    dof: int
    weighted: bool
    failure: str | None


class TorsionOut(_Out):
    """torsion: ``TorsionTable.to_dict()`` (torsion.json), only for a layout with torsion stations."""

    stations: list[TorsionStationOut]
    commanded: CommandedPitchOut
    reference_commanded: CommandedPitchOut
    commanded_model: str
    tip_radius_mm: float
    hinge_offset_mm: float
    azimuths_per_rev: int
    azimuth0_deg: float
    mode_shape: str
    rows: TorsionRowsOut
    samples: TorsionSamplesOut
    laws: list[StationLawOut]
    span: list[SpanFitOut]
    single: dict[str, int] = Field(description="per station: frames that saw one of its chord positions only")
    missing_reference: list[list[int]] = Field(description="[station, azimuth_index] not in the reference")
    reference_model: str = Field(
        description="how the reference's pitch is taken: 'law' (its law to 1/rev) or 'azimuth' (its mean there)"
    )
