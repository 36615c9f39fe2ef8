"""Stage 1, per frame and independent: decode the pair, detect, match and triangulate.

:class:`Measurer` gives :class:`FramePoints`: a frame's points ordered along the blade,
in the rig frame, not yet labelled. The scene prior it needs (marker sizes, depths) is
measured from a few frames first (:func:`probe_frames`, :func:`measure_scene`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flapscope.formats import Calibration, CalibrationImages, Campaign, Frame
from flapscope.formats.bundle import Bundle
from flapscope.formats.images import Buffer, Image, ImageError, decode_image
from flapscope.pipeline.errors import ProcessingError
from flapscope.vision.blade_lines import BladeSplit
from flapscope.vision.calibration import calibrate_stereo_images
from flapscope.vision.measure import FrameError, FrameMeasurement, MeasureOptions, StereoRig, measure_pair
from flapscope.vision.scene import SceneError, ScenePrior, layout_pitch_mm, probe_scene

PROBE_FRAMES = 8


@dataclass(frozen=True)
class FramePoints:
    """One frame's measured points (stage 1): rig frame, ordered along the blade, unlabelled."""

    revolution: int
    azimuth_index: int
    measurement: FrameMeasurement

    @property
    def n_points(self) -> int:
        return len(self.measurement)

    @property
    def rejected(self) -> dict[str, int]:
        return dict(self.measurement.rejected)

    def to_dict(self) -> dict[str, Any]:
        return {
            "revolution": self.revolution,
            "azimuth_index": self.azimuth_index,
            **self.measurement.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FramePoints:
        return cls(
            int(data["revolution"]), int(data["azimuth_index"]), FrameMeasurement.from_dict(dict(data))
        )


def solve_calibration(images: CalibrationImages, bundle: Bundle) -> tuple[Calibration, dict[str, Any]]:
    """The stereo calibration of a calibration-images file and its JSON report.

    Raises :class:`flapscope.vision.calibration_report.CalibrationError` (a ValueError)
    whose message says what to do when the images cannot give a usable calibration.
    """
    solved = calibrate_stereo_images(images, bundle)
    return solved.calibration, solved.report.to_dict()


def probe_frames(frames: Sequence[Frame], azimuths_per_rev: int, *, count: int = PROBE_FRAMES) -> list[Frame]:
    """Up to ``count`` frames to measure the scene from: the first revolution's, spread evenly
    over its azimuths (the blade's depth and size change with azimuth on an oblique rig)."""
    if not frames:
        return []
    ordered = sorted(frames, key=lambda f: (f.revolution, f.azimuth_index))
    first = [f for f in ordered if f.revolution == ordered[0].revolution]
    pool = first if len(first) >= min(count, azimuths_per_rev) else ordered
    if len(pool) <= count:
        return list(pool)
    pick = np.linspace(0, len(pool) - 1, count).round().astype(int)
    return [pool[int(i)] for i in sorted(set(pick.tolist()))]


def measure_scene(
    campaign: Campaign,
    calibration: Calibration,
    pairs: Sequence[tuple[Image, Image]],
    *,
    where: str,
    rig: StereoRig | None = None,
) -> ScenePrior:
    """The scene prior (marker sizes, depths) of a campaign's rig from a few decoded frame pairs.

    ``where`` names the frames (e.g. "8 frames of session '50rpm-col0'"). Raises
    ProcessingError, saying what was tried, when no pair shows a stereo marker pair.
    """
    try:
        return probe_scene(pairs, campaign, calibration, rig=rig, where=where)
    except SceneError as exc:
        raise ProcessingError(str(exc)) from exc


class Measurer:
    """Stage 1 for one campaign, calibration and scene prior: built once, then called per frame.

    ``scene``: what the frames are expected to show (:func:`measure_scene`); ``options``
    override it whole (tests). One of the two is needed: no rig is assumed.
    """

    def __init__(
        self,
        campaign: Campaign,
        calibration: Calibration,
        scene: ScenePrior | None = None,
        *,
        options: MeasureOptions | None = None,
    ) -> None:
        self.campaign = campaign
        self.calibration = calibration
        self.scene = scene
        self.rig = StereoRig.from_calibration(calibration)
        if options is None:
            if scene is None:
                raise ValueError("a Measurer needs the scene prior (measure_scene) or explicit options")
            options = scene.measure_options(
                self.rig, pitch_mm=layout_pitch_mm(campaign), blades=BladeSplit.of_campaign(campaign)
            )
        self.options = options

    def measure(
        self, left: Image, right: Image, *, revolution: int, azimuth_index: int, name: str = ""
    ) -> FramePoints:
        """The frame's points; FrameError (``str`` names the frame and why) for a bad frame."""
        where = name or f"revolution {revolution}, azimuth {azimuth_index}"
        if not 0 <= azimuth_index < self.campaign.azimuths_per_rev:
            raise FrameError(
                "azimuth_index",
                f"{where}: azimuth_index {azimuth_index} is outside 0..{self.campaign.azimuths_per_rev - 1}",
            )
        if left.shape != right.shape:
            raise FrameError(
                "pair_size",
                f"{where}: the left image is {left.shape[1]} x {left.shape[0]} but the right "
                f"is {right.shape[1]} x {right.shape[0]}",
            )
        try:
            m = measure_pair(left, right, self.rig, options=self.options)
        except FrameError as exc:
            raise FrameError(exc.reason, f"{where}: {exc}") from exc
        return FramePoints(revolution, azimuth_index, m)

    def measure_bytes(
        self, left: Buffer, right: Buffer, *, revolution: int, azimuth_index: int, name: str = ""
    ) -> FramePoints:
        """As :meth:`measure` from encoded PNG or TIFF bytes (or a buffer over them, such as a
        mapped file); undecodable images are a FrameError."""
        where = name or f"revolution {revolution}, azimuth {azimuth_index}"
        try:
            li = decode_image(left, f"{where} (left)")
            ri = decode_image(right, f"{where} (right)")
        except ImageError as exc:
            raise FrameError("unreadable", str(exc)) from exc
        return self.measure(li, ri, revolution=revolution, azimuth_index=azimuth_index, name=name)


__all__ = [
    "PROBE_FRAMES",
    "FrameError",
    "FramePoints",
    "Measurer",
    "ScenePrior",
    "measure_scene",
    "probe_frames",
    "solve_calibration",
]
