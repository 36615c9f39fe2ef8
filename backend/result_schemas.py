"""The JSON of every result kind (docs/results.md), field by field, as the API serves it.

A kind whose JSON is its own (``table_kind(kind).json == kind``) is served as its typed
object's ``to_dict()``, read back as stored: :class:`PointsOut`, :class:`ModeSetOut`,
:class:`TimeLawsOut`, :class:`LeadLagOut`, :class:`TorsionOut`, :class:`HubFrameOut`, :class:`CyclicResultsOut`,
:class:`SessionSummaryOut`, :class:`RunSummaryOut`. The flap table is served as rows
(api.md: "rows as in formats.md flap.csv", :class:`backend.schemas.FlapRow`), and so is each
kind that is a view of another kind's JSON (flap_full, spectrum, paper_fit, series,
cyclic_fits, cyclic_marker_fits, cyclic_marker_deltas): one object per CSV row, with exactly
the CSV's columns. ``tests/unit/backend/test_result_contract.py`` checks these models against
the real pipeline's JSON and the column lists.

A value the CSV leaves empty (missing, NaN, infinite) is ``null`` in JSON.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from backend.result_schemas_torsion import TorsionOut


class _Out(BaseModel):
    # The stored JSON is the pipeline's own: a key it adds later must not break a read.
    model_config = ConfigDict(extra="ignore")


# Rows of the flap table and of the views ------------------------------------------------


# The uncertainty of a result (flapscope.uncertainty, docs/uncertainty.md) -------------------


class PartOut(_Out):
    """One source of a vector's error: error = factor @ z, z ~ N(0, I)."""

    name: str = Field(description="the part's identity: two results' parts of one name share their z")
    kind: str = Field(description="A (from scatter) or B (from the calibration's covariance)")
    source: str = Field(description="scatter, reference or calibration")
    factor: list[list[float]] = Field(description="(n, q): one row an estimate, in its unit")
    dof: list[float | None] = Field(description="each estimate's degrees of freedom; null: infinite")
    unknown: list[bool] = Field(description="true where the part's size is unknown (one revolution)")


class ErrorsOut(_Out):
    """A vector's errors as named linear parts."""

    n: int
    parts: list[PartOut]


class FlapRow(_Out):
    """One row of flap.csv (formats.md, then the two columns docs/formats.md adds): per azimuth and marker."""

    azimuth_index: int
    azimuth_deg: float
    marker_id: int
    r_mm: float
    r_over_R: float
    flap_mm: float
    flap_std_mm: float
    n_used: int
    n_rejected: int
    flap_u_mm: float | None = Field(default=None, description="standard uncertainty, mm; null: unknown")
    flap_u95_mm: float | None = Field(
        default=None, description="expanded uncertainty at 95 %, mm; null: unknown"
    )


class FlapFullRow(_Out):
    """One row of flap_full.csv: flap.csv's columns, then the mean flap's standard errors."""

    azimuth_index: int = Field(description="the azimuth trigger's index i")
    azimuth_deg: float = Field(description="psi, deg")
    marker_id: int
    r_mm: float = Field(description="mean distance from the shaft axis, mm")
    r_over_R: float
    flap_mm: float = Field(description="mean flap, mm")
    flap_std_mm: float | None = Field(description="scatter (ddof 1) of the kept revolutions, mm")
    n_used: int
    n_rejected: int
    flap_se_mm: float | None = Field(description="the mean flap's standard error, mm")
    flap_se_prop_mm: float | None = Field(
        description="the same propagated from the points' covariances, mm; null without covariances"
    )
    flap_u_mm: float | None = Field(description="standard uncertainty, mm; null: unknown")
    flap_u95_mm: float | None = Field(description="expanded uncertainty at 95 %, mm; null: unknown")
    flap_u_scatter_mm: float | None = Field(description="type A: the session's scatter over revolutions")
    flap_u_reference_mm: float | None = Field(description="type A: the reference's")
    flap_u_calibration_mm: float | None = Field(description="type B: the calibration's; null without one")
    flap_dof: float | None = Field(description="effective degrees of freedom; null: infinite or unknown")
    flap_k95: float | None = Field(description="coverage factor")
    flap_dominant: str | None = Field(description="the largest part")
    flap_angle_deg: float | None = Field(description="the paper's flap angle, deg")
    flap_angle_u95_deg: float | None = Field(description="its expanded uncertainty at 95 %, deg")


