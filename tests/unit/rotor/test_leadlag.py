"""Lead-lag per azimuth against a known lead-lag law, both rotation senses."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from support.rotor_rig import Rig

from flapscope.rotor.errors import FitError
from flapscope.rotor.hub import build_hub_frame
from flapscope.rotor.leadlag import blade_line_angle_deg, lead_lag


def true_lag(psi_deg: np.ndarray) -> np.ndarray:
    """Lead positive in the direction of rotation (deg): 0.5 deg mean, 0.3 deg at 1/rev."""
    return 0.5 + 0.3 * np.sin(np.radians(psi_deg))


@pytest.mark.parametrize("rotation", ["ccw", "cw"])
def test_lead_lag_recovers_the_law(rig_factory: Callable[..., Rig], rotation: str) -> None:
    rig = rig_factory(rotation=rotation, azimuth0_deg=10.0)
    ref, _ = rig.session(revolutions=5, seed=31)
    meas, _ = rig.session(revolutions=10, seed=32, lag_deg=true_lag)
    hub = build_hub_frame(
        ref,
        tip_radius_mm=2100.0,
        hinge_offset_mm=150.0,
        azimuths_per_rev=18,
        azimuth0_deg=10.0,
        rotation=rotation,
    )  # type: ignore[arg-type]
    kw = {"azimuths_per_rev": 18, "azimuth0_deg": 10.0, "rotation": rotation}
    ll = lead_lag(hub.points_to_hub(meas), **kw)  # type: ignore[arg-type]
    # Per frame the blade angle is known to 0.3 mm / sqrt(sum r^2) = 0.003 deg; the hub
    # frame's X to about 0.002 deg: 0.01 deg is a safe bound for the per-azimuth mean.
    assert np.allclose(ll.lag_deg, true_lag(ll.azimuth_deg), atol=0.01)
    assert ll.azimuth_index.tolist() == list(range(18)) and np.all(ll.n_used + ll.n_rejected == 10)
    assert 0.006 < float(np.sqrt(np.mean(ll.lag_std_deg**2))) < 0.013
    # Against the reference session (no lead-lag) the change is the same law, with the
    # reference's own 1.16 * 0.0095 / sqrt(5) = 0.005 deg added: combined sigma 0.006 deg,
    # so 0.025 deg (4 sigma) over the 18 azimuths.
    ref_ll = lead_lag(hub.points_to_hub(ref), **kw)  # type: ignore[arg-type]
    rel = lead_lag(hub.points_to_hub(meas), reference=ref_ll, **kw)  # type: ignore[arg-type]
    assert rel.relative_to_reference and np.allclose(rel.lag_deg, true_lag(rel.azimuth_deg), atol=0.025)
    assert np.allclose(ref_ll.lag_deg, 0.0, atol=0.02)  # 4 sigma of 0.005 deg


def test_blade_line_angle_and_failures() -> None:
    r = np.linspace(600, 2040, 17)
    t = np.radians(123.0)
    # A blade line offset 40 mm sideways from the axis still has the line's angle.
    xy = np.column_stack([r * np.cos(t) - 40 * np.sin(t), r * np.sin(t) + 40 * np.cos(t)])
    assert blade_line_angle_deg(xy) == pytest.approx(123.0, abs=1e-9)
    with pytest.raises(FitError):
        blade_line_angle_deg(np.array([[600.0, 0.0]]))
    from flapscope.rotor.points import PointTable

    one = PointTable([0], [0], [1], [[600.0, 0.0, 0.0]])
    with pytest.raises(FitError, match="too_few_points"):
        lead_lag(one, azimuths_per_rev=18)
