"""campaign.json's optional ``markers[].chord_mm`` (docs/formats.md): read, defaulted, checked."""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest
from support.formats import CAMPAIGN

from flapscope.formats import FormatError, parse_campaign


def _issues(exc: pytest.ExceptionInfo[FormatError]) -> list[str]:
    return [str(i) for i in exc.value.issues]


def chordwise() -> dict[str, Any]:
    """Two stations of a fore and an aft marker, and one marker alone on the pitch axis."""
    c = copy.deepcopy(CAMPAIGN)
    c["markers"] = [
        {"id": 1, "blade": 0, "radius_mm": 580.0, "diameter_mm": 44.0},
        {"id": 2, "blade": 0, "radius_mm": 580.0, "diameter_mm": 44.0, "chord_mm": -65.0},
        {"id": 3, "blade": 0, "radius_mm": 670.0, "diameter_mm": 44.0},
        {"id": 4, "blade": 0, "radius_mm": 1200.0, "diameter_mm": 44.0, "chord_mm": 5.0},
        {"id": 5, "blade": 0, "radius_mm": 1210.0, "diameter_mm": 44.0, "chord_mm": -60.5},
    ]
    return c


def test_a_layout_without_chord_reads_exactly_as_before() -> None:
    c = parse_campaign(CAMPAIGN, "campaign.json")
    assert [m.chord_mm for m in c.markers] == [0.0, 0.0]
    # Written back without the key: the file is the same bytes.
    assert json.dumps(c.to_dict()) == json.dumps(CAMPAIGN)


def test_chord_is_read_and_written_back() -> None:
    spec = chordwise()
    c = parse_campaign(spec, "campaign.json")
    assert [m.chord_mm for m in c.markers] == [0.0, -65.0, 0.0, 5.0, -60.5]
    assert c.to_dict() == spec
    assert parse_campaign(c.to_dict(), "x") == c


def test_a_chord_that_is_not_a_number_is_named() -> None:
    bad = chordwise()
    bad["markers"][1]["chord_mm"] = "aft"
    bad["markers"][3]["chord_mm"] = [5.0]
    with pytest.raises(FormatError) as exc:
        parse_campaign(bad, "campaign.json")
    assert _issues(exc) == [
        "campaign.json: markers[1].chord_mm: must be a number, not a string",
        "campaign.json: markers[3].chord_mm: must be a number, not an array",
    ]


def test_a_null_chord_is_no_chord() -> None:
    spec = chordwise()
    spec["markers"][3]["chord_mm"] = None
    assert parse_campaign(spec, "campaign.json").markers[3].chord_mm == 0.0


def test_overlapping_markers_of_a_chordwise_layout_are_refused() -> None:
    bad = chordwise()
    bad["markers"][1]["chord_mm"] = -30.0  # 30 mm from marker 1's centre: the 44 mm disks overlap
    with pytest.raises(FormatError) as exc:
        parse_campaign(bad, "campaign.json")
    assert _issues(exc) == [
        "campaign.json: markers[1]: marker 2 overlaps marker 1 (markers[0]): their centres are 30.0 mm "
        "apart (radius_mm, chord_mm), less than their diameter"
    ]


def test_a_chord_beyond_the_radius_is_refused() -> None:
    bad = chordwise()
    bad["markers"][0]["chord_mm"] = 600.0
    with pytest.raises(FormatError) as exc:
        parse_campaign(bad, "campaign.json")
    assert _issues(exc) == [
        "campaign.json: markers[0].chord_mm: 600 is not less than the marker's radius 580"
    ]


def test_markers_of_different_blades_may_share_a_place() -> None:
    spec = chordwise()
    spec["markers"].append({"id": 6, "blade": 1, "radius_mm": 580.0, "diameter_mm": 44.0, "chord_mm": -65.0})
    c = parse_campaign(spec, "campaign.json")
    assert len(c.markers) == 6
