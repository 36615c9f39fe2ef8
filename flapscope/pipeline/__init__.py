"""A session from frames to results, usable in one process or spread over Celery workers.

Two stages (DESIGN.md), one module each:

1. :mod:`~flapscope.pipeline.frames`, per frame and independent: decode the pair, detect,
   match and triangulate (:class:`Measurer`), giving :class:`FramePoints`: points ordered
   along the blade, in the rig frame, not yet labelled;
2. per session, numbers only: label marker ids by radius from the shaft axis and correct
   the centres' perspective bias (:mod:`~flapscope.pipeline.labelling`); build the hub
   frame from the reference session (:mod:`~flapscope.pipeline.reference`,
   :func:`reference_result`), or compute flap, mode fits, time laws and lead-lag against
   it (:mod:`~flapscope.pipeline.session`, :func:`session_result`); cyclic deltas across
   a campaign's sessions (:mod:`~flapscope.pipeline.campaign`, :func:`cyclic_deltas`).

Every result is typed, with its JSON (``to_dict``/``from_dict``) and one table form
(``rows()`` under its columns); :mod:`~flapscope.pipeline.kinds` lists them all, and
:func:`flapscope.formats.exports.csv_text` writes any of them as CSV.
``flapscope process`` (:func:`flapscope.process.process_campaign`) runs both stages over a
campaign folder; the platform's workers call the same functions on chunks of frames.
"""

from __future__ import annotations

from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.doctor import Diagnosis, diagnose
from flapscope.formats.exports import FLAP_COLUMNS, csv_text
from flapscope.pipeline.campaign import cyclic_deltas, tip_path_planes
from flapscope.pipeline.errors import ProcessingError
from flapscope.pipeline.frames import (
    FrameError,
    FramePoints,
    Measurer,
    ScenePrior,
    measure_scene,
    probe_frames,
    solve_calibration,
)
from flapscope.pipeline.kinds import TABLE_KINDS, table_from_dict
from flapscope.pipeline.reference import ReferenceResult, reference_result
from flapscope.pipeline.session import SessionResult, coning_warning, flap_table_of, session_result
from flapscope.pipeline.summary import RunSummary, SessionSummary, SkippedFrame, session_summary

__all__ = [
    "FLAP_COLUMNS",
    "TABLE_KINDS",
    "CyclicResults",
    "Diagnosis",
    "FrameError",
    "FramePoints",
    "Measurer",
    "ProcessingError",
    "ReferenceResult",
    "RunSummary",
    "ScenePrior",
    "SessionResult",
    "SessionSummary",
    "SkippedFrame",
    "coning_warning",
    "csv_text",
    "cyclic_deltas",
    "diagnose",
    "flap_table_of",
    "measure_scene",
    "probe_frames",
    "reference_result",
    "session_result",
    "session_summary",
    "solve_calibration",
    "table_from_dict",
    "tip_path_planes",
]
