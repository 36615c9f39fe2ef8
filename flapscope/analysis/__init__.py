"""Flap mode fits, harmonic time laws, cyclic deltas and accuracy figures.

They take the rotor package's :class:`~flapscope.rotor.flap.FlapTable` and
:class:`~flapscope.rotor.flap.FlapSamples` (or plain arrays) and return small frozen
dataclasses with ``to_dict()``; a fit that cannot be trusted raises
:class:`~flapscope.rotor.errors.FitError` (mode fits: its subclass ModeFitFailure).
"""

from flapscope.analysis.accuracy import (
    PAPER_TABLE3,
    AccuracyReport,
    ErrorSummary,
    flap_angle_deg,
    flap_rms_error,
    rms,
    summarise_errors,
    table3_report,
)
from flapscope.analysis.cyclic import (
    CyclicPair,
    CyclicPairing,
    DeltaSeries,
    SessionDescriptor,
    SineFit,
    cyclic_delta_at,
    cyclic_delta_per_marker,
    fit_cyclic_sine,
    flap_at_radius,
    pair_cyclic_sessions,
)
from flapscope.analysis.cyclic_results import (
    CyclicFits,
    CyclicMarkerDeltas,
    CyclicMarkerFits,
    CyclicResult,
    CyclicResults,
    MarkerCyclic,
    cyclic_campaign,
)
from flapscope.analysis.harmonics import (
    Harmonic,
    HarmonicFit,
    Series,
    Spectrum,
    amplitude_spectrum,
    fit_harmonics,
    fit_marker_law,
    marker_series,
    max_harmonic,
)
from flapscope.analysis.laws import LawSeries, LawSpectra, MarkerLaw, PaperFits, TimeLaws, time_laws
from flapscope.analysis.modes import ModeFit, ModeFitFailure, ModeSet, bootstrap_mode, fit_mode, fit_modes
from flapscope.analysis.paper_law import (
    FreeSineFit,
    SineTerm,
    fit_free_sines,
    moving_average_3,
    smoothing_gain,
)

__all__ = [
    "PAPER_TABLE3",
    "AccuracyReport",
    "CyclicFits",
    "CyclicMarkerDeltas",
    "CyclicMarkerFits",
    "CyclicPair",
    "CyclicPairing",
    "CyclicResult",
    "CyclicResults",
    "DeltaSeries",
    "ErrorSummary",
    "FreeSineFit",
    "Harmonic",
    "HarmonicFit",
    "LawSeries",
    "LawSpectra",
    "MarkerCyclic",
    "MarkerLaw",
    "ModeFit",
    "ModeFitFailure",
    "ModeSet",
    "PaperFits",
    "Series",
    "SessionDescriptor",
    "SineFit",
    "SineTerm",
    "Spectrum",
    "TimeLaws",
    "amplitude_spectrum",
    "bootstrap_mode",
    "cyclic_campaign",
    "cyclic_delta_at",
    "cyclic_delta_per_marker",
    "fit_cyclic_sine",
    "fit_free_sines",
    "fit_harmonics",
    "fit_marker_law",
    "fit_mode",
    "fit_modes",
    "flap_angle_deg",
    "flap_at_radius",
    "flap_rms_error",
    "marker_series",
    "max_harmonic",
    "moving_average_3",
    "pair_cyclic_sessions",
    "rms",
    "smoothing_gain",
    "summarise_errors",
    "table3_report",
    "time_laws",
]
