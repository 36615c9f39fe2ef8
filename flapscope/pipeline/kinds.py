"""Every result table Flapscope exports, by kind: its class, its file, its JSON; and docs/results.md.

A kind's class rebuilds it from its stored JSON (``from_dict``) and
:func:`flapscope.formats.exports.csv_text` gives its CSV bytes, the same as `flapscope
process` writes; :func:`table_from_dict` does both steps' first for a kind's name.
docs/results.md is rendered from this list (:mod:`flapscope.pipeline.results_doc`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from flapscope.analysis.blade_results import BladeResults, FlapBlades, LawsBlades, LeadLagBlades, ModesBlades
from flapscope.analysis.cyclic_results import CyclicFits, CyclicMarkerDeltas, CyclicMarkerFits, CyclicResults
from flapscope.analysis.laws import LawSeries, LawSpectra, PaperFits, TimeLaws
from flapscope.analysis.modes import ModeSet
from flapscope.analysis.tpp import TppCampaign
from flapscope.analysis.track_tables import RotorResult, TrackHarmonics, TrackTable
from flapscope.formats import Campaign
from flapscope.formats.tables import Table
from flapscope.pipeline.summary import RunSummary, SessionSummary
from flapscope.rotor.flap import FlapTable, FlapTableFull
from flapscope.rotor.hub import HubFrame
from flapscope.rotor.leadlag import LeadLagTable
from flapscope.rotor.measured import MeasuredPoints
from flapscope.rotor.torsion_layout import has_torsion
from flapscope.rotor.torsion_table import TorsionTable


@dataclass(frozen=True)
class TableKind:
    """One kind of result table.

    cls: its class; file: where `flapscope process` writes its CSV under OUT_DIR
    (``<label>/`` for each session), None when it writes none; json: the kind whose
    ``to_dict()`` it shares (its own name for most: a view of another kind's data has
    that kind's), json_file: the file `flapscope process` writes that JSON to, if any;
    sessions: ``all`` or ``measurement`` (which sessions have it), ``campaign`` for one
    per campaign; about: what a row is, and anything a reader must know; layout: what the
    campaign's marker layout needs for a session to have it (``torsion``: a torsion station,
    markers of one blade at two chord positions), None for every layout.
    """

    kind: str
    cls: type[Table]
    file: str | None
    json: str
    json_file: str | None
    sessions: str
    about: str
    layout: str | None = None

    def applies_to(self, campaign: Campaign) -> bool:
        """Whether sessions of ``campaign`` have this kind (as far as the layout decides)."""
        return self.layout is None or has_torsion(campaign.markers)


TABLE_KINDS: tuple[TableKind, ...] = (
    TableKind(
        "flap",
        FlapTable,
        "<label>/flap.csv",
        "flap",
        None,
        "all",
        "One row per azimuth and marker: formats.md's columns, in its order, then the flap's standard "
        "and expanded (95 %) uncertainty (docs/formats.md, docs/uncertainty.md). The reference session's "
        "table has flap 0 by definition and its heights' scatter: how well the zero of flap is known.",
    ),
    TableKind(
        "flap_full",
        FlapTableFull,
        "<label>/flap_full.csv",
        "flap",
        None,
        "all",
        "flap.csv's rows; formats.md's nine columns, the mean flap's standard errors, then its whole "
        "uncertainty budget (each part, the degrees of freedom, the coverage factor, what dominates) and "
        "the paper's flap angle with its U95.",
    ),
    TableKind(
        "points",
        MeasuredPoints,
        "<label>/points.csv",
        "points",
        None,
        "all",
        "One row per labelled 3D point: each marker seen in each frame.",
    ),
    TableKind(
        "modes",
        ModeSet,
        "<label>/modes.csv",
        "modes",
        None,
        "measurement",
        "One row per azimuth with a mode fit: flap(x) = sum_k a_k x^k, x = r/R, constrained to "
        "flap(hinge_r_over_R) = 0 exactly. The coefficient columns follow the fit's order P (`--order`, "
        "default 4): a0_mm .. aP_mm, then a0_std_mm .. aP_std_mm, ... An azimuth without a fit has no "
        "row (summary.json's mode_failures says why).",
    ),
    TableKind(
        "laws",
        TimeLaws,
        "<label>/laws.csv",
        "laws",
        "<label>/laws.json",
        "measurement",
        "One row per marker and harmonic k of its time law h = a0 + sum_k A_k sin(k psi + phi_k), fitted "
        "by linear least squares to the raw samples of all revolutions. A marker without a fit has no row "
        "(laws.json's harmonic_failure says why).",
    ),
    TableKind(
        "spectrum",
        LawSpectra,
        "<label>/spectrum.csv",
        "laws",
        "<label>/laws.json",
        "measurement",
        "One row per marker and FFT bin of the one-sided amplitude spectrum of its mean-removed series "
        "of whole revolutions (the paper's Fig. 13).",
    ),
    TableKind(
        "paper_fit",
        PaperFits,
        "<label>/paper_fit.csv",
        "laws",
        "<label>/laws.json",
        "measurement",
        "One row per marker and term of the paper's variant: 3-point moving average of the series, then "
        "a sum of sines with free frequencies by nonlinear least squares (laws.json also has the FFT "
        "peaks it started from, initial_per_rev).",
    ),
    TableKind(
        "series",
        LawSeries,
        "<label>/series.csv",
        "laws",
        "<label>/laws.json",
        "measurement",
        "One row per marker and sample of the evenly spaced series the spectrum and the paper's fit are "
        "made from: the marker's whole revolutions, one after the other.",
    ),
    TableKind(
        "leadlag",
        LeadLagTable,
        "<label>/leadlag.csv",
        "leadlag",
        None,
        "measurement",
        "One row per azimuth: the blade line's in-plane angle against the nominal azimuth, relative to the "
        "reference session.",
    ),
    TableKind(
        "torsion",
        TorsionTable,
        "<label>/torsion.csv",
        "torsion",
        "<label>/torsion.json",
        "measurement",
        "One row per azimuth and torsion station (markers of one blade at two or more chord positions, "
        "campaign.json markers[].chord_mm; only for a layout that has them; with several marked blades the "
        "first marked blade's, as flap.csv): the section's pitch, its "
        "elastic twist against the reference session and the commanded pitch with its U95, flap and "
        "in-plane offset of the pitch axis, and the station's harmonic law and the azimuth's first-mode "
        "fit along the span at that row (torsion.json holds the laws' harmonics, the commanded against "
        "the measured 1/rev pitch, the span fits and every frame's samples; flapscope.rotor.torsion_fits "
        "says which model and why).",
        layout="torsion",
    ),
    TableKind(
        "blades",
        BladeResults,
        "<label>/blades.csv",
        "blades",
        None,
        "all",
        "One row per marked blade: what its flap table and fits hold. Its JSON holds every marked blade's "
        "flap table, mode fits, time laws and lead-lag (the kinds below are views of it) and how the blade "
        "lines were told apart. flap.csv, modes.csv, laws.csv and leadlag.csv are the first marked blade's.",
    ),
    TableKind(
        "flap_blades",
        FlapBlades,
        "<label>/flap_blades.csv",
        "blades",
        None,
        "all",
        "One row per marked blade, azimuth and marker: flap.csv's columns for every marked blade's markers, "
        "then the blade and its own azimuth.",
    ),
    TableKind(
        "modes_blades",
        ModesBlades,
        "<label>/modes_blades.csv",
        "blades",
        None,
        "measurement",
        "One row per marked blade and azimuth with a mode fit: modes.csv's columns, then the blade and its own "
        "azimuth.",
    ),
    TableKind(
        "laws_blades",
        LawsBlades,
        "<label>/laws_blades.csv",
        "blades",
        None,
        "measurement",
        "One row per marked blade, marker and harmonic: laws.csv's columns (phases against the blade's own "
        "azimuth), then the blade.",
    ),
    TableKind(
        "leadlag_blades",
        LeadLagBlades,
        "<label>/leadlag_blades.csv",
        "blades",
        None,
        "all",
        "One row per marked blade and azimuth: leadlag.csv's columns (the blade line's angle against the "
        "blade's own azimuth, relative to its own in the reference session), then the blade and its own azimuth.",
    ),
    TableKind(
        "rotor",
        RotorResult,
        "<label>/rotor.csv",
        "rotor",
        "<label>/rotor.json",
        "measurement",
        "One row per marked blade: its cone and 1/rev flap angles about the hinge, beta(psi) = atan2(h(r_s, "
        "psi), r_s - e) = beta0 + beta1c cos psi + beta1s sin psi + ... (h its mode fit at the station r_s, "
        "psi its own azimuth), its track and lag split, each with its U95 (type A over revolutions, Student "
        "t). rotor.json adds the tip-path plane (cone and tilt from every blade's angles together) and holds "
        "track.csv's and track_harmonics.csv's rows.",
    ),
    TableKind(
        "track",
        TrackTable,
        "<label>/track.csv",
        "rotor",
        "<label>/rotor.json",
        "measurement",
        "One row per disk azimuth and marked blade: the blade's flap at the station when it is itself at "
        "that azimuth, minus the blades' mean there (track_mm) or the reference blade's (split_mm), with "
        "U95 and whether the split is within the noise; its lead-lag there.",
    ),
    TableKind(
        "track_harmonics",
        TrackHarmonics,
        "<label>/track_harmonics.csv",
        "rotor",
        "<label>/rotor.json",
        "measurement",
        "One row per marked blade and harmonic k = 0 .. 4 of its split round the disk (k = 0 the mean "
        "split), with the amplitude's U95.",
    ),
    TableKind(
        "hub_residuals",
        HubFrame,
        "hub_residuals.csv",
        "hub_residuals",
        "hub_frame.json",
        "campaign",
        "One row per marker of the reference session: how far its positions are from its circle about the "
        "fitted shaft axis, or why it was left out of the fit.",
    ),
    TableKind(
        "cyclic",
        CyclicResults,
        "cyclic.csv",
        "cyclic",
        "cyclic.json",
        "campaign",
        "One row per cyclic session and azimuth: the session's flap at r/R (through each azimuth's mode "
        "fit) minus that of the 0-cyclic session of the same rotor speed, collective and approach, and "
        "the fit delta = d0 sin(psi + d2) + d3 (its figures repeated on every row of the session).",
    ),
    TableKind(
        "cyclic_fits",
        CyclicFits,
        "cyclic_fits.csv",
        "cyclic",
        "cyclic.json",
        "campaign",
        "One row per cyclic session: its fit at r/R with the standard errors, or why it has none.",
    ),
    TableKind(
        "cyclic_marker_fits",
        CyclicMarkerFits,
        "cyclic_marker_fits.csv",
        "cyclic",
        "cyclic.json",
        "campaign",
        "One row per cyclic session and marker: the same fit to the marker's own deltas (flap minus "
        "the base's flap at the same azimuth and marker); empty figures when it cannot be fitted.",
    ),
    TableKind(
        "cyclic_marker_deltas",
        CyclicMarkerDeltas,
        "cyclic_marker_deltas.csv",
        "cyclic",
        "cyclic.json",
        "campaign",
        "One row per cyclic session, marker and azimuth: the marker's delta and its fit there.",
    ),
    TableKind(
        "tpp",
        TppCampaign,
        "tpp.csv",
        "tpp",
        "tpp.json",
        "campaign",
        "One row per measurement session with a blade comparison: the tip-path plane's cone and tilt with "
        "their U95 against the session's collective and cyclic, its largest track split, and for a cyclic "
        "session the plane's change from its 0-cyclic base (the cyclic deltas of the tip-path plane).",
    ),
    TableKind(
        "sessions",
        RunSummary,
        "sessions.csv",
        "sessions",
        "summary.json",
        "campaign",
        "One row per session of the run: its state, its frames and what they gave; the lists of "
        "summary.json (frames skipped, rejections by reason, warnings) are counts here.",
    ),
    TableKind(
        "summary",
        SessionSummary,
        None,
        "summary",
        None,
        "all",
        "One session's row of sessions.csv, for one session alone (its JSON is its entry of summary.json's "
        "sessions).",
    ),
)

_BY_KIND = {k.kind: k for k in TABLE_KINDS}


def table_kind(kind: str) -> TableKind:
    """The kind named ``kind``; KeyError names the known ones."""
    try:
        return _BY_KIND[kind]
    except KeyError:
        raise KeyError(f"no result table {kind!r}; the kinds are {', '.join(_BY_KIND)}") from None


def table_from_dict(kind: str, data: Mapping[str, Any]) -> Table:
    """The table of kind ``kind`` rebuilt from its JSON (the ``to_dict()`` of kind ``table_kind(kind).json``)."""
    return table_kind(kind).cls.from_dict(data)
