"""The axis combiners on their own: k-means, the K-means axis, the joint fit's rejection rules."""

from __future__ import annotations

import numpy as np
import pytest
from support.rotor_rig import Rig

from flapscope.rotor.axis import combine_axes_kmeans, fit_axis_joint, kmeans, mean_axis
from flapscope.rotor.circle import fit_marker_axis
from flapscope.rotor.errors import FitError


def test_kmeans_separates_clear_clusters_deterministically() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal([0.0, 0.0], 0.1, size=(12, 2))
    b = rng.normal([5.0, 5.0], 0.1, size=(5, 2))
    x = np.vstack([a, b])
    labels, centres, inertia = kmeans(x, 2, seed=3)
    assert len(set(labels[:12])) == 1 and len(set(labels[12:])) == 1 and labels[0] != labels[12]
    assert np.allclose(centres[labels[0]], a.mean(axis=0)) and np.allclose(
        centres[labels[12]], b.mean(axis=0)
    )
    again = kmeans(x, 2, seed=3)
    assert np.array_equal(again[0], labels) and again[2] == inertia
    with pytest.raises(ValueError, match="n_clusters"):
        kmeans(x, 18)


def test_kmeans_axis_drops_a_tilted_marker(rig: Rig) -> None:
    pts, _ = rig.session(revolutions=2, seed=3, sigma_lateral_mm=0.05, sigma_depth_mm=0.1)
    axes = [fit_marker_axis(pts.xyz_mm[pts.marker_id == m], marker_id=m) for m in pts.marker_ids()]
    # Marker 5's axis tilted by 2 deg (a marker whose points were mislabelled, say).
    tilt = np.radians(2.0)
    bad = axes[4]
    d = bad.direction + tilt * np.cross(bad.direction, [1.0, 0.0, 0.0])
    axes[4] = type(bad)(**{**bad.__dict__, "direction": d / np.linalg.norm(d)})
    est = combine_axes_kmeans(axes, n_clusters=2, seed=0)
    assert 5 not in est.marker_ids and len(est.marker_ids) == 16
    err = np.degrees(np.arccos(min(1.0, float(est.direction @ rig.axis_rig))))
    assert err < 0.01
    assert 5 in mean_axis(axes).marker_ids


def test_joint_fit_rejects_markers_and_knows_when_too_many_disagree(rig: Rig) -> None:
    pts, _ = rig.session(revolutions=2, seed=4)
    axes = [fit_marker_axis(pts.xyz_mm[pts.marker_id == m], marker_id=m) for m in pts.marker_ids()]
    init = mean_axis(axes)
    rng = np.random.default_rng(5)
    xyz = pts.xyz_mm.copy()
    noisy = np.isin(pts.marker_id, [2, 11])
    xyz[noisy] += 10.0 * rng.standard_normal((int(noisy.sum()), 3))
    fit = fit_axis_joint(pts.with_xyz(xyz, pts.cov_mm2), init=init)
    assert sorted(m for m, _ in fit.rejected) == [2, 11] and len(fit.marker_ids) == 15
    assert np.degrees(np.arccos(min(1.0, float(fit.axis.direction @ rig.axis_rig)))) < 0.02
    assert all(0.8 < e < 1.4 for e in fit.rms_mm)
    # When half the markers are garbage there is no axis to trust.
    many = np.isin(pts.marker_id, np.arange(1, 10))
    xyz2 = pts.xyz_mm.copy()
    xyz2[many] += 10.0 * rng.standard_normal((int(many.sum()), 3))
    with pytest.raises(FitError) as exc:
        fit_axis_joint(pts.with_xyz(xyz2, pts.cov_mm2), init=init)
    assert exc.value.reason == "too_many_rejected"