class SpectrumRow(_Out):
    """One row of spectrum.csv: a marker's FFT bin."""

    marker_id: int
    r_over_R: float
    bin: int = Field(description="the FFT bin j, 0 .. N/2")
    per_rev: float = Field(description="the bin's frequency in harmonics of the rotor frequency")
    omega_over_pi: float = Field(description="normalised digital angular frequency over pi, 2 j / N")
    amplitude_mm: float = Field(description="one-sided amplitude of the mean-removed series, mm")
    n_samples: int = Field(description="N, the series' length")


class PaperFitRow(_Out):
    """One row of paper_fit.csv: a term of the paper's free-frequency sum of sines."""

    marker_id: int
    r_over_R: float
    term: int = Field(description="the term's rank by amplitude, 1 = largest")
    amplitude_mm: float
    per_rev: float
    omega_rad_per_sample: float
    phase_deg: float
    mean_mm: float = Field(description="the mean removed before fitting, mm")
    rms_mm: float
    n_samples: int
    nfev: int


class SeriesRow(_Out):
    """One row of series.csv: a sample of a marker's evenly spaced series of whole revolutions."""

    marker_id: int
    r_over_R: float
    n: int = Field(description="the sample's number in the series, 0 .. N - 1")
    revolution: int
    azimuth_index: int
    psi_deg: float = Field(description="rotor azimuth of the sample, growing by 360 each revolution")
    flap_mm: float


class CyclicFitRow(_Out):
    """One row of cyclic_fits.csv: a cyclic session's fit at r/R, or why it has none."""

    label: str
    base_label: str | None
    cyclic_deg: float | None
    r_over_R: float | None
    amplitude_mm: float | None = Field(description="d0 of delta = d0 sin(psi + d2) + d3, mm")
    phase_deg: float | None = Field(description="d2, deg")
    offset_mm: float | None = Field(description="d3, mm")
    rms_mm: float | None
    amplitude_se_mm: float | None
    phase_se_deg: float | None
    offset_se_mm: float | None
    n_points: int | None
    dof: int | None
    failure: str | None = Field(description="why the session has no fit; null when it has one")
    amplitude_u95_mm: float | None = Field(description="d0's expanded uncertainty at 95 %, mm")
    phase_u95_deg: float | None = Field(description="d2's, deg")
    offset_u95_mm: float | None = Field(description="d3's, mm")
    noise_floor_mm: float | None = Field(description="the amplitude noise alone exceeds 5 % of the time, mm")
    significant: bool | None = Field(description="d0 above the noise floor; null: unknown")


class CyclicMarkerFitRow(_Out):
    """One row of cyclic_marker_fits.csv: the sine fit of one marker's own deltas."""

    label: str
    base_label: str | None
    cyclic_deg: float | None
    marker_id: int
    amplitude_mm: float | None
    phase_deg: float | None
    offset_mm: float | None
    rms_mm: float | None
    amplitude_se_mm: float | None
    phase_se_deg: float | None
    offset_se_mm: float | None
    n_points: int | None
    dof: int | None
    amplitude_u95_mm: float | None
    phase_u95_deg: float | None
    offset_u95_mm: float | None
    noise_floor_mm: float | None
    significant: bool | None


class CyclicMarkerDeltaRow(_Out):
    """One row of cyclic_marker_deltas.csv: a marker's delta at one azimuth, and its fit there."""

    label: str
    base_label: str | None
    marker_id: int
    azimuth_index: int
    azimuth_deg: float
    delta_mm: float
    delta_se_mm: float | None
    fit_mm: float | None = Field(description="the marker's fit at this azimuth; null when it has none")
    delta_u95_mm: float | None = Field(description="the delta's expanded uncertainty at 95 %, mm")


# points -------------------------------------------------------------------------------------


class PointsOut(_Out):
    """points: ``MeasuredPoints.to_dict()``, one entry per labelled 3D point in each list."""

    revolution: list[int]
    azimuth_index: list[int]
    marker_id: list[int]
    xyz_hub_mm: list[list[float]] = Field(description="(K, 3) hub-frame x, y, z, mm")
    xyz_rig_mm: list[list[float]] = Field(description="(K, 3) rig-frame x, y, z, mm")
    sigma_z_mm: list[float] = Field(description="standard deviation along the shaft from the image centres")
    sigma_z_calib_mm: list[float] | None = Field(
        description="the same from the calibration's covariance; null without one"
    )
    residual_px: list[float] = Field(description="reprojection RMS of each triangulated point, px")


