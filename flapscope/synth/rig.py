"""The synthetic rotor rig: a stereo camera pair under a flapping rotor, with ground truth.

Every random draw comes from a stream keyed by (seed, what, session, revolution,
azimuth), so a frame is the same whichever process renders it and whatever else is
rendered. Sessions are keyed by the CRC-32 of their label, so a state's scatter does not
depend on which other states a preset holds. Several marked blades
(:mod:`flapscope.synth.blades`) each draw their revolution scatter from a stream of their
own; blade 0's is the one-blade rig's, so blade 0 renders the same either way. A layout
with markers off the pitch axis (RotorConfig.chord_markers, :mod:`flapscope.synth.torsion`)
puts them on every marked blade, each at its chord offset on its own twisted surface.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Calibration, Campaign, MarkerSpec, Rotor
from flapscope.formats.images import Image
from flapscope.synth.blade import SurfaceFrames, blade_outline, grip_outline, hub_outline, surface_frames
from flapscope.synth.blades import MarkedBlade, marked_blades, offset_state, own_shape
from flapscope.synth.config import (
    BladesConfig,
    CampaignOptions,
    FlapConfig,
    RigConfig,
    RotorConfig,
    State,
    paper_states,
    preset,
)
from flapscope.synth.flap import BladeShape, RevolutionScatter, ShapeBasis, blade_shape
from flapscope.synth.geometry import build_geometry, project_points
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
from flapscope.synth.rig_calibration import STREAM_CAL_NOISE, STREAM_CAL_POSE, CalibrationRendering
from flapscope.synth.truth import FrameTruth, RenderedFrame

F64 = NDArray[np.float64]

# Random streams.
STREAM_FRAME, STREAM_REVOLUTION, STREAM_CAMPAIGN = 1, 2, 3
STREAM_BLADE_REVOLUTION = 6  # the revolution scatter of blades 1.. of a rig with several marked
_OUTLINE_POINTS = 720
__all__ = ["STREAM_CAL_NOISE", "STREAM_CAL_POSE", "STREAM_CAMPAIGN", "SyntheticRig", "session_key"]


def session_key(label: str) -> int:
    """The stable integer that keys a session's random streams."""
    return zlib.crc32(label.encode("utf-8"))


