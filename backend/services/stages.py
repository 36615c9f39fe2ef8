"""The names the processing steps share: task names, job stages and reason codes.

Stages are the values of api.md's job ``stage``; reason codes (``jobs.reason_code``) say, for
machines, why a job waits or failed when the cause lies outside the job itself.
"""

from __future__ import annotations

from typing import Literal

TASK_SOLVE = "flapscope.solve_calibration"
TASK_START = "flapscope.start_session"
TASK_MEASURE = "flapscope.measure_frames"
TASK_FIT = "flapscope.fit_session"

STAGE_QUEUED = "queued"
WAITING_CALIBRATION = "waiting for calibration"
STAGE_SOLVING = "solving calibration"
STAGE_MEASURING = "measuring"
STAGE_STREAMING = "streaming"
WAITING_REFERENCE = "waiting for reference session"
# A measurement session's frames wait to be measured: every frame of a campaign is measured
# with the scene (marker sizes, depths) measured from its reference session's first frames.
WAITING_SCENE = "waiting for reference frames"
STAGE_FITTING = "fitting"
STAGE_DONE = "done"

# A measurement session waits: its campaign has no reference session at all (yet).
NO_REFERENCE = "no_reference"
# A measurement session failed because its campaign's reference session failed (or was
# deleted while the session waited on it); a new or reprocessed reference restarts it.
REFERENCE_FAILED = "reference_failed"
ReasonCode = Literal["no_reference", "reference_failed"]