# modes ---------------------------------------------------------------------------------------


class ModeFitOut(_Out):
    """One azimuth's mode fit: flap(x) = sum_k coefficients[k] x^k, x = r/R, 0 at the hinge."""

    azimuth_index: int | None
    azimuth_deg: float | None
    order: int
    basis: str
    coefficients: list[float] = Field(description="a_0 .. a_P, mm")
    coef_se: list[float] = Field(description="their standard errors from the fit's covariance, mm")
    coef_boot_std: list[float] | None = Field(description="their bootstrap scatter, mm; null without one")
    n_boot: int
    hinge_r_over_R: float
    rms_mm: float
    dof: int
    cond: float
    weighted: bool
    r_over_R: list[float] = Field(description="the fitted points' r/R")
    flap_mm: list[float] = Field(description="the fitted points' flap, mm")
    residuals_mm: list[float]
    coef_cov: list[list[float]] = Field(description="(P+1, P+1) covariance of the coefficients, mm^2")
    coef_u95: list[float | None] | None = Field(description="the coefficients' expanded uncertainty at 95 %")
    u_cov: list[list[float]] | None = Field(
        description="(P+1, P+1) the coefficients' combined covariance from the budget, mm^2"
    )
    u_k95: float | None = Field(
        description="a coverage factor for the curve's band: u_k95 sqrt(v' u_cov v), v = (1, x, .., x^P)"
    )
    errors: ErrorsOut | None = Field(description="the coefficients' errors as parts")


class ModeFailureOut(_Out):
    azimuth_index: int
    reason: str


class ModeSetOut(_Out):
    """modes: ``ModeSet.to_dict()``."""

    fits: list[ModeFitOut]
    failures: list[ModeFailureOut]
    order: int
    stations: list[float] = Field(description="the r/R stations modes.csv gives the flap at")


# laws ----------------------------------------------------------------------------------------


class HarmonicOut(_Out):
    k: int
    a_cos_mm: float
    b_sin_mm: float
    amplitude_mm: float
    phase_deg: float
    a_cos_se_mm: float
    b_sin_se_mm: float
    amplitude_se_mm: float
    phase_se_deg: float
    a_cos_u95_mm: float | None = None
    b_sin_u95_mm: float | None = None
    amplitude_u95_mm: float | None = None
    phase_u95_deg: float | None = None
    noise_floor_mm: float | None = Field(
        default=None, description="the amplitude noise exceeds 5 % of the time"
    )
    significant: bool | None = Field(default=None, description="above the noise floor; null: unknown")
    dof: float | None = None
    dominant: str | None = None


class HarmonicFitOut(_Out):
    model: str
    marker_id: int | None
    offset_mm: float
    offset_se_mm: float
    harmonics: list[HarmonicOut]
    rms_mm: float
    n_samples: int
    n_rejected: int
    dof: int
    cond: float
    offset_u95_mm: float | None = None
    order: int | None = Field(default=None, description="the law's order chosen from the data")
    order_rule: str | None = Field(default=None, description="how the order was chosen")
    errors: ErrorsOut | None = None


class SeriesOut(_Out):
    flap_mm: list[float] = Field(description="revolution by revolution, azimuth index 0 .. M-1 each")
    revolutions: list[int]
    azimuths_per_rev: int
    azimuth0_deg: float
    dropped_revolutions: list[int]


class SpectrumOut(_Out):
    per_rev: list[float]
    omega_over_pi: list[float]
    amplitude_mm: list[float]
    n_samples: int
    azimuths_per_rev: int


class SineTermOut(_Out):
    amplitude_mm: float
    omega_rad_per_sample: float
    phase_deg: float
    per_rev: float


class FreeSineFitOut(_Out):
    model: str
    terms: list[SineTermOut]
    mean_mm: float
    rms_mm: float
    n_samples: int
    nfev: int
    initial_per_rev: list[float]


class MarkerLawOut(_Out):
    marker_id: int
    r_mm: float
    r_over_R: float
    harmonic_fit: HarmonicFitOut | None
    harmonic_failure: str | None = Field(default=None, description="why there is no harmonic fit")
    series: SeriesOut | None
    spectrum: SpectrumOut | None
    paper_fit: FreeSineFitOut | None
    paper_failure: str | None = Field(default=None, description="why there is no paper's fit")


