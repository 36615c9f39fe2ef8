"""The synthetic rig measured without rendering: what a detector would report, drawn from the truth.

For statistics over many seeds (the coverage of the uncertainty budget, bench/coverage.py)
rendering every image is too slow (0.15-0.4 s a 1024 x 1024 pair). Here the rig's exact
geometry gives each marker's true image centroid (the projected disk's area centroid,
which is what an intensity centroid estimates, perspective bias included) and each
calibration corner's true image; Gaussian noise of a stated standard deviation is added,
and from there the product's own code runs: the stereo bundle adjustment (calibration
and its covariance), matching, triangulation, and everything after. What this leaves out
is the detector's own behaviour on real pixels (its biases from blur and pixelation,
glints, touching markers): the rendered path (:mod:`flapscope.synth.campaign`) is where
that is measured.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, Session
from flapscope.pipeline.frames import FramePoints
from flapscope.synth.blade import surface_frames
from flapscope.synth.config import State
from flapscope.synth.geometry import project_points
from flapscope.synth.rig import SyntheticRig
from flapscope.vision.calibration import PairView, calibrate_stereo
from flapscope.vision.detections import Detections
from flapscope.vision.measure import FrameError, MeasureOptions, StereoRig, measure_detections
from flapscope.vision.targets import TargetPoints

F64 = NDArray[np.float64]
B = NDArray[np.bool_]


def simulated_calibration(
    rig: SyntheticRig, *, pairs: int, noise_px: float, rng: np.random.Generator
) -> Calibration:
    """The rig's calibration solved (stereo bundle adjustment, with covariance) from the true
    images of its first ``pairs`` visible target poses, each corner moved by N(0, noise_px^2)
    on each coordinate."""
    views: list[PairView] = []
    index = 0
    while len(views) < pairs and index < 10 * pairs:
        t = rig.calibration_truth(index)
        index += 1
        if not t.visible:
            continue
        grid = (t.target.columns, t.target.rows)
        left = t.centroid_left + rng.normal(0.0, noise_px, t.centroid_left.shape)
        right = t.centroid_right + rng.normal(0.0, noise_px, t.centroid_right.shape)
        views.append(
            PairView(
                f"pair{index - 1:02d}",
                TargetPoints(t.object_points, left, grid, "simulated"),
                TargetPoints(t.object_points, right, grid, "simulated"),
            )
        )
    solved = calibrate_stereo(views, rig.rig.image_size, target=rig.rig.target())
    return solved.calibration


def session_of(rig: SyntheticRig, state: State) -> Session:
    """The session.json of one of the rig's states (no frames listed)."""
    return Session(
        campaign=rig.name,
        label=state.label,
        role=state.role,
        rotor_speed_rpm=state.rotor_speed_rpm,
        collective_deg=state.collective_deg,
        cyclic_deg=state.cyclic_deg,
        azimuths_per_rev=rig.rotor.azimuths_per_rev,
        collective_approach=state.collective_approach,
    )


def _detections(centres: NDArray[Any], sigma_px: float, diameter_px: float) -> Detections:
    n = centres.shape[0]
    return Detections(
        centres=centres,
        axes=np.full((n, 2), diameter_px),
        angle_deg=np.zeros(n),
        contrast=np.full(n, 150.0),
        residual=np.full(n, 0.05),
        sigma_px=np.full(n, sigma_px),
    )


class FrameSimulator:
    """Stage 1 of a synthetic rig's frames from its truth, without images (module docstring).

    A marker's centroid is its true centre's projection plus the perspective and lens bias
    of its projected disk; the bias is taken, per state and azimuth, from the model shape's
    disks (a revolution's scatter moves a marker by about a millimetre, which changes its
    bias by about 1e-5 px) and kept for every revolution and for every rig of the same
    configuration (:meth:`with_rig`: another seed's scatter, the same geometry).
    """

    def __init__(self, rig: SyntheticRig, cache: dict[tuple[str, int], tuple[F64, F64, B]] | None = None):
        self.rig = rig
        self._bias: dict[tuple[str, int], tuple[F64, F64, B]] = {} if cache is None else cache

    def with_rig(self, rig: SyntheticRig) -> FrameSimulator:
        """A simulator of ``rig`` (the same configuration: another seed) sharing the bias cache."""
        return FrameSimulator(rig, self._bias)

    def _bias_of(self, state: State, az: int) -> tuple[F64, F64, B]:
        key = (state.label, az)
        if key not in self._bias:
            t = self.rig.frame_truth(state, 0, az)
            self._bias[key] = (
                t.centroid_left - t.uv_left,
                t.centroid_right - t.uv_right,
                t.visible_left & t.visible_right,
            )
        return self._bias[key]

    def centroids(self, state: State, revolution: int, az: int) -> tuple[F64, F64, B]:
        """(left (M, 2), right (M, 2) px, visible (M,)): the markers' true image centroids."""
        rig = self.rig
        f = surface_frames(rig.rotor, rig.basis, rig.frame_shape(state, revolution, az), rig.marker_arc)
        rh, th = rig.hub_to_rig
        centre_rig = f.point @ rh.T + th
        out = []
        for side in ("left", "right"):
            r, t = rig.geometry.rig_to_camera(side)
            out.append(project_points(centre_rig @ r.T + t, rig.geometry.camera(side)))
        bl, br, seen = self._bias_of(state, az)
        return out[0] + bl, out[1] + br, seen

    def frames(
        self,
        state: State,
        revolutions: int,
        *,
        stereo: StereoRig,
        sigma_px: float,
        rng: np.random.Generator,
        drop: Sequence[tuple[int, int]] = (),
    ) -> list[FramePoints]:
        """Stage 1 of every frame of ``state`` (``drop``: (revolution, azimuth) frames left
        out), from the true centroids plus N(0, sigma_px^2) on each coordinate, each centre
        reporting ``sigma_px`` as its standard error; matched and triangulated with
        ``stereo`` (whose calibration need not be the true one)."""
        rig = self.rig
        diameter = rig.rig.focal_px * rig.rotor.marker_diameter_mm / rig.rig.distance_mm
        options = MeasureOptions.for_marker_size(diameter)
        skip = set(drop)
        out: list[FramePoints] = []
        for rev in range(revolutions):
            for az in range(rig.rotor.azimuths_per_rev):
                if (rev, az) in skip:
                    continue
                cl, cr, seen = self.centroids(state, rev, az)
                k = int(seen.sum())
                left = cl[seen] + rng.normal(0.0, sigma_px, (k, 2))
                right = cr[seen] + rng.normal(0.0, sigma_px, (k, 2))
                try:
                    m = measure_detections(
                        _detections(left, sigma_px, diameter),
                        _detections(right, sigma_px, diameter),
                        stereo,
                        options=options,
                    )
                except FrameError:
                    continue
                out.append(FramePoints(rev, az, m))
        return out


__all__ = ["FrameSimulator", "session_of", "simulated_calibration"]
