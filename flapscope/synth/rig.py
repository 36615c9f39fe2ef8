"""The synthetic rotor rig: a stereo camera pair under a flapping rotor, with ground truth.

Every random draw comes from a stream keyed by (seed, what, session, revolution,
azimuth), so a frame is the same whichever process renders it and whatever else is
rendered. Sessions are keyed by the CRC-32 of their label, so a state's scatter does not
depend on which other states a preset holds.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, Campaign, MarkerSpec, Rotor, Target
from flapscope.formats.images import Image
from flapscope.synth.blade import blade_outline, grip_outline, hub_outline, surface_frames
from flapscope.synth.config import (
    CampaignOptions,
    FlapConfig,
    RigConfig,
    RotorConfig,
    State,
    paper_states,
    preset,
)
from flapscope.synth.flap import BladeShape, RevolutionScatter, ShapeBasis, blade_shape
from flapscope.synth.geometry import build_geometry, project_points, view_centre
from flapscope.synth.raster import (
    DiskPattern,
    Plane,
    add_glint,
    fill_polygon,
    finish,
    polygon_centroid,
    render_plane,
    sky_image,
)
from flapscope.synth.targets import (
    TargetPattern,
    board_extent,
    circle_radius_mm,
    object_points,
    target_outline,
)
from flapscope.synth.truth import CalibrationTruth, FrameTruth, RenderedFrame

F64 = NDArray[np.float64]

# Random streams.
STREAM_FRAME, STREAM_REVOLUTION, STREAM_CAMPAIGN, STREAM_CAL_POSE, STREAM_CAL_NOISE = 1, 2, 3, 4, 5
_OUTLINE_POINTS = 720


def session_key(label: str) -> int:
    """The stable integer that keys a session's random streams."""
    return zlib.crc32(label.encode("utf-8"))


