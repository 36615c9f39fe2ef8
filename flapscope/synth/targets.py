"""Calibration targets: OpenCV's chessboard and circle grids, their points and poses.

Object points follow OpenCV's order and layout (what ``findChessboardCorners`` and
``findCirclesGrid`` return, row by row): chessboard inner corner (i, j) at
(i p, j p, 0); symmetric circle (i, j) at (i p, j p, 0); asymmetric circle (j, i) at
((2 j + i mod 2) p, i p, 0) for row i, column j (the layout of OpenCV's
``calibration.cpp`` sample, ``pitch_mm`` being its square size). Chessboards are black
and white squares with a white border one square wide; circle grids are black disks
(half the nearest-neighbour spacing across) on a white board.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flapscope.formats import Target

F64 = NDArray[np.float64]

WHITE_DN = 205.0
BLACK_DN = 24.0


def object_points(target: Target) -> F64:
    """The target's feature points (N, 3) mm in its own frame, OpenCV's order."""
    p = target.pitch_mm
    pts: list[tuple[float, float, float]] = []
    for i in range(target.rows):
        for j in range(target.columns):
            if target.type == "acircles":
                pts.append(((2 * j + i % 2) * p, i * p, 0.0))
            else:
                pts.append((j * p, i * p, 0.0))
    return np.array(pts, dtype=np.float64)


def circle_radius_mm(target: Target) -> float:
    """Radius of a circle grid's disks: a quarter of the nearest-neighbour spacing."""
    if target.type == "acircles":
        return 0.25 * math.sqrt(2.0) * target.pitch_mm
    return 0.25 * target.pitch_mm


def board_extent(target: Target) -> tuple[float, float, float, float]:
    """The board's outline (u_min, v_min, u_max, v_max) mm in the target frame."""
    pts = object_points(target)
    p = target.pitch_mm
    margin = 2.0 * p if target.type == "chessboard" else p
    return (
        float(pts[:, 0].min()) - margin,
        float(pts[:, 1].min()) - margin,
        float(pts[:, 0].max()) + margin,
        float(pts[:, 1].max()) + margin,
    )


@dataclass(frozen=True)
class TargetPattern:
    """A target as a planar pattern for :func:`flapscope.synth.raster.render_plane`; the
    plane's centre is the target frame's origin and its axes the target's x and y."""

    target: Target

    def value(self, u: F64, v: F64) -> F64:
        t = self.target
        u0, v0, u1, v1 = board_extent(t)
        on_board = (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
        p = t.pitch_mm
        if t.type == "chessboard":
            in_squares = (u >= -p) & (u <= t.columns * p) & (v >= -p) & (v <= t.rows * p)
            dark = (np.floor(u / p) + np.floor(v / p)) % 2 == 0
            val = np.where(in_squares & dark, BLACK_DN, WHITE_DN)
        else:
            d = self._centre_distance(u, v)
            val = np.where(d <= circle_radius_mm(t), BLACK_DN, WHITE_DN)
        return np.where(on_board, val, np.nan)

    def edge_mm(self, u: F64, v: F64) -> F64:
        t = self.target
        u0, v0, u1, v1 = board_extent(t)
        d_board = np.minimum(
            np.minimum(np.abs(u - u0), np.abs(u - u1)), np.minimum(np.abs(v - v0), np.abs(v - v1))
        )
        p = t.pitch_mm
        if t.type == "chessboard":
            # Distance to the union of the grid's line segments inside the squared area.
            du_line = np.abs(u - p * np.clip(np.round(u / p), -1, t.columns))
            dv_line = np.abs(v - p * np.clip(np.round(v / p), -1, t.rows))
            du_out = np.maximum(np.maximum(-p - u, u - t.columns * p), 0.0)
            dv_out = np.maximum(np.maximum(-p - v, v - t.rows * p), 0.0)
            d_pat = np.minimum(np.hypot(du_line, dv_out), np.hypot(dv_line, du_out))
        else:
            d_pat = np.abs(self._centre_distance(u, v) - circle_radius_mm(t))
        return np.minimum(d_board, d_pat)

    def _centre_distance(self, u: F64, v: F64) -> F64:
        """Distance (mm) to the nearest circle centre of the grid."""
        t = self.target
        p = t.pitch_mm
        i = np.clip(np.round(v / p), 0, t.rows - 1)
        best = np.full(np.shape(u), np.inf)
        for di in (-1.0, 0.0, 1.0):
            ii = np.clip(i + di, 0, t.rows - 1)
            if t.type == "acircles":
                shift = (ii % 2) * p
                j = np.clip(np.round((u - shift) / (2 * p)), 0, t.columns - 1)
                cu = (2 * j) * p + shift
            else:
                j = np.clip(np.round(u / p), 0, t.columns - 1)
                cu = j * p
            best = np.minimum(best, np.hypot(u - cu, v - ii * p))
        return best


def target_outline(target: Target, *, samples_per_side: int = 8) -> F64:
    """The board's outline as (4 * samples_per_side, 3) mm points, target frame."""
    u0, v0, u1, v1 = board_extent(target)
    t = np.linspace(0.0, 1.0, samples_per_side, endpoint=False)
    sides = [
        np.column_stack([u0 + (u1 - u0) * t, np.full_like(t, v0)]),
        np.column_stack([np.full_like(t, u1), v0 + (v1 - v0) * t]),
        np.column_stack([u1 - (u1 - u0) * t, np.full_like(t, v1)]),
        np.column_stack([np.full_like(t, u0), v1 - (v1 - v0) * t]),
    ]
    uv = np.vstack(sides)
    return np.column_stack([uv, np.zeros(len(uv))])