class TimeLawsOut(_Out):
    """laws: ``TimeLaws.to_dict()`` (laws.json)."""

    laws: list[MarkerLawOut]


# leadlag -------------------------------------------------------------------------------------


class LeadLagSamplesOut(_Out):
    revolution: list[int]
    azimuth_index: list[int]
    lag_deg: list[float]
    used: list[bool]


class LeadLagOut(_Out):
    """leadlag: ``LeadLagTable.to_dict()``, one entry per azimuth in each list, and per frame in samples."""

    azimuth_index: list[int]
    azimuth_deg: list[float]
    lag_deg: list[float]
    lag_std_deg: list[float]
    n_used: list[int]
    n_rejected: list[int]
    samples: LeadLagSamplesOut
    relative_to_reference: bool
    lag_u95_deg: list[float | None] = Field(default_factory=list, description="expanded uncertainty, deg")
    errors: ErrorsOut | None = None


# hub_residuals -------------------------------------------------------------------------------


class MarkerResidualOut(_Out):
    marker_id: int
    rms_mm: float


class MarkerRejectedOut(_Out):
    marker_id: int
    reason: str


class AzimuthResidualOut(_Out):
    azimuth_index: int
    residual_deg: float


class HubFrameOut(_Out):
    """hub_residuals: the reference's ``HubFrame.to_dict()`` (hub_frame.json)."""

    format: str
    R_hub_from_rig: list[list[float]] = Field(description="(3, 3): the hub X, Y, Z axes in rig coordinates")
    origin_rig_mm: list[float]
    axis_rig: list[float]
    method: str
    residuals: list[MarkerResidualOut]
    rejected: list[MarkerRejectedOut]
    rotation: str
    rotation_observed: str
    azimuths_per_rev: int
    azimuth0_deg: float
    tip_radius_mm: float
    hinge_offset_mm: float
    azimuth_residual_deg: list[AzimuthResidualOut]
    origin_scatter_mm: float
    axis_kmeans_rig: list[float] | None
    axis_kmeans_angle_deg: float | None
    warnings: list[str]
    up_from: str


# cyclic --------------------------------------------------------------------------------------


class SineFitOut(_Out):
    model: str
    amplitude_mm: float = Field(description="d0 of delta = d0 sin(psi + d2) + d3, mm")
    phase_deg: float = Field(description="d2, deg")
    offset_mm: float = Field(description="d3, mm")
    amplitude_se_mm: float
    phase_se_deg: float
    offset_se_mm: float
    rms_mm: float
    n_points: int
    dof: int
    weighted: bool
    amplitude_u95_mm: float | None = None
    phase_u95_deg: float | None = None
    offset_u95_mm: float | None = None
    noise_floor_mm: float | None = None
    significant: bool | None = None
    errors: ErrorsOut | None = None


class CyclicDeltaOut(_Out):
    azimuth_index: int
    azimuth_deg: float
    delta_mm: float
    delta_se_mm: float
    fit_mm: float
    delta_u95_mm: float | None = None


class DeltaSeriesOut(_Out):
    marker_id: int | None
    r_over_R: float | None
    azimuth_index: list[int]
    azimuth_deg: list[float]
    delta_mm: list[float]
    delta_se_mm: list[float]
    delta_u95_mm: list[float | None] = Field(default_factory=list)
    errors: ErrorsOut | None = None


class MarkerCyclicOut(_Out):
    marker_id: int
    fit: SineFitOut | None
    series: DeltaSeriesOut


class CyclicResultOut(_Out):
    """One cyclic session against its 0-cyclic base (base_label null: none, failure says why)."""

    label: str
    base_label: str | None
    cyclic_deg: float | None = None
    r_over_R: float | None = None
    fit: SineFitOut | None
    deltas: list[CyclicDeltaOut] = Field(default_factory=list)
    delta_errors: ErrorsOut | None = None
    failure: str | None = None
    per_marker: list[MarkerCyclicOut] = Field(default_factory=list)


class CyclicResultsOut(_Out):
    """cyclic: ``CyclicResults.to_dict()`` (cyclic.json)."""

    cyclic: list[CyclicResultOut]


# summary and sessions ------------------------------------------------------------------------


class RangeOut(_Out):
    min: float
    max: float


class SkippedFrameOut(_Out):
    frame: str
    reason: str