class SyntheticRig:
    """Cameras, rotor and flap physics that render frames and calibration images.

    ``SyntheticRig.from_preset("paper" | "small", seed=0)`` or build it from configs.
    """

    def __init__(
        self,
        rig: RigConfig | None = None,
        rotor: RotorConfig | None = None,
        flap: FlapConfig | None = None,
        states: Sequence[State] | None = None,
        *,
        seed: int = 0,
        name: str = "synth",
        options: CampaignOptions | None = None,
    ) -> None:
        self.rig = rig or RigConfig()
        self.rotor = rotor or RotorConfig()
        self.flap = flap or FlapConfig()
        self._states = tuple(states) if states is not None else paper_states()
        self.seed = int(seed)
        self.name = name
        self.options = options or CampaignOptions()
        labels = [s.label for s in self._states]
        if len(set(labels)) != len(labels):
            raise ValueError(f"state labels repeat: {labels}")
        self.geometry = build_geometry(self.rig, self.rotor)
        self.basis = ShapeBasis.of(self.rotor, self.flap)
        radii, chords = self.rotor.marker_layout_mm()
        self.marker_radii = np.array(radii, dtype=np.float64)
        self.marker_chord = np.array(chords, dtype=np.float64)  # mm towards the leading edge
        self.marker_arc = self.marker_radii - self.rotor.hinge_offset_mm
        self.marker_ids = np.arange(1, self.marker_radii.size + 1, dtype=np.int64)
        refs = [s for s in self._states if s.role == "reference"]
        self.reference = refs[0] if refs else State.make(50, 0, role="reference")
        self._sky: Any = None

    @classmethod
    def from_preset(cls, name: str, seed: int = 0) -> SyntheticRig:
        p = preset(name)
        return cls(p.rig, p.rotor, p.flap, p.states, seed=seed, name=f"synth-{p.name}", options=p.options)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_sky"] = None  # per-process cache, cheap to rebuild
        return state

    # -- what the rig is -------------------------------------------------------------------
    @property
    def states(self) -> tuple[State, ...]:
        return self._states

    @property
    def calibration(self) -> Calibration:
        """The true stereo calibration (formats.md calibration.json)."""
        return self.geometry.calibration()

    @property
    def hub_to_rig(self) -> tuple[F64, F64]:
        """(R (3, 3), t (3,) mm) with X_rig = R X_hub + t."""
        return self.geometry.hub_to_rig

    @property
    def campaign(self) -> Campaign:
        r = self.rotor
        markers = tuple(
            MarkerSpec(int(i), 0, float(rad), r.marker_diameter_mm, chord_mm=float(c))
            for i, rad, c in zip(self.marker_ids, self.marker_radii, self.marker_chord, strict=True)
        )
        return Campaign(
            name=self.name,
            rotor=Rotor(r.tip_radius_mm, r.hinge_offset_mm, r.blade_count, r.rotation),
            markers=markers,
            azimuths_per_rev=r.azimuths_per_rev,
            azimuth0_deg=r.azimuth0_deg,
            calibration="calibration-images.json",
        )

    def state(self, label: str) -> State:
        for s in self._states:
            if s.label == label:
                return s
        raise KeyError(label)

    def rng(self, stream: int, *key: int) -> np.random.Generator:
        """The random generator of one stream and key (see the module docstring)."""
        return np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=(stream, *key)))
        )

    # -- physics ---------------------------------------------------------------------------
    def revolution_scatter(self, state: State, revolution: int) -> RevolutionScatter:
        return RevolutionScatter.draw(
            self.flap, state, self.rng(STREAM_REVOLUTION, session_key(state.label), revolution)
        )

    def model_shape(self, state: State, azimuth_index: int) -> BladeShape:
        """The noise-free blade shape at a nominal azimuth."""
        return blade_shape(self.flap, self.rotor, state, self.rotor.azimuth_deg(azimuth_index))

    def frame_shape(self, state: State, revolution: int, azimuth_index: int) -> BladeShape:
        """The blade's shape in one frame: scatter of its revolution and trigger jitter."""
        jitter = self.flap.azimuth_jitter_deg * float(
            self.rng(STREAM_FRAME, session_key(state.label), revolution, azimuth_index, 0).standard_normal()
        )
        psi = self.rotor.azimuth_deg(azimuth_index) + jitter
        return blade_shape(self.flap, self.rotor, state, psi, self.revolution_scatter(state, revolution))

    def true_flap_mm(self, state: State, azimuth_index: int, marker_ids: Sequence[int] | None = None) -> F64:
        """Noise-free model flap (M,) mm of ``marker_ids`` (default all) at an azimuth."""
        idx = self._marker_index(marker_ids)
        z = self.marker_centres(self.model_shape(state, azimuth_index))[0][idx, 2]
        z_ref = self.marker_centres(self.model_shape(self.reference, azimuth_index))[0][idx, 2]
        return np.asarray(z - z_ref, dtype=np.float64)

    def marker_centres(self, shape: BladeShape) -> tuple[F64, F64, F64]:
        """(centres, span, chord) (M, 3) of blade 0's marker disks in ``shape``, hub frame: each
        on the pitch axis, or ``marker_chord`` mm from it along the chord."""
        f = surface_frames(self.rotor, self.basis, shape, self.marker_arc)
        return f.point + self.marker_chord[:, None] * f.chord, f.span, f.chord

    def _marker_index(self, marker_ids: Sequence[int] | None) -> NDArray[np.int64]:
        if marker_ids is None:
            return np.arange(len(self.marker_ids))
        ids = np.asarray(marker_ids, dtype=np.int64)
        if np.any((ids < 1) | (ids > len(self.marker_ids))):
            raise ValueError(f"marker ids must be 1..{len(self.marker_ids)}")
        return ids - 1

    # -- truth -----------------------------------------------------------------------------
    def _to_camera(self, side: str, points_rig: F64) -> F64:
        r, t = self.geometry.rig_to_camera(side)
        return np.asarray(points_rig @ r.T + t, dtype=np.float64)

    def _hub_to_camera(self, side: str, points_hub: F64) -> F64:
        rh, th = self.hub_to_rig
        return self._to_camera(side, points_hub @ rh.T + th)

    def frame_truth(
        self, state: State, revolution: int, azimuth_index: int, *, underexposed: Sequence[int] = ()
    ) -> FrameTruth:
        """Everything known about one frame's markers (no images are rendered)."""
        shape = self.frame_shape(state, revolution, azimuth_index)
        return self._truth(
            state, revolution, azimuth_index, shape, underexposed, np.zeros((0, 2)), np.zeros((0, 2))
        )

    def _truth(
        self,
        state: State,
        revolution: int,
        azimuth_index: int,
        shape: BladeShape,
        underexposed: Sequence[int],
        glints_left: F64,
        glints_right: F64,
    ) -> FrameTruth:
        f = surface_frames(self.rotor, self.basis, shape, self.marker_arc)
        centre_hub = f.point + self.marker_chord[:, None] * f.chord
        rh, th = self.hub_to_rig
        centre_rig = centre_hub @ rh.T + th
        normal_rig = f.facing(self.rig.viewpoint) @ rh.T
        ref_z = self.marker_centres(self.model_shape(self.reference, azimuth_index))[0][:, 2]
        out: dict[str, Any] = {}
        for side in ("left", "right"):
            cam = self.geometry.camera(side)
            c_cam = self._to_camera(side, centre_rig)
            out[f"uv_{side}"] = project_points(c_cam, cam)
            cents, vis = self._disk_centroids(
                side, centre_hub, f.span, f.chord, self.rotor.marker_diameter_mm / 2
            )
            out[f"centroid_{side}"] = cents
            out[f"visible_{side}"] = vis
        under = np.isin(self.marker_ids, np.asarray(list(underexposed), dtype=np.int64))
        m = len(self.marker_ids)
        return FrameTruth(
            label=state.label,
            revolution=revolution,
            azimuth_index=azimuth_index,
            azimuth_deg=self.rotor.azimuth_deg(azimuth_index),
            blade_azimuth_deg=shape.azimuth_deg,
            lag_deg=shape.lag_deg,
            pitch_deg=shape.pitch_deg,
            marker_ids=self.marker_ids.copy(),
            radius_mm=self.marker_radii.copy(),
            diameter_mm=np.full(m, self.rotor.marker_diameter_mm),
            centre_rig_mm=centre_rig,
            centre_hub_mm=centre_hub.copy(),
            normal_rig=normal_rig,
            uv_left=out["uv_left"],
            uv_right=out["uv_right"],
            centroid_left=out["centroid_left"],
            centroid_right=out["centroid_right"],
            visible_left=out["visible_left"],
            visible_right=out["visible_right"],
            flap_mm=centre_hub[:, 2] - ref_z,
            underexposed=under,
            glints_left=glints_left,
            glints_right=glints_right,
            twist_tip_deg=shape.twist_tip_deg,
        )

    def marker_outlines(self, state: State, revolution: int, azimuth_index: int, side: str) -> F64:
        """Projected outlines (M, 720, 2) px, (x, y), distorted, of one frame's marker disks
        in camera ``side`` ('left' or 'right'), rows in marker id order (no images rendered)."""
        centres, span, chord = self.marker_centres(self.frame_shape(state, revolution, azimuth_index))
        return self._disk_outlines(side, centres, span, chord, self.rotor.marker_diameter_mm / 2.0)

    def _disk_outlines(self, side: str, centre_hub: F64, span: F64, chord: F64, radius: float) -> F64:
        """Projected outlines (M, K, 2) px of disks given in the hub frame."""
        a = np.linspace(0.0, 2.0 * math.pi, _OUTLINE_POINTS, endpoint=False)
        ring = (
            centre_hub[:, None, :]
            + radius * np.cos(a)[None, :, None] * span[:, None, :]
            + radius * np.sin(a)[None, :, None] * chord[:, None, :]
        )
        pts = self._hub_to_camera(side, ring.reshape(-1, 3))
        return project_points(pts, self.geometry.camera(side)).reshape(len(centre_hub), _OUTLINE_POINTS, 2)

    def _disk_centroids(
        self, side: str, centre_hub: F64, span: F64, chord: F64, radius: float
    ) -> tuple[F64, NDArray[np.bool_]]:
        outlines = self._disk_outlines(side, centre_hub, span, chord, radius)
        cents = np.array([polygon_centroid(o)[0] for o in outlines])
        w, h = self.rig.image_size
        inside = (
            (outlines[..., 0] >= 2)
            & (outlines[..., 0] <= w - 3)
            & (outlines[..., 1] >= 2)
            & (outlines[..., 1] <= h - 3)
        )
        return cents, np.all(inside, axis=1)

    # -- images ----------------------------------------------------------------------------
    def sky(self) -> NDArray[np.float32]:
        """The background image (height, width) float32, computed once per process."""
        if self._sky is None:
            self._sky = sky_image(self.rig)
        return np.asarray(self._sky)

    def render_frame(
        self,
        state: State,
        revolution: int,
        azimuth_index: int,
        *,
        noise: bool = True,
        blur: bool = True,
        glints: int | tuple[int, int] = 0,
        underexposed: Sequence[int] = (),
    ) -> RenderedFrame:
        """One stereo pair of ``state`` at a revolution and azimuth index, with its truth.

        ``glints``: bright specks on the blades, per image (or (left, right) counts);
        ``underexposed``: marker ids rendered with ``underexposed_factor`` of their contrast.
        """
        key = session_key(state.label)
        rng = self.rng(STREAM_FRAME, key, revolution, azimuth_index, 1)
        shape = self.frame_shape(state, revolution, azimuth_index)
        counts = (glints, glints) if isinstance(glints, int) else glints
        images: dict[str, Image] = {}
        glint_pos: dict[str, F64] = {}
        for side, count in zip(("left", "right"), counts, strict=True):
            img, glint_pos[side] = self._render_side(side, shape, rng, count, underexposed)
            images[side] = finish(img, self.rig, rng if noise else None, blur=blur)
        truth = self._truth(
            state, revolution, azimuth_index, shape, underexposed, glint_pos["left"], glint_pos["right"]
        )
        return RenderedFrame(images["left"], images["right"], truth)

    def _render_side(
        self, side: str, shape: BladeShape, rng: np.random.Generator, glints: int, underexposed: Sequence[int]
    ) -> tuple[NDArray[np.float32], F64]:
        cam = self.geometry.camera(side)
        rig = self.rig
        img = self.sky().copy()
        face = -20.0 if rig.viewpoint == "below" else 20.0  # the face towards the cameras
        hub = self._hub_to_camera(side, hub_outline(self.rotor, face_z_mm=face))
        fill_polygon(img, project_points(hub, cam), rig.blade_dn)
        for b in range(self.rotor.blade_count):
            for outline in (
                grip_outline(self.rotor, self.basis, shape, blade=b),
                blade_outline(self.rotor, self.basis, shape, blade=b),
            ):
                fill_polygon(img, project_points(self._hub_to_camera(side, outline), cam), rig.blade_dn)
        centre_hub, span, chord = self.marker_centres(shape)
        radius = self.rotor.marker_diameter_mm / 2.0
        outlines = self._disk_outlines(side, centre_hub, span, chord, radius)
        r_c, _ = self.geometry.rig_to_camera(side)
        rh, _ = self.hub_to_rig
        to_cam = r_c @ rh
        centres = self._hub_to_camera(side, centre_hub)
        under = set(int(i) for i in underexposed)
        h, w = img.shape
        margin = 3
        for j, mid in enumerate(self.marker_ids):
            o = outlines[j]
            x0 = max(math.floor(o[:, 0].min()) - margin, 0)
            y0 = max(math.floor(o[:, 1].min()) - margin, 0)
            x1 = min(math.ceil(o[:, 0].max()) + margin + 1, w)
            y1 = min(math.ceil(o[:, 1].max()) + margin + 1, h)
            if x1 <= x0 or y1 <= y0:
                continue
            level = rig.marker_dn
            if int(mid) in under:
                level = rig.blade_dn + rig.underexposed_factor * (rig.marker_dn - rig.blade_dn)
            pattern = DiskPattern(radius, level)
            plane = Plane(centres[j], to_cam @ span[j], to_cam @ chord[j])
            img[y0:y1, x0:x1] = render_plane(
                cam, img[y0:y1, x0:x1], (x0, y0), plane, pattern, ss=rig.supersample, edges=rig.edge_test
            )
        pos = np.zeros((0, 2))
        if glints > 0:
            pos = self._glints(side, shape, rng, glints, img)
        return img, pos

    def _glints(
        self, side: str, shape: BladeShape, rng: np.random.Generator, count: int, img: NDArray[np.float32]
    ) -> F64:
        """Add ``count`` glints at random points of random blades; their centres (G, 2) px."""
        s0 = self.rotor.root_radius_mm - self.rotor.hinge_offset_mm
        c = self.rotor.chord_mm
        cam = self.geometry.camera(side)
        out = []
        for _ in range(count):
            blade = int(rng.integers(self.rotor.blade_count))
            s = rng.uniform(s0, self.rotor.blade_span_mm)
            v = rng.uniform(-0.7 * c, 0.2 * c)
            sigma = rng.uniform(0.7, 1.5)
            peak = rng.uniform(90.0, 200.0)
            f = surface_frames(self.rotor, self.basis, shape, np.array([s]), blade=blade)
            p = f.point + v * f.chord
            uv = project_points(self._hub_to_camera(side, p), cam)[0]
            add_glint(img, float(uv[0]), float(uv[1]), sigma, peak)
            out.append(uv)
        return np.array(out, dtype=np.float64).reshape(-1, 2)

    # -- calibration -----------------------------------------------------------------------
    def calibration_pose(self, index: int, target_type: str | None = None) -> tuple[F64, F64]:
        """(R (3, 3), t (3,) mm), X_rig = R X_target + t, of calibration pair ``index``.

        Poses spread over a 3 x 3 grid of the field, cells 850 mm apart in a 4600 mm field
        (scaled with the rig's field across and down), +-200 mm (likewise scaled) about
        the cell centres, at ``calibration_depth`` of the distance (the paper's rig:
        4.5-5.5 m), about the point midway between the optical axes at that distance
        (:func:`view_centre`); tilted 10-40 deg (the first one square on), rolled up to 15
        deg. A draw that leaves the board partly outside either image is drawn again,
        nearer the centre.
        """
        target = self.rig.target(target_type)
        u0, v0, u1, v1 = board_extent(target)
        centre_t = np.array([(u0 + u1) / 2, (v0 + v1) / 2, 0.0])
        rl, cl = self.geometry.base_to_left
        cells = [(0, 0), (-1, -1), (1, 1), (-1, 1), (1, -1), (0, -1), (0, 1), (-1, 0), (1, 0)]
        cx, cy = cells[index % len(cells)]
        across = self.rig.field_mm / 4600.0
        down = self.rig.field_height_mm / 4600.0
        near, far = self.rig.calibration_depth
        d = self.rig.distance_mm
        centre = view_centre(self.rig, d)
        for attempt in range(200):
            rng = self.rng(STREAM_CAL_POSE, index, attempt)
            shrink = max(0.3, 1.0 - attempt / 60.0)
            pos = np.array(
                [
                    centre[0] + shrink * (cx * 850.0 * across + rng.uniform(-200.0 * across, 200.0 * across)),
                    centre[1] + shrink * (cy * 850.0 * down + rng.uniform(-200.0 * down, 200.0 * down)),
                    rng.uniform(near * d, far * d),
                ]
            )
            tilt = 0.0 if index == 0 else rng.uniform(10.0, self.rig.calibration_tilt_max_deg) * shrink
            heading = rng.uniform(0.0, 2.0 * math.pi)
            axis = np.array([math.cos(heading), math.sin(heading), 0.0]) * math.radians(tilt)
            roll = math.radians(rng.uniform(-15.0, 15.0))
            r_tb = _rodrigues(axis) @ _rodrigues(np.array([0.0, 0.0, roll]))
            origin = pos - r_tb @ centre_t
            r = rl @ r_tb
            t = rl @ (origin - cl)
            if self._outline_visible(target, r, t):
                return r, t
        raise RuntimeError(f"no pose keeps calibration target {index} inside both images")

    def _outline_visible(self, target: Target, r: F64, t: F64) -> bool:
        outline = target_outline(target) @ r.T + t
        w, h = self.rig.image_size
        for side in ("left", "right"):
            pts = self._to_camera(side, outline)
            if np.any(pts[:, 2] <= 0):
                return False
            uv = project_points(pts, self.geometry.camera(side))
            if np.any(uv < 12) or np.any(uv[:, 0] > w - 13) or np.any(uv[:, 1] > h - 13):
                return False
        return True

    def calibration_truth(self, index: int, target_type: str | None = None) -> CalibrationTruth:
        """The truth of calibration pair ``index`` (no images rendered)."""
        r, t = self.calibration_pose(index, target_type)
        return self.target_truth(self.rig.target(target_type), r, t, index=index)

    def target_truth(
        self, target: Target, rotation: F64, translation: F64, *, index: int = -1
    ) -> CalibrationTruth:
        """The truth of ``target`` posed at X_rig = rotation X_target + translation."""
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        obj = object_points(target)
        pts_rig = obj @ r.T + t
        uv: dict[str, F64] = {}
        cents: dict[str, F64] = {}
        for side in ("left", "right"):
            cam = self.geometry.camera(side)
            uv[side] = project_points(self._to_camera(side, pts_rig), cam)
            if target.type == "chessboard":
                cents[side] = uv[side].copy()
            else:
                a = np.linspace(0.0, 2.0 * math.pi, _OUTLINE_POINTS, endpoint=False)
                rad = circle_radius_mm(target)
                ring = (
                    obj[:, None, :] + rad * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)[None]
                )
                ring_rig = ring.reshape(-1, 3) @ r.T + t
                px = project_points(self._to_camera(side, ring_rig), cam).reshape(
                    len(obj), _OUTLINE_POINTS, 2
                )
                cents[side] = np.array([polygon_centroid(o)[0] for o in px])
        return CalibrationTruth(
            index,
            target,
            r,
            t,
            obj,
            pts_rig,
            uv["left"],
            uv["right"],
            cents["left"],
            cents["right"],
            self._outline_visible(target, r, t),
        )

    def render_calibration_pair(
        self, index: int, target_type: str | None = None, *, noise: bool = True, blur: bool = True
    ) -> tuple[Image, Image, CalibrationTruth]:
        """Calibration pair ``index``: left, right (height, width) uint8 (uint16 for a
        16-bit rig) and the truth."""
        truth = self.calibration_truth(index, target_type)
        left, right = self.render_target(
            truth.target,
            truth.rotation,
            truth.translation,
            rng=self.rng(STREAM_CAL_NOISE, index) if noise else None,
            blur=blur,
        )
        return left, right, truth

    def render_target(
        self,
        target: Target,
        rotation: F64,
        translation: F64,
        *,
        rng: np.random.Generator | None = None,
        blur: bool = True,
    ) -> tuple[Image, Image]:
        """Images (left, right) of ``target`` posed at X_rig = rotation X_target + translation;
        ``rng`` None renders without noise."""
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
        outline = target_outline(target) @ r.T + t
        pattern = TargetPattern(target)
        images = []
        for side in ("left", "right"):
            cam = self.geometry.camera(side)
            r_c, t_c = self.geometry.rig_to_camera(side)
            img = self.sky().copy()
            uv = project_points(self._to_camera(side, outline), cam)
            h, w = img.shape
            x0, y0 = max(int(uv[:, 0].min()) - 3, 0), max(int(uv[:, 1].min()) - 3, 0)
            x1, y1 = min(int(uv[:, 0].max()) + 4, w), min(int(uv[:, 1].max()) + 4, h)
            if x1 > x0 and y1 > y0:
                plane = Plane(r_c @ t + t_c, r_c @ r[:, 0], r_c @ r[:, 1])
                img[y0:y1, x0:x1] = render_plane(
                    cam,
                    img[y0:y1, x0:x1],
                    (x0, y0),
                    plane,
                    pattern,
                    ss=self.rig.target_supersample,
                    edges=self.rig.edge_test,
                )
            images.append(finish(img, self.rig, rng, blur=blur))
        return images[0], images[1]


def _rodrigues(rvec: F64) -> F64:
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-15:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(
        np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx), dtype=np.float64
    )
