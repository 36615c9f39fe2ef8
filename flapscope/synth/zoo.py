"""A zoo of named stereo rigs unlike the paper's, so that every heuristic downstream can be
tested on rigs of every shape.

The pipeline was built and tuned on one rig shape (two cameras under the rotor, side by
side along x, toed in symmetrically to aim at the hub). Each rig here changes what such
a pipeline may quietly assume: parallel or far-crossing optical axes, one camera toed in,
a vertical or swapped baseline, a rig above the rotor looking down, an oblique view,
sensors from 2 to 5 MP (square or not), 8-bit, 12-bit-in-16 and 16-bit images, cw and ccw
rotors, 18 to 36 azimuths a revolution, 3 to 5 blades, 8 to 20 markers, mild and strong
lens distortion. docs/synth-truth.md tables them.

>>> rig = zoo_rig("far-cross", "small", seed=0)     # a SyntheticRig
>>> rig_names()[:3]
('paper', 'far-cross', 'parallel')

Every rig's field (written out in its builder) is the fitted one (:func:`fitted_field`,
:func:`flapscope.synth.geometry.fitted_field_mm`), so that the whole rotor disk, flapped
up to 170 mm, is inside both images at every azimuth; its calibration targets and poses
scale with that field. Rigs with mild distortion keep RigConfig's defaults, which are
``MILD_LEFT`` and ``MILD_RIGHT``. ``preset`` "paper" renders a rig at
full size with the paper's 15 states (Table 1) and 100 revolutions; "small" at
``small_scale`` of each linear dimension (the same field and geometry, so the same
focal length in field terms) with the small preset's five states and 2 revolutions,
chosen so that a marker is still at least 9 px across. ``paper`` is the exception: its
two sizes are exactly the ``paper`` and ``small`` presets (the small one has a 2000 mm
baseline), byte for byte.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Target
from flapscope.synth.config import (
    PRESETS,
    BladesConfig,
    Distortion,
    FlapConfig,
    Preset,
    RigConfig,
    RotorConfig,
)
from flapscope.synth.config import preset as named_preset
from flapscope.synth.geometry import fitted_field_mm
from flapscope.synth.rig import SyntheticRig

F64 = NDArray[np.float64]

# Lens distortion (k1, k2, p1, p2, k3), OpenCV's 5-coefficient model. Mild: the paper
# rig's (2 % barrel at its image corners). Strong: a short wide-angle lens, 12-16 %
# barrel at the zoo images' corners (undistorted radius 0.8-0.95); its radial curve
# r (1 + k1 r^2 + k2 r^4 + k3 r^6) keeps a slope >= 0.6 out to r = 1.6, well past every
# corner, so it is monotone over every image.
MILD_LEFT: Distortion = (-0.05, 0.012, 0.0002, -0.0004, 0.0)
MILD_RIGHT: Distortion = (-0.047, 0.010, -0.0003, 0.0002, 0.0)
STRONG_LEFT: Distortion = (-0.25, 0.10, 0.0008, -0.0006, -0.015)
STRONG_RIGHT: Distortion = (-0.24, 0.095, -0.0005, 0.0007, -0.012)

FIT_MARGIN = 0.015  # of the image's shorter side: the disk's clearance from every border
FIT_FLAP_MM = (-40.0, 0.0, 80.0, 170.0)  # hub heights of the fitted tip circle
OUTER_MARKER_MM = 2040.0  # every layout ends at the flap model's tuning radius


@dataclass(frozen=True)
class ZooRig:
    """One named rig: its cameras and rotor at full size, and how its small size is made.

    ``rig`` is the full-size RigConfig (field fitted, targets scaled), ``rotor`` the rotor
    and its marker layout. The small size scales the image by ``small_scale`` (each linear
    dimension; the same field), or is ``small_rig`` when given (``paper``: the small
    preset's). ``description`` is the builder's docstring.
    """

    name: str
    description: str
    rig: RigConfig
    rotor: RotorConfig
    small_scale: float = 0.5
    small_rig: RigConfig | None = None

    @property
    def summary(self) -> str:
        """The description's first line."""
        return self.description.splitlines()[0] if self.description else self.name

    def rig_config(self, size: str) -> RigConfig:
        """The RigConfig of ``size`` "paper" (full) or "small"."""
        if size == "paper":
            return self.rig
        if size == "small":
            if self.small_rig is not None:
                return self.small_rig
            return scaled(self.rig, self.small_scale, calibration_pairs=12)
        raise ValueError(f"unknown preset {size!r}; choose one of {', '.join(PRESETS)}")

    def preset(self, size: str = "small", *, revolutions: int | None = None) -> Preset:
        """The rig at ``size`` "paper" or "small" with that preset's states and options;
        ``revolutions`` (None: the preset's) sets the campaign's revolutions."""
        base = named_preset(size)
        options = base.options if revolutions is None else replace(base.options, revolutions=int(revolutions))
        if self.name == "paper":  # exactly today's presets
            return replace(base, options=options)
        return Preset(
            f"{self.name}-{size}", self.rig_config(size), self.rotor, FlapConfig(), base.states, options
        )


def scaled(rig: RigConfig, factor: float, *, calibration_pairs: int | None = None) -> RigConfig:
    """``rig`` with images ``factor`` times as large each way (rounded to whole pixels) and
    the same field, so the same view at a focal length ``factor`` times as long."""
    w, h = rig.image_size
    size = (round(w * factor), round(h * factor))
    pairs = rig.calibration_pairs if calibration_pairs is None else calibration_pairs
    return replace(rig, image_size=size, calibration_pairs=pairs)


def with_markers(rotor: RotorConfig, count: int, *, pitch_mm: float, diameter_mm: float) -> RotorConfig:
    """``rotor`` with ``count`` markers of ``diameter_mm`` ``pitch_mm`` apart on blade 0, the
    outermost at the flap model's tuning radius (2040 mm).

    The chord widens where it must so that each marker keeps max(12 mm, 0.3 diameters) of
    blade between its rim and the leading edge (a quarter chord ahead of the marker line):
    markers are laid out inside a blade, not hanging over its edge against the sky.
    """
    clearance = max(12.0, 0.3 * diameter_mm)
    return replace(
        rotor,
        chord_mm=max(rotor.chord_mm, 4.0 * (diameter_mm / 2.0 + clearance)),
        marker_count=count,
        marker_pitch_mm=pitch_mm,
        first_marker_radius_mm=OUTER_MARKER_MM - (count - 1) * pitch_mm,
        marker_diameter_mm=diameter_mm,
    )


def tip_circle_hub(rotor: RotorConfig, *, samples: int = 720) -> F64:
    """Points (samples * 4, 3) mm, hub frame, of the tip circle (tip radius + 10 mm, for
    the blade tips' corners) at the hub heights of ``FIT_FLAP_MM``: the disk a rig's field
    must hold at every azimuth and flap."""
    a = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    r = rotor.tip_radius_mm + 10.0
    return np.vstack(
        [np.column_stack([r * np.cos(a), r * np.sin(a), np.full_like(a, z)]) for z in FIT_FLAP_MM]
    )


def scaled_targets(rig: RigConfig) -> RigConfig:
    """``rig`` with its calibration targets' pitches scaled to its field as the paper's
    (180, 230 and 150 mm in a 4600 mm field), by the field's shorter side, whole mm."""
    s = min(rig.field_mm, rig.field_height_mm) / 4600.0

    def scale(t: Target) -> Target:
        return Target(t.type, t.columns, t.rows, float(round(t.pitch_mm * s)))

    return replace(
        rig, chessboard=scale(rig.chessboard), circles=scale(rig.circles), acircles=scale(rig.acircles)
    )


def fitted_field(rig: RigConfig, rotor: RotorConfig) -> float:
    """The field (mm across at ``distance_mm``) that holds the rotor disk in both images,
    ``FIT_MARGIN`` of the shorter side from every border, rounded up to 10 mm: the rule
    every zoo rig's ``field_mm`` follows (tests/unit/synth/test_zoo.py checks it)."""
    margin = FIT_MARGIN * min(rig.image_size)
    field = fitted_field_mm(rig, rotor, tip_circle_hub(rotor), margin_px=margin)
    return 10.0 * math.ceil(field / 10.0)


def _zoo(
    builder: Callable[[], tuple[RigConfig, RotorConfig, float]],
) -> ZooRig:
    rig, rotor, small_scale = builder()
    name = builder.__name__.strip("_").replace("_", "-")
    # Sub-sample every pixel an edge may cross, also where an oblique view or a strong
    # lens stretches the plane (the paper presets keep their pinhole test, and bytes).
    full = scaled_targets(replace(rig, edge_test="jacobian"))
    return ZooRig(name, inspect.getdoc(builder) or "", full, rotor, small_scale)


# -- the rigs ------------------------------------------------------------------------------
# Each builder returns (full-size rig, rotor, small scale); its docstring is the rig's
# description (docs/synth-truth.md repeats it). Figures in them were measured with
# tests/unit/synth/test_zoo.py's helpers; "at worst" is the smallest equal-area diameter
# of a projected marker over 8 frames round the disk at 0 and 8 deg collective. Every
# field_mm is the fitted_field rule's value (test_zoo checks it).


def _far_cross() -> tuple[RigConfig, RotorConfig, float]:
    """The reported rig: only the right camera toed in, axes crossing twice as far as the rotor.

    1600 x 1400 (2.2 MP), 8-bit, strong distortion; the cameras 950 mm apart side by
    side, 4500 mm below the hub; the left camera looks straight up, the right one is
    turned 6 deg towards it, so their optical axes cross 950 / tan 6 deg = 9039 mm away,
    twice the rotor's distance; field 5160 mm (the hub is off the left camera's axis).
    cw rotor, 24 azimuths, 4 blades, 12 markers of 40 mm at 130 mm, shaft tilted 4 deg.
    Markers 12.4 px across at the hub's distance (10.0 px at worst), so the small size
    keeps the full 1600 x 1400 (any smaller would take them under 9 px).
    """
    rig = RigConfig(
        field_mm=5160.0,
        image_size=(1600, 1400),
        distance_mm=4500.0,
        baseline_mm=950.0,
        toe_in_deg=6.0,
        toed_in="right",
        left_dist=STRONG_LEFT,
        right_dist=STRONG_RIGHT,
    )
    rotor = RotorConfig(rotation="cw", azimuths_per_rev=24, shaft_tilt_deg=4.0)
    return rig, with_markers(rotor, 12, pitch_mm=130.0, diameter_mm=40.0), 1.0


def _parallel() -> tuple[RigConfig, RotorConfig, float]:
    """Parallel optical axes (no toe-in) on a wide 1920 x 1080 sensor, 12-bit data in 16-bit PNGs.

    1920 x 1080 (2.07 MP), values 0..4095, mild distortion; the cameras 1000 mm apart
    side by side along the sensor's long side, 5000 mm below the hub, both looking
    straight up; field 7840 x 4410 mm (the disk must fit the short side). ccw rotor,
    20 azimuths, 3 blades, 8 markers of 56 mm at 200 mm: 13.7 px at the hub's distance
    (12.6 at worst); small 1440 x 810 (0.75): 10.3 px (9.5).
    """
    rig = RigConfig(
        field_mm=7840.0,
        image_size=(1920, 1080),
        baseline_mm=1000.0,
        toe_in_deg=0.0,
        bit_depth=16,
        white_level=4095,
    )
    rotor = RotorConfig(blade_count=3, azimuths_per_rev=20)
    return rig, with_markers(rotor, 8, pitch_mm=200.0, diameter_mm=56.0), 0.75


def _vertical() -> tuple[RigConfig, RotorConfig, float]:
    """A vertical baseline: the right camera below the left one in image terms (T along y).

    2448 x 2048 (5.0 MP), 8-bit, mild distortion; the cameras 1400 mm apart along their
    y axis, 5000 mm below the hub, toed in about their x axes so the optical axes cross at
    the hub (the right camera's 0.25 deg mounting pitch is here a toe error: they cross at
    5080 mm); field 5460 mm. cw rotor, 36 azimuths, 5 blades, 20 markers of 50 mm at
    80 mm: 22.4 px at the hub's distance (19.1 at worst); small 1224 x 1024 (0.5): 11.2 px
    (9.5).
    """
    rig = RigConfig(field_mm=5460.0, image_size=(2448, 2048), baseline_mm=1400.0, baseline_angle_deg=90.0)
    rotor = RotorConfig(rotation="cw", blade_count=5, azimuths_per_rev=36)
    return rig, with_markers(rotor, 20, pitch_mm=80.0, diameter_mm=50.0), 0.5


def _above() -> tuple[RigConfig, RotorConfig, float]:
    """The rig above the rotor looking down on its thrust side; full-range 16-bit images.

    2048 x 1536 (3.1 MP), values 0..65535, strong distortion; the cameras 1200 mm apart
    side by side, 4500 mm above the hub, toed in to it; field 5770 mm. Hub +Z (up, the
    thrust side) points towards the cameras, so flap is positive towards them; the markers
    are on the blades' upper surface; the background is the floor (75 DN on the 8-bit
    scale). ccw rotor, 24 azimuths, 3 blades, 14 markers of 56 mm at 110 mm: 19.9 px at
    the hub's distance (16.5 at worst); small 1280 x 960 (0.625): 12.4 px (10.3).
    """
    rig = RigConfig(
        field_mm=5770.0,
        image_size=(2048, 1536),
        distance_mm=4500.0,
        baseline_mm=1200.0,
        viewpoint="above",
        left_dist=STRONG_LEFT,
        right_dist=STRONG_RIGHT,
        bit_depth=16,
        white_level=65535,
        sky_dn=75.0,
        sky_gradient_dn=(-6.0, 4.0),
    )
    rotor = RotorConfig(blade_count=3, azimuths_per_rev=24)
    return rig, with_markers(rotor, 14, pitch_mm=110.0, diameter_mm=56.0), 0.625


def _oblique() -> tuple[RigConfig, RotorConfig, float]:
    """An oblique rig to one side: the view 40 deg from the shaft, depth varying 2.7 m over the disk.

    2560 x 1920 (4.9 MP), 8-bit, mild distortion; the cameras 1600 mm apart side by side,
    6000 mm from the hub and toed in to it; the shaft is tilted 40 deg from their viewing
    direction towards the image's y axis, so the disk's near edge is 4.7 m away and its
    far edge 7.4 m; field 5760 mm; calibration poses at 0.8-1.2 of the distance. cw rotor,
    18 azimuths, 4 blades, 16 markers of 50 mm at 96 mm: 22.2 px at the hub's distance,
    13.4 px (equal-area) at worst, far and foreshortened; small 1920 x 1440 (0.75):
    16.7 px (10.0).
    """
    rig = RigConfig(
        field_mm=5760.0,
        image_size=(2560, 1920),
        distance_mm=6000.0,
        baseline_mm=1600.0,
        calibration_depth=(0.8, 1.2),
    )
    rotor = RotorConfig(rotation="cw", shaft_tilt_deg=40.0, shaft_tilt_heading_deg=90.0)
    return rig, with_markers(rotor, 16, pitch_mm=96.0, diameter_mm=50.0), 0.75


def _swapped() -> tuple[RigConfig, RotorConfig, float]:
    """Left and right swapped: the right camera sits towards the left one's -x (T[0] > 0).

    2048 x 1536 (3.1 MP), 8-bit, strong distortion; the cameras 1400 mm apart, 5000 mm
    below the hub, toed in to it, but the camera called right is on the left camera's
    left; field 5650 mm. ccw rotor, 20 azimuths, 5 blades, 10 markers of 56 mm at 160 mm:
    20.3 px at the hub's distance (16.5 at worst); small 1280 x 960 (0.625): 12.7 px
    (10.3).
    """
    rig = RigConfig(
        field_mm=5650.0,
        image_size=(2048, 1536),
        baseline_mm=1400.0,
        baseline_angle_deg=180.0,
        left_dist=STRONG_LEFT,
        right_dist=STRONG_RIGHT,
    )
    rotor = RotorConfig(blade_count=5, azimuths_per_rev=20)
    return rig, with_markers(rotor, 10, pitch_mm=160.0, diameter_mm=56.0), 0.625


def _near_cross() -> tuple[RigConfig, RotorConfig, float]:
    """Strongly toed in: the optical axes cross at 3 m, well in front of the rotor at 5 m.

    2448 x 2048 (5.0 MP), 12-bit data in 16-bit PNGs (0..4095), mild distortion; the
    cameras 1800 mm apart side by side, each turned 16.7 deg inwards, so beyond the
    crossing each camera looks across to the other side: the rotor lies right of the left
    camera's axis and left of the right camera's; field 6020 mm. ccw rotor, 18 azimuths,
    4 blades, 17 markers of 56 mm at 90 mm (the paper's radii): 22.8 px at the hub's
    distance (18.4 at worst); small 1530 x 1280 (0.625): 14.2 px (11.5).
    """
    toe = math.degrees(math.atan2(900.0, 3000.0))
    rig = RigConfig(
        field_mm=6020.0,
        image_size=(2448, 2048),
        baseline_mm=1800.0,
        toe_in_deg=toe,
        bit_depth=16,
        white_level=4095,
    )
    return rig, with_markers(RotorConfig(), 17, pitch_mm=90.0, diameter_mm=56.0), 0.625


def _above_oblique() -> tuple[RigConfig, RotorConfig, float]:
    """Everything at once: above the rotor, oblique, the right camera above the left one.

    2560 x 1920 (4.9 MP), 8-bit, strong distortion; the cameras 1400 mm apart along
    their y axis with the right camera above the left one in image terms (T[1] > 0),
    5500 mm above the hub, toed in to it; the shaft 35 deg from their viewing direction
    towards the image's x axis (the disk 4.3 to 6.8 m away); field 6080 mm; calibration
    poses at 0.8-1.2 of the distance; markers on the upper surface. cw rotor, 36 azimuths,
    3 blades, 12 markers of 50 mm at 130 mm: 21.1 px at the hub's distance (13.8 at
    worst); small 1920 x 1440 (0.75): 15.8 px (10.4).
    """
    rig = RigConfig(
        field_mm=6080.0,
        image_size=(2560, 1920),
        distance_mm=5500.0,
        baseline_mm=1400.0,
        baseline_angle_deg=-90.0,
        viewpoint="above",
        left_dist=STRONG_LEFT,
        right_dist=STRONG_RIGHT,
        sky_dn=80.0,
        sky_gradient_dn=(5.0, -8.0),
        calibration_depth=(0.8, 1.2),
    )
    rotor = RotorConfig(
        rotation="cw", blade_count=3, azimuths_per_rev=36, shaft_tilt_deg=35.0, shaft_tilt_heading_deg=0.0
    )
    return rig, with_markers(rotor, 12, pitch_mm=130.0, diameter_mm=50.0), 0.75


def _paper_rig() -> ZooRig:
    """The paper's rig, the default: both cameras under the rotor, toed in to the hub.

    2048 x 2048 (4.2 MP), 8-bit, mild distortion; the cameras 1400 mm apart side by side
    (2000 mm in the small size, for depth resolution), 5000 mm below the hub, each turned
    7.97 deg inwards (11.3 in the small size) so the optical axes cross at the hub;
    field 4600 mm. ccw rotor, 18 azimuths, 4 blades, 17 markers of 44 mm at 90 mm:
    19.6 px at the hub's distance (16.8 at worst); small 1024 x 1024: 9.8 px (8.1 at
    worst: the disk's far side seen 5.6 m away by a camera toed in 11 deg). Its sizes are
    exactly the ``paper`` and ``small`` presets.
    """
    full = named_preset("paper")
    small = named_preset("small")
    return ZooRig("paper", inspect.getdoc(_paper_rig) or "", full.rig, full.rotor, 0.5, small.rig)


RIGS: Mapping[str, ZooRig] = MappingProxyType(
    {
        z.name: z
        for z in (
            _paper_rig(),
            *(
                _zoo(b)
                for b in (
                    _far_cross,
                    _parallel,
                    _vertical,
                    _above,
                    _oblique,
                    _swapped,
                    _near_cross,
                    _above_oblique,
                )
            ),
        )
    }
)


def rig_names() -> tuple[str, ...]:
    """The zoo's rig names, ``paper`` (the default) first."""
    return tuple(RIGS)


def zoo_rig(
    name: str,
    preset: str = "small",
    *,
    seed: int = 0,
    revolutions: int | None = None,
    marked_blades: int = 1,
) -> SyntheticRig:
    """The SyntheticRig of zoo rig ``name`` at ``preset`` "paper" (full size, Table 1's states)
    or "small" (reduced size, five states); ``revolutions`` None keeps the preset's (100,
    2). ``zoo_rig("paper", p)`` is ``SyntheticRig.from_preset(p)``: today's presets. The
    campaign is named ``synth-<rig>-<preset>`` (``synth-paper``, ``synth-small`` for the
    paper rig). ``marked_blades`` > 1 marks that many blades (:class:`BladesConfig`: each
    blade with its own offsets, blade 0 with a guide marker); 0 marks every blade."""
    try:
        z = RIGS[name]
    except KeyError:
        raise ValueError(f"unknown rig {name!r}; choose one of {', '.join(RIGS)}") from None
    marked = z.rotor.blade_count if marked_blades == 0 else int(marked_blades)
    blades = BladesConfig(marked=marked)
    if name == "paper" and revolutions is None:
        if marked == 1:
            return SyntheticRig.from_preset(preset, seed=seed)
        return SyntheticRig.from_preset(preset, seed=seed, blades=blades)
    p = z.preset(preset, revolutions=revolutions)
    return SyntheticRig(
        p.rig, p.rotor, p.flap, p.states, seed=seed, name=f"synth-{p.name}", options=p.options, blades=blades
    )