class SyntheticRig(CalibrationRendering):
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
        blades: BladesConfig | None = None,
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
        self.blades = blades or BladesConfig()
        self.layouts: tuple[MarkedBlade, ...] = marked_blades(self.rotor, self.blades)
        # Blade 0's markers (with its guide, if any), in id order: flap.csv's.
        first = self.layouts[0]
        self.marker_radii = first.radii_mm.copy()
        self.marker_chord = first.chord_mm.copy()  # mm towards the leading edge
        self.marker_arc = first.arcs_mm.copy()
        self.marker_ids = first.ids.copy()
        self._marker_of = {
            int(i): (lay.blade, float(a), float(c))
            for lay in self.layouts
            for i, a, c in zip(lay.ids, lay.arcs_mm, lay.chord_mm, strict=True)
        }
        refs = [s for s in self._states if s.role == "reference"]
        self.reference = refs[0] if refs else State.make(50, 0, role="reference")
        self._sky: Any = None

    @classmethod
    def from_preset(cls, name: str, seed: int = 0, *, blades: BladesConfig | None = None) -> SyntheticRig:
        p = preset(name)
        return cls(
            p.rig,
            p.rotor,
            p.flap,
            p.states,
            seed=seed,
            name=f"synth-{p.name}",
            options=p.options,
            blades=blades,
        )

    @property
    def several(self) -> bool:
        """Whether more than one blade is marked (each blade then flaps by its own offsets)."""
        return self.blades.several

    @property
    def all_marker_ids(self) -> NDArray[np.int64]:
        """Every marked blade's marker ids, ascending."""
        return np.array(sorted(self._marker_of), dtype=np.int64)

    def blade_of(self, marker_id: int) -> int:
        """The blade of marker ``marker_id`` (KeyError for none)."""
        return self._marker_of[int(marker_id)][0]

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
        specs = [
            MarkerSpec(
                int(i),
                lay.blade,
                float(rad),
                r.marker_diameter_mm,
                chord_mm=float(c),
                guide=int(i) == lay.guide_id,
            )
            for lay in self.layouts
            for i, rad, c in zip(lay.ids, lay.radii_mm, lay.chord_mm, strict=True)
        ]
        markers = tuple(sorted(specs, key=lambda m: m.id))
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

    def blade_azimuth_deg(self, azimuth_index: int, blade: int) -> float:
        """Blade ``blade``'s nominal azimuth at an azimuth index: psi + blade * 360 / B."""
        return self.rotor.azimuth_deg(azimuth_index) + blade * 360.0 / self.rotor.blade_count

    def blade_model_shape(self, state: State, blade: int, psi_deg: float) -> BladeShape:
        """Blade ``blade``'s noise-free shape at its own azimuth ``psi_deg`` (any angle)."""
        if not self.several:
            return blade_shape(self.flap, self.rotor, state, psi_deg)
        return own_shape(self.flap, self.rotor, state, psi_deg, None, self.blades.offsets_of(blade))

    def blade_frame_shape(self, state: State, revolution: int, azimuth_index: int, blade: int) -> BladeShape:
        """Blade ``blade``'s shape in one frame, at its own azimuth (blade 0: :meth:`frame_shape`).

        With one marked blade every blade is blade 0's shape turned to its place."""
        shape0 = self.frame_shape(state, revolution, azimuth_index)
        if blade == 0:
            return shape0
        psi = shape0.azimuth_deg + blade * 360.0 / self.rotor.blade_count
        if not self.several:
            return replace(shape0, azimuth_deg=psi)
        off = self.blades.offsets_of(blade)
        rng = self.rng(STREAM_BLADE_REVOLUTION, session_key(state.label), revolution, blade)
        scatter = RevolutionScatter.draw(self.flap, offset_state(state, off), rng)
        return own_shape(self.flap, self.rotor, state, psi, scatter, off)

    def _frame_blades(
        self, state: State, revolution: int, azimuth_index: int
    ) -> list[tuple[BladeShape, int]]:
        """Every blade's (shape, blade index for surface_frames) in one frame: with one marked
        blade, blade 0's shape with each blade's index (today's rendering); with several, each
        blade's own shape at its own azimuth with index 0."""
        shape0 = self.frame_shape(state, revolution, azimuth_index)
        if not self.several:
            return [(shape0, b) for b in range(self.rotor.blade_count)]
        return [(shape0, 0)] + [
            (self.blade_frame_shape(state, revolution, azimuth_index, b), 0)
            for b in range(1, self.rotor.blade_count)
        ]

    def true_flap_mm(
        self, state: State, azimuth_index: int, marker_ids: Sequence[int] | NDArray[np.int64] | None = None
    ) -> F64:
        """Noise-free model flap (M,) mm of ``marker_ids`` (default blade 0's) at an azimuth."""
        ids = self.marker_ids if marker_ids is None else np.asarray(marker_ids, dtype=np.int64)
        bad = [int(i) for i in ids if int(i) not in self._marker_of]
        if bad:
            raise ValueError(
                f"marker ids {bad} are not in the layout ({', '.join(map(str, self.all_marker_ids))})"
            )
        out = np.empty(len(ids))
        for k, mid in enumerate(ids):
            blade, arc, chord = self._marker_of[int(mid)]
            psi = self.blade_azimuth_deg(azimuth_index, blade)
            s, c = np.array([arc]), np.array([chord])
            z = self._centre_z(self.blade_model_shape(state, blade, psi), s, c)[0]
            z_ref = self._centre_z(self.blade_model_shape(self.reference, blade, psi), s, c)[0]
            out[k] = z - z_ref
        return out

    def _centre_z(self, shape: BladeShape, arcs: F64, chords: F64) -> F64:
        """Hub Z (mm) of marker centres at ``arcs`` from the hinge and ``chords`` mm from the pitch
        axis in ``shape``: the deflection, plus the chord offset's rise with the section's pitch."""
        z = self.basis.deflection(shape, arcs)
        if np.any(chords != 0.0):
            z = z + chords * surface_frames(self.rotor, self.basis, shape, arcs).chord[:, 2]
        return np.asarray(z, dtype=np.float64)

    @staticmethod
    def _centres(lay: MarkedBlade, f: SurfaceFrames) -> F64:
        """(K, 3) hub-frame centres of ``lay``'s marker disks: on the pitch axis, or ``chord_mm``
        from it along the section's chord."""
        return np.asarray(f.point + lay.chord_mm[:, None] * f.chord, dtype=np.float64)

    # -- truth -----------------------------------------------------------------------------
    def _hub_to_camera(self, side: str, points_hub: F64) -> F64:
        rh, th = self.hub_to_rig
        return self._to_camera(side, points_hub @ rh.T + th)

    def frame_truth(
        self, state: State, revolution: int, azimuth_index: int, *, underexposed: Sequence[int] = ()
    ) -> FrameTruth:
        """Everything known about one frame's markers (no images are rendered)."""
        blades = self._frame_blades(state, revolution, azimuth_index)
        return self._truth(
            state, revolution, azimuth_index, blades, underexposed, np.zeros((0, 2)), np.zeros((0, 2))
        )

    def _marked_frames(
        self, blades: Sequence[tuple[BladeShape, int]]
    ) -> list[tuple[MarkedBlade, SurfaceFrames]]:
        """Each marked blade's markers' surface frames in one frame."""
        return [
            (
                lay,
                surface_frames(
                    self.rotor, self.basis, blades[lay.blade][0], lay.arcs_mm, blade=blades[lay.blade][1]
                ),
            )
            for lay in self.layouts
        ]

    def _truth(
        self,
        state: State,
        revolution: int,
        azimuth_index: int,
        blades: Sequence[tuple[BladeShape, int]],
        underexposed: Sequence[int],
        glints_left: F64,
        glints_right: F64,
    ) -> FrameTruth:
        shape = blades[0][0]
        marked = self._marked_frames(blades)
        ids = np.concatenate([lay.ids for lay, _ in marked])
        order = np.argsort(ids, kind="stable")
        ids = ids[order]
        radii = np.concatenate([lay.radii_mm for lay, _ in marked])[order]
        point = np.concatenate([self._centres(lay, f) for lay, f in marked])[order]
        span, chord, normal = (
            np.concatenate([getattr(f, k) for _, f in marked])[order] for k in ("span", "chord", "down")
        )
        if self.rig.viewpoint != "below":
            normal = -normal
        rh, th = self.hub_to_rig
        centre_rig = point @ rh.T + th
        normal_rig = normal @ rh.T
        ref_z = np.concatenate(
            [
                self._centre_z(
                    self.blade_model_shape(
                        self.reference, lay.blade, self.blade_azimuth_deg(azimuth_index, lay.blade)
                    ),
                    lay.arcs_mm,
                    lay.chord_mm,
                )
                for lay, _ in marked
            ]
        )[order]
        out: dict[str, Any] = {}
        for side in ("left", "right"):
            cam = self.geometry.camera(side)
            c_cam = self._to_camera(side, centre_rig)
            out[f"uv_{side}"] = project_points(c_cam, cam)
            cents, vis = self._disk_centroids(side, point, span, chord, self.rotor.marker_diameter_mm / 2)
            out[f"centroid_{side}"] = cents
            out[f"visible_{side}"] = vis
        under = np.isin(ids, np.asarray(list(underexposed), dtype=np.int64))
        m = len(ids)
        row_blade = np.concatenate([np.full(lay.ids.size, lay.blade, dtype=np.int64) for lay, _ in marked])[
            order
        ]
        angles = np.array(
            [[blades[b][0].azimuth_deg + blades[b][1] * 360.0 / self.rotor.blade_count, blades[b][0].lag_deg,
              blades[b][0].pitch_deg] for b in row_blade],
            dtype=np.float64,
        ).reshape(m, 3)  # fmt: skip
        return FrameTruth(
            label=state.label,
            revolution=revolution,
            azimuth_index=azimuth_index,
            azimuth_deg=self.rotor.azimuth_deg(azimuth_index),
            blade_azimuth_deg=shape.azimuth_deg,
            lag_deg=shape.lag_deg,
            pitch_deg=shape.pitch_deg,
            marker_ids=ids,
            radius_mm=radii,
            diameter_mm=np.full(m, self.rotor.marker_diameter_mm),
            centre_rig_mm=centre_rig,
            centre_hub_mm=point.copy(),
            normal_rig=normal_rig,
            uv_left=out["uv_left"],
            uv_right=out["uv_right"],
            centroid_left=out["centroid_left"],
            centroid_right=out["centroid_right"],
            visible_left=out["visible_left"],
            visible_right=out["visible_right"],
            flap_mm=point[:, 2] - ref_z,
            underexposed=under,
            glints_left=glints_left,
            glints_right=glints_right,
            twist_tip_deg=shape.twist_tip_deg,
            blade=row_blade if self.several else None,
            blade_angles_deg=angles if self.several else None,
        )

    def marker_outlines(self, state: State, revolution: int, azimuth_index: int, side: str) -> F64:
        """Projected outlines (M, 720, 2) px, (x, y), distorted, of one frame's marker disks
        in camera ``side`` ('left' or 'right'), rows in marker id order (no images rendered)."""
        marked = self._marked_frames(self._frame_blades(state, revolution, azimuth_index))
        ids = np.concatenate([lay.ids for lay, _ in marked])
        order = np.argsort(ids, kind="stable")
        point = np.concatenate([self._centres(lay, f) for lay, f in marked])[order]
        span, chord = (np.concatenate([getattr(f, k) for _, f in marked])[order] for k in ("span", "chord"))
        return self._disk_outlines(side, point, span, chord, self.rotor.marker_diameter_mm / 2.0)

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
        blades = self._frame_blades(state, revolution, azimuth_index)
        counts = (glints, glints) if isinstance(glints, int) else glints
        images: dict[str, Image] = {}
        glint_pos: dict[str, F64] = {}
        for side, count in zip(("left", "right"), counts, strict=True):
            img, glint_pos[side] = self._render_side(side, blades, rng, count, underexposed)
            images[side] = finish(img, self.rig, rng if noise else None, blur=blur)
        truth = self._truth(
            state, revolution, azimuth_index, blades, underexposed, glint_pos["left"], glint_pos["right"]
        )
        return RenderedFrame(images["left"], images["right"], truth)

    def _render_side(
        self,
        side: str,
        blades: Sequence[tuple[BladeShape, int]],
        rng: np.random.Generator,
        glints: int,
        underexposed: Sequence[int],
    ) -> tuple[NDArray[np.float32], F64]:
        cam = self.geometry.camera(side)
        rig = self.rig
        img = self.sky().copy()
        face = -20.0 if rig.viewpoint == "below" else 20.0  # the face towards the cameras
        hub = self._hub_to_camera(side, hub_outline(self.rotor, face_z_mm=face))
        fill_polygon(img, project_points(hub, cam), rig.blade_dn)
        for shape, b in blades:
            for outline in (
                grip_outline(self.rotor, self.basis, shape, blade=b),
                blade_outline(self.rotor, self.basis, shape, blade=b),
            ):
                fill_polygon(img, project_points(self._hub_to_camera(side, outline), cam), rig.blade_dn)
        radius = self.rotor.marker_diameter_mm / 2.0
        r_c, _ = self.geometry.rig_to_camera(side)
        rh, _ = self.hub_to_rig
        to_cam = r_c @ rh
        under = set(int(i) for i in underexposed)
        h, w = img.shape
        margin = 3
        for lay, f in self._marked_frames(blades):
            centre_hub = self._centres(lay, f)
            outlines = self._disk_outlines(side, centre_hub, f.span, f.chord, radius)
            centres = self._hub_to_camera(side, centre_hub)
            for j, mid in enumerate(lay.ids):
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
                plane = Plane(centres[j], to_cam @ f.span[j], to_cam @ f.chord[j])
                img[y0:y1, x0:x1] = render_plane(
                    cam, img[y0:y1, x0:x1], (x0, y0), plane, pattern, ss=rig.supersample, edges=rig.edge_test
                )
        pos = np.zeros((0, 2))
        if glints > 0:
            pos = self._glints(side, blades, rng, glints, img)
        return img, pos

    def _glints(
        self,
        side: str,
        blades: Sequence[tuple[BladeShape, int]],
        rng: np.random.Generator,
        count: int,
        img: NDArray[np.float32],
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
            shape, index = blades[blade]
            f = surface_frames(self.rotor, self.basis, shape, np.array([s]), blade=index)
            p = f.point + v * f.chord
            uv = project_points(self._hub_to_camera(side, p), cam)[0]
            add_glint(img, float(uv[0]), float(uv[1]), sigma, peak)
            out.append(uv)
        return np.array(out, dtype=np.float64).reshape(-1, 2)