class SessionSummaryOut(_Out):
    """summary: ``SessionSummary.to_dict()``, one session's entry of summary.json.

    The counts (frames_measured ...) are absent (null) for a session that failed (error);
    hub_frame is the reference's; the mode and flap figures a measurement session's.
    """

    label: str
    role: str
    hub_frame: HubFrameOut | None = None
    mode_fit_rms_mm: RangeOut | None = None
    mode_failures: dict[str, str] = Field(default_factory=dict, description="azimuth index -> why no fit")
    flap_mm: RangeOut | None = None
    frames_measured: int | None = None
    frames_without_ids: int | None = None
    points: int | None = None
    revolutions: int | None = None
    rejected: dict[str, int] = Field(default_factory=dict, description="blobs rejected, by reason")
    missing_reference: list[list[int]] = Field(
        default_factory=list, description="[azimuth_index, marker_id] pairs absent from the reference"
    )
    warnings: list[str] = Field(default_factory=list)
    rotor_speed_rpm: float
    collective_deg: float
    collective_approach: str | None
    cyclic_deg: float
    frames_total: int
    frames_used: int
    frames_skipped: list[SkippedFrameOut]
    error: str | None = None


class CalibrationRunOut(_Out):
    solved_from_images: bool
    report: dict[str, Any] | None


class CyclicFitOut(_Out):
    """summary.json's cyclic entry: cyclic.json's without the deltas."""

    label: str
    base_label: str | None
    cyclic_deg: float | None = None
    r_over_R: float | None = None
    fit: SineFitOut | None
    failure: str | None = None
    per_marker: list[MarkerCyclicOut] = Field(default_factory=list)


class RunSummaryOut(_Out):
    """sessions: ``RunSummary.to_dict()`` (summary.json). On the platform ``out`` is the API path
    of the campaign, ``workers`` 0 and ``wall_s`` 0.0 (no single run made it)."""

    campaign: str
    out: str
    calibration: CalibrationRunOut
    scene: dict[str, Any] = Field(description="scene.json (docs/formats.md), or {} before it is measured")
    sessions: list[SessionSummaryOut]
    cyclic: list[CyclicFitOut]
    workers: int
    wall_s: float


#: The response model of each kind's JSON route.
KIND_MODELS: dict[str, Any] = {
    "flap": list[FlapRow],
    "flap_full": list[FlapFullRow],
    "points": PointsOut,
    "modes": ModeSetOut,
    "laws": TimeLawsOut,
    "spectrum": list[SpectrumRow],
    "paper_fit": list[PaperFitRow],
    "series": list[SeriesRow],
    "leadlag": LeadLagOut,
    "torsion": TorsionOut,
    "hub_residuals": HubFrameOut,
    "summary": SessionSummaryOut,
    "cyclic": CyclicResultsOut,
    "cyclic_fits": list[CyclicFitRow],
    "cyclic_marker_fits": list[CyclicMarkerFitRow],
    "cyclic_marker_deltas": list[CyclicMarkerDeltaRow],
    "sessions": RunSummaryOut,
}


class SessionKind(StrEnum):
    """The result kinds of a session, each a CSV (``GET /api/v1/sessions/{id}/{kind}.csv``)."""

    flap = "flap"
    flap_full = "flap_full"
    points = "points"
    modes = "modes"
    laws = "laws"
    spectrum = "spectrum"
    paper_fit = "paper_fit"
    series = "series"
    leadlag = "leadlag"
    torsion = "torsion"
    hub_residuals = "hub_residuals"
    summary = "summary"
    spectra = "spectra"  # the spectrum's former name, kept working
    blades = "blades"
    flap_blades = "flap_blades"
    modes_blades = "modes_blades"
    laws_blades = "laws_blades"
    leadlag_blades = "leadlag_blades"
    rotor = "rotor"
    track = "track"
    track_harmonics = "track_harmonics"


class CampaignKind(StrEnum):
    """The result kinds of a campaign, each a CSV (``GET /api/v1/campaigns/{id}/{kind}.csv``)."""

    hub_residuals = "hub_residuals"
    cyclic = "cyclic"
    cyclic_fits = "cyclic_fits"
    cyclic_marker_fits = "cyclic_marker_fits"
    cyclic_marker_deltas = "cyclic_marker_deltas"
    sessions = "sessions"
    tpp = "tpp"


# The blade comparisons' models live in their own module, which builds on the ones above:
# imported last, so that it finds them defined.
from backend.rotor_schemas import ROTOR_KIND_MODELS  # noqa: E402

KIND_MODELS.update(ROTOR_KIND_MODELS)
