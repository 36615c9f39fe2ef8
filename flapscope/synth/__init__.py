"""The synthetic rig: renders campaigns of stereo images with their ground truth.

>>> rig = SyntheticRig.from_preset("small", seed=0)
>>> frame = rig.render_frame(rig.states[1], 0, 0)      # RenderedFrame(left, right, truth)

See docs/synth-truth.md for the presets and the truth files of a written campaign.
"""

from flapscope.synth.config import (
    CampaignOptions,
    FlapConfig,
    Preset,
    RigConfig,
    RotorConfig,
    State,
    paper_states,
    preset,
    small_states,
)
from flapscope.synth.rig import SyntheticRig
from flapscope.synth.truth import CalibrationTruth, FrameTruth, RenderedFrame

__all__ = [
    "CalibrationTruth",
    "CampaignOptions",
    "FlapConfig",
    "FrameTruth",
    "Preset",
    "RenderedFrame",
    "RigConfig",
    "RotorConfig",
    "State",
    "SyntheticRig",
    "paper_states",
    "preset",
    "small_states",
]
