"""campaign.json's additions for several marked blades: markers[].guide and track (docs/formats.md)."""

from __future__ import annotations

import copy
from typing import Any

import pytest
from support.formats import CAMPAIGN

from flapscope.formats import FormatError, TrackSettings, parse_campaign


def _two_blades() -> dict[str, Any]:
    c = copy.deepcopy(CAMPAIGN)
    c["markers"] = [
        {"id": 1, "blade": 0, "radius_mm": 580.0, "diameter_mm": 44.0},
        {"id": 2, "blade": 0, "radius_mm": 670.0, "diameter_mm": 44.0},
        {"id": 3, "blade": 1, "radius_mm": 580.0, "diameter_mm": 44.0},
        {"id": 4, "blade": 1, "radius_mm": 670.0, "diameter_mm": 44.0},
        {"id": 5, "blade": 0, "radius_mm": 490.0, "diameter_mm": 44.0, "guide": True},
    ]
    return c


def _issues(obj: dict[str, Any]) -> list[str]:
    with pytest.raises(FormatError) as exc:
        parse_campaign(obj, "campaign.json")
    return [str(i) for i in exc.value.issues]


def test_a_guide_marker_and_track_settings_read_and_write_back() -> None:
    c = _two_blades()
    c["track"] = {"station_r_over_R": 0.9, "reference_blade": 1, "tolerance_mm": 6.35}
    camp = parse_campaign(c, "campaign.json")
    assert [m.guide for m in camp.markers] == [False, False, False, False, True]
    assert camp.marked_blades == (0, 1) and camp.blade_of(3) == 1
    assert camp.track == TrackSettings(0.9, 1, 6.35)
    assert parse_campaign(camp.to_dict(), "campaign.json") == camp
    # Without them the campaign reads as before and writes no new key.
    plain = parse_campaign(copy.deepcopy(CAMPAIGN), "campaign.json")
    assert "track" not in plain.to_dict() and all("guide" not in m for m in plain.to_dict()["markers"])
    assert plain.track_settings == TrackSettings(0.95, None, None)


def test_a_guide_that_could_be_another_blades_marker_is_refused() -> None:
    c = _two_blades()
    c["markers"][4]["radius_mm"] = 590.0  # 10 mm from blade 1's marker 3
    assert _issues(c) == [
        "campaign.json: markers[4].radius_mm: the guide marker's radius 590 is within 20 mm of marker 3 of "
        "blade 1 (580): it could not tell its blade from that one"
    ]
    c = _two_blades()
    c["markers"].append({"id": 6, "blade": 0, "radius_mm": 400.0, "diameter_mm": 44.0, "guide": True})
    assert _issues(c) == ["campaign.json: markers[5].guide: blade 0 already has a guide marker (id 5)"]
    c = _two_blades()
    c["markers"][4]["guide"] = "yes"
    assert _issues(c) == ["campaign.json: markers[4].guide: must be true or false, not a string"]


def test_bad_track_settings_are_named() -> None:
    c = _two_blades()
    c["track"] = {"station_r_over_R": 0.05, "reference_blade": 7, "tolerance_mm": -1}
    assert sorted(_issues(c)) == sorted(
        [
            "campaign.json: track.reference_blade: 7 is not a blade of a 4-blade rotor",
            "campaign.json: track.tolerance_mm: -1 must be greater than 0",
            "campaign.json: track.station_r_over_R: 0.05 R is inside the flap hinge",
        ]
    )
