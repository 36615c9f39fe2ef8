"""The hub frame, flap and lead-lag from 3D marker points.

Points come in as a :class:`PointTable` (rig frame for the reference session's hub-frame
fit; hub frame for flap and lead-lag, via :meth:`HubFrame.points_to_hub`). Every fit that
cannot be trusted raises :class:`FitError` with a ``reason``.
"""

from flapscope.rotor.axis import AxisEstimate, JointAxisFit, combine_axes_kmeans, fit_axis_joint, kmeans
from flapscope.rotor.circle import MarkerAxis, fit_circle, fit_marker_axis, fit_plane
from flapscope.rotor.errors import FitError
from flapscope.rotor.flap import (
    FLAP_CSV_COLUMNS,
    FlapResult,
    FlapSamples,
    FlapTable,
    FlapTableFull,
    ReferenceHeights,
    compute_flap,
    flap_from_rig,
    reference_heights,
)
from flapscope.rotor.hub import HubFrame, build_hub_frame, frame_from_axis, origin_height
from flapscope.rotor.leadlag import LeadLagTable, blade_line_angle_deg, lead_lag
from flapscope.rotor.measured import MeasuredPoints
from flapscope.rotor.paper import paper_rotation, paper_to_hub
from flapscope.rotor.points import PointTable
from flapscope.rotor.stats import ClippedMean, sigma_clip

__all__ = [
    "FLAP_CSV_COLUMNS",
    "AxisEstimate",
    "ClippedMean",
    "FitError",
    "FlapResult",
    "FlapSamples",
    "FlapTable",
    "FlapTableFull",
    "HubFrame",
    "JointAxisFit",
    "LeadLagTable",
    "MarkerAxis",
    "MeasuredPoints",
    "PointTable",
    "ReferenceHeights",
    "blade_line_angle_deg",
    "build_hub_frame",
    "combine_axes_kmeans",
    "compute_flap",
    "fit_axis_joint",
    "fit_circle",
    "fit_marker_axis",
    "fit_plane",
    "flap_from_rig",
    "frame_from_axis",
    "kmeans",
    "lead_lag",
    "origin_height",
    "paper_rotation",
    "paper_to_hub",
    "reference_heights",
    "sigma_clip",
]
