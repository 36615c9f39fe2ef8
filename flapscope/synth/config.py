"""The synthetic rig's settings: cameras, rotor, flap physics, run states and the two presets.

Lengths are millimetres, angles degrees, intensities digital numbers (DN) on an 8-bit
scale (0..255; a 16-bit rig scales them to its ``white_level`` when an image is
finished). Every default reproduces the paper's rig (Ou et al. 2021, ../shared/METHOD.md):
a 4.6 m x 4.6 m field at about 5 m, 2048 x 2048 pixels, a 4-blade rotor of tip radius
2100 mm with 17 markers of 44 mm at 90 mm on the quarter chord of blade 0, 18 azimuths a
revolution. :mod:`flapscope.synth.zoo` names rigs of other shapes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from flapscope.formats import Target

Rotation = Literal["ccw", "cw"]
Approach = Literal["up", "down"]
Role = Literal["reference", "measurement"]
PresetName = Literal["paper", "small"]
PRESETS: tuple[PresetName, ...] = ("paper", "small")

Distortion = tuple[float, float, float, float, float]
Viewpoint = Literal["below", "above"]
ToedIn = Literal["both", "left", "right"]
BitDepth = Literal[8, 16]
EdgeTest = Literal["pinhole", "jacobian"]


@dataclass(frozen=True)
class RigConfig:
    """Two cameras looking at the rotor, and how their images are formed.

    The *base* frame (geometry.py) has its origin midway between the camera centres and z
    along the cameras' common viewing direction before toe-in: towards the rotor, up for
    ``viewpoint`` "below" (the cameras under the rotor see its lower surface, the side away
    from the thrust), down for "above" (they see the upper, thrust side). The cameras stand
    ``baseline_mm`` apart: the right one at ``baseline_angle_deg`` from the base x axis
    towards its y axis, seen from the left one (0: side by side, the right camera to the
    right, T[0] < 0; 90: the right camera below the left in image terms, T[1] < 0; 180:
    left and right swapped, T[0] > 0). Before toe-in each camera's axes are the base axes.
    ``toed_in`` says which cameras turn inwards (towards the other one) and ``toe_in_deg``
    by how much; None aims the turned axes at the base point ``distance_mm`` ahead (both:
    the axes cross there, midway; one camera: its axis crosses the other's there).
    The hub centre lies ``distance_mm`` along base z (RotorConfig.hub_offset_mm across).
    The focal length follows from ``field_mm``: the width seen at ``distance_mm``.
    ``right_roll_deg``/``right_pitch_deg`` are small mounting errors of the right camera.

    Images are ``bit_depth`` 8 (uint8) or 16 (uint16) bits; every DN setting is on the
    8-bit scale and a finished image multiplies it by ``white_level / 255`` (255: 8-bit;
    4095: 12-bit data in a 16-bit image; 65535: the full 16-bit range), so the electrons,
    hence the signal to noise ratio, are the same whatever the depth.
    """

    image_size: tuple[int, int] = (2048, 2048)  # (width, height) pixels
    field_mm: float = 4600.0
    distance_mm: float = 5000.0
    baseline_mm: float = 1400.0
    toe_in_deg: float | None = None
    toed_in: ToedIn = "both"
    baseline_angle_deg: float = 0.0
    viewpoint: Viewpoint = "below"
    right_roll_deg: float = 0.35
    right_pitch_deg: float = -0.25
    # Per-camera focal scale and principal-point offset (pixels at 2048 px, scaled with size).
    left_focal_scale: tuple[float, float] = (1.0, 1.0004)
    right_focal_scale: tuple[float, float] = (0.9985, 0.9991)
    left_principal_offset_px: tuple[float, float] = (3.2, -2.7)
    right_principal_offset_px: tuple[float, float] = (-4.1, 1.9)
    left_dist: Distortion = (-0.05, 0.012, 0.0002, -0.0004, 0.0)
    right_dist: Distortion = (-0.047, 0.010, -0.0003, 0.0002, 0.0)
    # Image formation.
    sky_dn: float = 110.0  # background level at the image centre
    sky_gradient_dn: tuple[float, float] = (14.0, -9.0)  # change across the width, the height
    sky_vignetting: float = 0.12  # fractional fall-off at the image corner
    blade_dn: float = 28.0
    marker_dn: float = 218.0
    underexposed_factor: float = 0.3  # an under-exposed marker's contrast over the blade
    blur_sigma_px: float = 0.6  # Gaussian PSF
    read_noise_dn: float = 1.5
    full_well_e: float = 10000.0  # electrons at 255 DN: shot noise var = DN * 255 / full_well
    supersample: int = 16  # samples a side in a pixel that an edge crosses
    # ... of the calibration target's edges: 16 converges (corners move < 0.005 px from 16 to
    # 32); quick tests take 8 (4 x faster: a chessboard is mostly edges).
    target_supersample: int = 16
    edge_test: EdgeTest = "pinhole"  # which pixels are sub-sampled (raster.render_plane)
    bit_depth: BitDepth = 8  # of the written images: uint8 or uint16
    white_level: int = 255  # the image value of 255 DN (the data's full scale)
    # Calibration target (formats.md target; `acircles` uses OpenCV's layout).
    chessboard: Target = field(default_factory=lambda: Target("chessboard", 9, 6, 180.0))
    circles: Target = field(default_factory=lambda: Target("circles", 7, 5, 230.0))
    acircles: Target = field(default_factory=lambda: Target("acircles", 4, 11, 150.0))
    calibration_target: Literal["chessboard", "circles", "acircles"] = "chessboard"
    calibration_pairs: int = 20
    calibration_tilt_max_deg: float = 40.0
    calibration_depth: tuple[float, float] = (0.9, 1.1)  # pose distances, fractions of distance_mm

    def __post_init__(self) -> None:
        if self.bit_depth not in (8, 16):
            raise ValueError(f"bit_depth must be 8 or 16, not {self.bit_depth!r}")
        if not 1 <= self.white_level <= (1 << self.bit_depth) - 1:
            raise ValueError(
                f"white_level {self.white_level} does not fit {self.bit_depth}-bit images "
                f"(1..{(1 << self.bit_depth) - 1})"
            )
        if self.toed_in not in ("both", "left", "right"):
            raise ValueError(f"toed_in must be 'both', 'left' or 'right', not {self.toed_in!r}")
        if self.viewpoint not in ("below", "above"):
            raise ValueError(f"viewpoint must be 'below' or 'above', not {self.viewpoint!r}")

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    @property
    def focal_px(self) -> float:
        """Nominal focal length (pixels) that sees ``field_mm`` across at ``distance_mm``."""
        return (self.width / 2.0) / (self.field_mm / 2.0 / self.distance_mm)

    @property
    def field_height_mm(self) -> float:
        """Height (mm) seen at ``distance_mm`` (square pixels: the width scaled by h / w)."""
        return self.field_mm * self.height / self.width

    @property
    def gain(self) -> float:
        """Image value per 8-bit DN: ``white_level / 255``."""
        return self.white_level / 255.0

    @property
    def toe_in(self) -> float:
        """Each camera's inward turn (degrees) of a rig with both cameras toed in."""
        if self.toe_in_deg is not None:
            return self.toe_in_deg
        return math.degrees(math.atan2(self.baseline_mm / 2.0, self.distance_mm))

    @property
    def toe_in_pair(self) -> tuple[float, float]:
        """(left, right) inward turns (degrees), each towards the other camera."""
        if self.toed_in == "both":
            return self.toe_in, self.toe_in
        one = self.toe_in_deg
        if one is None:
            one = math.degrees(math.atan2(self.baseline_mm, self.distance_mm))
        return (one, 0.0) if self.toed_in == "left" else (0.0, one)

    def target(self, kind: str | None = None) -> Target:
        k = kind or self.calibration_target
        if k == "chessboard":
            return self.chessboard
        if k == "circles":
            return self.circles
        if k == "acircles":
            return self.acircles
        raise ValueError(f"unknown calibration target type {k!r}")


@dataclass(frozen=True)
class TorsionConfig:
    """How the blade twists (deg), for a rotor with markers off the pitch axis (flapscope.synth.torsion).

    The section at arc length s from the hinge is pitched by the blade's pitch (collective +
    cyclic cos psi, with the backlash) plus a built-in twist ``builtin_tip_deg`` s / L (L the
    hinge-to-tip span; the same in every state) plus the elastic twist t(psi) sin(pi s / 2 L),
    the first torsion mode of a blade held at its root. In a measurement state the tip's
    elastic twist is t = ``mean_tip_deg[0] + [1] c`` (c the effective collective) + the
    harmonics (amplitude, phase): amp cos(k psi - phase), k = 1, 2, ... + a response to the
    cyclic, ``cyclic_tip_deg_per_deg`` cyclic cos(psi - ``cyclic_phase_deg``), + a random
    ``scatter_tip_deg`` per revolution; in the reference state only a third of that scatter.
    """

    builtin_tip_deg: float = -6.0
    mean_tip_deg: tuple[float, float] = (-0.25, -0.04)
    harmonics: tuple[tuple[float, float], ...] = ((0.12, 30.0), (0.05, 120.0), (0.02, 250.0))
    cyclic_tip_deg_per_deg: float = -0.04
    cyclic_phase_deg: float = 15.0
    scatter_tip_deg: float = 0.02


@dataclass(frozen=True)
class RotorConfig:
    """The rotor, its marker layout and how its shaft stands against the rig.

    Markers ``1..marker_count`` lie on blade 0's quarter-chord line, the first at
    ``first_marker_radius_mm`` and the rest ``marker_pitch_mm`` apart. The shaft's line is
    tilted by ``shaft_tilt_deg`` from the base z axis (the cameras' viewing direction)
    towards ``shaft_tilt_heading_deg`` (from base x towards base y); hub Z, the thrust side,
    points away from the cameras of a rig below the rotor and towards those of a rig above
    it (RigConfig.viewpoint). The hub centre sits ``hub_offset_mm`` (base x, y) off the
    cameras' midline; the hub X axis (blade 0 at azimuth 0) is turned ``x_heading_deg``
    from the base x axis (projected into the rotor plane).
    """

    tip_radius_mm: float = 2100.0
    hinge_offset_mm: float = 150.0
    blade_count: int = 4
    rotation: Rotation = "ccw"
    chord_mm: float = 130.0
    root_radius_mm: float = 280.0  # blade length 1820 mm
    hub_radius_mm: float = 170.0
    marker_count: int = 17
    marker_diameter_mm: float = 44.0
    marker_pitch_mm: float = 90.0
    first_marker_radius_mm: float = 600.0
    azimuths_per_rev: int = 18
    azimuth0_deg: float = 0.0
    shaft_tilt_deg: float = 1.4
    shaft_tilt_heading_deg: float = 35.0
    hub_offset_mm: tuple[float, float] = (38.0, -24.0)
    x_heading_deg: float = 25.0
    # Markers off the pitch axis (radius_mm, chord_mm; campaign.json markers[].chord_mm) on every
    # marked blade, ids after its line's, and how the blades twist (None: a rigid pitch, no
    # built-in twist).
    chord_markers: tuple[tuple[float, float], ...] = ()
    torsion: TorsionConfig | None = None

    @property
    def blade_span_mm(self) -> float:
        """Hinge to tip (L in the flap model)."""
        return self.tip_radius_mm - self.hinge_offset_mm

    def marker_radii_mm(self) -> tuple[float, ...]:
        """The radii of the markers on the pitch axis (the quarter-chord line)."""
        return tuple(self.first_marker_radius_mm + j * self.marker_pitch_mm for j in range(self.marker_count))

    def marker_layout_mm(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(radii, chords) of every marker of a marked blade in id order: the line's, then
        ``chord_markers`` (flapscope.synth.blades adds blade 0's guide, when it has one)."""
        radii = self.marker_radii_mm() + tuple(r for r, _ in self.chord_markers)
        chords = (0.0,) * self.marker_count + tuple(c for _, c in self.chord_markers)
        return radii, chords

    def azimuth_deg(self, azimuth_index: int) -> float:
        return self.azimuth0_deg + azimuth_index * 360.0 / self.azimuths_per_rev


@dataclass(frozen=True)
class FlapConfig:
    """Flap physics, tuned to the paper's magnitudes at the outermost marker (2040 mm).

    Measurement states (all at the design speed): with effective collective
    c = collective + (+backlash/2 if approached from above, -backlash/2 from below),
    the mean flap at the tuning radius is ``mean_tip_mm[0] + [1] c + [2] c^2``, split
    between a rigid rotation about the hinge and an elastic quartic bending shape; a
    natural 1/rev (``one_per_rev_mm[0] + [1] c``, peak at ``one_per_rev_phase_deg``),
    2/rev..5/rev harmonics of the elastic shape, and a cyclic response of
    ``cyclic_gain`` degrees of rigid flap per degree of cyclic, lagging the cyclic pitch
    (peak at psi = 0) by ``cyclic_lag_deg``. Each revolution's shape is perturbed at
    random (coning, 1/rev and bending), with ``scatter_tip_mm`` at the tuning radius (more
    near 0 deg collective, where the paper notes the blade is unsteady).
    The reference state is a rigid, axisymmetric coning of ``reference_tip_mm``.
    Lead-lag (positive: behind the nominal azimuth) is ``lag_deg[0] + [1] c`` plus a 1/rev.
    """

    mean_tip_mm: tuple[float, float, float] = (23.6, 6.35, 0.71)
    elastic_fraction: float = 0.3
    one_per_rev_mm: tuple[float, float] = (2.6, 0.72)
    one_per_rev_phase_deg: float = 10.0
    harmonics_mm: tuple[float, ...] = (1.1, 0.55, 0.28, 0.14)  # 2/rev..5/rev at the tuning radius
    harmonic_phases_deg: tuple[float, ...] = (40.0, 110.0, 200.0, 300.0)
    cyclic_gain: float = 0.5
    cyclic_lag_deg: float = 80.0
    backlash_deg: float = 0.2
    reference_tip_mm: float = 1.2
    scatter_tip_mm: float = 0.8
    scatter_low_collective_mm: float = 0.6  # extra scatter, decaying with collective (1/deg)
    reference_scatter_tip_mm: float = 0.25
    lag_deg: tuple[float, float] = (0.25, 0.045)
    lag_one_per_rev_deg: float = 0.03
    lag_scatter_deg: float = 0.01
    azimuth_jitter_deg: float = 0.02
    tuning_radius_mm: float = 2040.0


@dataclass(frozen=True)
class BladeOffsets:
    """How one blade departs from the rotor's nominal blade in the measurement states.

    ``pitch_deg``: a collective pitch offset (a pitch link out of adjustment), so the blade
    flaps as the rotor would at that much more collective: the track split; ``lag_deg``:
    an in-plane offset, positive behind the nominal azimuth (a drag difference, a trim tab);
    ``bending_scale``: the blade's elastic (bending) flap over the nominal blade's (a softer
    blade bends more). The reference state (the slow flat run) is the same for every blade.
    """

    pitch_deg: float = 0.0
    lag_deg: float = 0.0
    bending_scale: float = 1.0


#: The offsets of blades 0..4 when several blades are marked: blade 0 is the nominal blade,
#: on the paper's rotor the others split the track at 0.95 R by up to 1.3 mm (against the
#: blades' mean) at 0 deg of collective and 4.6 mm at 8 deg.
DEFAULT_BLADE_OFFSETS: tuple[BladeOffsets, ...] = (
    BladeOffsets(),
    BladeOffsets(pitch_deg=0.15, lag_deg=0.04, bending_scale=1.06),
    BladeOffsets(pitch_deg=-0.12, lag_deg=-0.03, bending_scale=0.95),
    BladeOffsets(pitch_deg=0.06, lag_deg=0.06, bending_scale=1.03),
    BladeOffsets(pitch_deg=-0.05, lag_deg=-0.05, bending_scale=0.98),
)


@dataclass(frozen=True)
class BladesConfig:
    """Which blades carry markers, and how each blade differs from the others.

    ``marked``: blades 0 .. marked - 1 carry the rotor's marker layout (1: blade 0 alone,
    the paper's rig, rendered exactly as before: the unmarked blades follow blade 0's flap).
    With more than one, every blade flaps by its own :class:`BladeOffsets` (``offsets``, by
    blade; None: :data:`DEFAULT_BLADE_OFFSETS`) with its own revolution scatter, and
    ``guide`` puts a guide marker on blade 0 one marker pitch inboard of its first marker
    (campaign.json ``markers[].guide``, docs/formats.md), the marker that names blade 0.
    """

    marked: int = 1
    guide: bool = True
    offsets: tuple[BladeOffsets, ...] | None = None

    @property
    def several(self) -> bool:
        return self.marked > 1

    def offsets_of(self, blade: int) -> BladeOffsets:
        """Blade ``blade``'s offsets (none for a rig with one marked blade)."""
        if not self.several:
            return BladeOffsets()
        table = DEFAULT_BLADE_OFFSETS if self.offsets is None else self.offsets
        return table[blade] if blade < len(table) else BladeOffsets()

    def has_guide(self) -> bool:
        return self.several and self.guide


@dataclass(frozen=True)
class State:
    """One run state of the rotor (a session)."""

    label: str
    role: Role
    rotor_speed_rpm: float
    collective_deg: float
    collective_approach: Approach | None
    cyclic_deg: float

    @staticmethod
    def make(
        rotor_speed_rpm: float,
        collective_deg: float,
        *,
        approach: Approach | None = None,
        cyclic_deg: float = 0.0,
        role: Role = "measurement",
    ) -> State:
        """A state with the conventional label, e.g. ``750rpm-col4-down-cyc1.0``."""
        label = f"{rotor_speed_rpm:g}rpm-col{collective_deg:g}"
        if approach is not None:
            label += f"-{approach}"
        if cyclic_deg:
            label += f"-cyc{cyclic_deg:.1f}"
        return State(label, role, float(rotor_speed_rpm), float(collective_deg), approach, float(cyclic_deg))


@dataclass(frozen=True)
class CampaignOptions:
    """What a written campaign holds beyond the rig: sizes and optional imperfections."""

    revolutions: int = 100
    drop_rate: float = 0.002  # frames missing from a session: this fraction, rounded
    underexposed_rate: float = 0.005  # fraction of marker images rendered under-exposed
    glints_per_image: float = 0.5  # mean number of glints (Poisson)


def paper_states() -> tuple[State, ...]:
    """The 15 states of the paper's Table 1."""
    states = [State.make(50, 0, role="reference")]
    for col in (0, 1, 2, 3):
        states.append(State.make(750, col))
    states.append(State.make(750, 4, approach="up"))
    states.append(State.make(750, 4, approach="down"))
    for cyc in (0.5, 1.0, 1.5):
        states.append(State.make(750, 4, approach="down", cyclic_deg=cyc))
    for col_hi in (5.0, 6.0, 7.0, 8.0, 8.5):
        states.append(State.make(750, col_hi))
    return tuple(states)


def small_states() -> tuple[State, ...]:
    """Five states: the reference, 0 deg, the 4 deg (down) cyclic pair and 8 deg."""
    return (
        State.make(50, 0, role="reference"),
        State.make(750, 0),
        State.make(750, 4, approach="down"),
        State.make(750, 4, approach="down", cyclic_deg=1.0),
        State.make(750, 8),
    )


@dataclass(frozen=True)
class Preset:
    name: str
    rig: RigConfig
    rotor: RotorConfig
    flap: FlapConfig
    states: tuple[State, ...]
    options: CampaignOptions


def preset(name: str) -> Preset:
    """The ``paper`` or ``small`` preset (docs/synth-truth.md lists their parameters).

    ``small`` keeps the paper's rotor and field but renders 1024 x 1024 images with a
    2000 mm baseline (the same depth resolution per pixel of disparity as 2048 px at
    1400 mm within 40 %), 12 calibration pairs, five states and 2 revolutions.
    """
    if name == "paper":
        return Preset("paper", RigConfig(), RotorConfig(), FlapConfig(), paper_states(), CampaignOptions())
    if name == "small":
        rig = replace(RigConfig(), image_size=(1024, 1024), baseline_mm=2000.0, calibration_pairs=12)
        options = CampaignOptions(revolutions=2, drop_rate=0.03, underexposed_rate=0.01, glints_per_image=0.5)
        return Preset("small", rig, RotorConfig(), FlapConfig(), small_states(), options)
    raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
