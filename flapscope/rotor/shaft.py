r"""A first shaft axis from the blade lines of a few frames: enough to label markers by radius.

The rotor analysis (:func:`flapscope.rotor.hub.build_hub_frame`) fits the exact axis later;
this one only needs to be good enough to put each marker at its radius
(:func:`flapscope.vision.ids.assign_ids`). Its failures are :class:`FitError`\ s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from flapscope.rotor.errors import FitError

FloatArray = NDArray[np.float64]


def axis_from_blade_lines(frames_points: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray]:
    """A first shaft axis (point (3,), unit direction (3,), sign arbitrary), rig frame, from blade lines.

    Each frame's points (N_i, 3) give a line (principal direction through their mean).
    The shaft is the direction most nearly perpendicular to all of them (the normal of the
    plane, or the axis of the flat cone, that they sweep); its point is the least-squares
    meeting point of the lines seen along that axis, at the lines' mean height. Good enough
    to order markers and assign ids; the rotor analysis fits the exact axis later.
    """
    centres: list[FloatArray] = []
    dirs: list[FloatArray] = []
    for pts in frames_points:
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if p.shape[0] < 2:
            continue
        c = p.mean(axis=0)
        _, sv, vt = np.linalg.svd(p - c, full_matrices=False)
        if sv[0] < 1e-6:
            continue
        centres.append(c)
        dirs.append(vt[0])
    if len(dirs) < 2:
        raise FitError("too_few_points", f"need blade lines from at least 2 frames, got {len(dirs)}")
    d = np.array(dirs)
    c = np.array(centres)
    _, sv, vt = np.linalg.svd(d, full_matrices=False)
    if sv[1] < 0.1 * sv[0]:
        raise FitError(
            "degenerate", "the blade lines are (nearly) parallel: frames at different azimuths are needed"
        )
    a = vt[2] if vt.shape[0] > 2 else np.cross(vt[0], vt[1])
    a = a / np.linalg.norm(a)
    # The sign is arbitrary here (radii do not depend on it; the hub frame decides which
    # way is up from the sense of rotation): made deterministic, positive along rig +z.
    if a[2] < 0:
        a = -a
    e1 = vt[0] - (vt[0] @ a) * a
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    basis = np.stack([e1, e2], axis=1)  # (3, 2)
    # Lines projected on the plane perpendicular to a: minimise sum |(I - u u')(x - c_i)|^2.
    lhs = np.zeros((2, 2))
    rhs = np.zeros(2)
    for ci, di in zip(c, d, strict=True):
        u = basis.T @ di
        nu = np.linalg.norm(u)
        if nu < 1e-9:
            continue
        u /= nu
        proj = np.eye(2) - np.outer(u, u)
        lhs += proj
        rhs += proj @ (basis.T @ ci)
    if np.linalg.cond(lhs) > 1e8:
        raise FitError("degenerate", "the blade lines do not meet: their azimuths are too close together")
    xy = np.linalg.solve(lhs, rhs)
    height = float(np.mean(c @ a))
    point = basis @ xy + height * a
    return np.asarray(point, dtype=np.float64), np.asarray(a, dtype=np.float64)
