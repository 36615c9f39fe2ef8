"""The interchange formats: round trips and one test per class of error, asserting the message."""

from __future__ import annotations

import copy
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from support.formats import (
    CALIBRATION,
    CALIBRATION_IMAGES,
    CAMPAIGN,
    labelled,
    png_bytes,
    session_dict,
    write_campaign_folder,
)

from flapscope.formats import (
    Calibration,
    CalibrationImages,
    FormatError,
    ZipBundle,
    open_session_archive,
    parse_calibration,
    parse_calibration_images,
    parse_campaign,
    parse_session,
    read_campaign,
    read_session,
)

# ---- round trips -------------------------------------------------------------------------


def test_campaign_round_trip_is_identity() -> None:
    c = parse_campaign(CAMPAIGN, "campaign.json")
    assert c.rotor.tip_radius_mm == 2100.0 and c.markers[1].radius_mm == 670.0
    assert c.to_dict() == CAMPAIGN
    assert parse_campaign(c.to_dict(), "x") == c


def test_calibration_round_trip_is_identity() -> None:
    cal = parse_calibration(CALIBRATION, "calibration.json")
    assert isinstance(cal, Calibration)
    assert cal.to_dict() == CALIBRATION
    assert cal.baseline_mm == pytest.approx(1200.0)
    np.testing.assert_array_equal(cal.left.K_array[0], [2200.0, 0.0, 31.5])


def test_calibration_images_round_trip_is_identity() -> None:
    ci = parse_calibration_images(CALIBRATION_IMAGES, "calibration-images.json")
    assert isinstance(ci, CalibrationImages)
    assert ci.to_dict() == CALIBRATION_IMAGES


def test_session_round_trip_is_identity() -> None:
    sj = session_dict()
    s = parse_session(sj, "session.json")
    assert len(s.frames) == 6 and s.revolutions == 2
    assert s.to_dict() == sj


def test_campaign_azimuth_deg_follows_the_spec() -> None:
    c = parse_campaign({**CAMPAIGN, "azimuth0_deg": 10.0}, "campaign.json")
    assert c.azimuth_deg(0) == 10.0
    assert c.azimuth_deg(3) == pytest.approx(70.0)


def test_campaign_folder_and_zip_read_the_same(tmp_path: Path) -> None:
    root = write_campaign_folder(
        tmp_path / "c", sessions={"ref": labelled("ref", "reference"), "m1": labelled("m1")}
    )
    from_folder = read_campaign(root)
    archive = tmp_path / "c.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                zf.write(p, "c/" + p.relative_to(root).as_posix())
    from_zip = read_campaign(archive)
    assert [e.session for e in from_zip.sessions] == [e.session for e in from_folder.sessions]
    assert from_zip.campaign == from_folder.campaign
    assert from_folder.reference is not None and from_folder.reference.session.label == "ref"


def test_session_archive_with_session_at_root(tmp_path: Path) -> None:
    sj = session_dict(1, 1)
    buf = tmp_path / "s.zip"
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("session.json", json.dumps(sj))
        zf.writestr("left/r0000_a00.png", png_bytes())
        zf.writestr("right/r0000_a00.png", png_bytes())
    s = read_session(open_session_archive(buf.read_bytes()))
    assert s.frames[0].left == "left/r0000_a00.png"


# ---- one test per class of error ---------------------------------------------------------


def _issues(exc: pytest.ExceptionInfo[FormatError]) -> list[str]:
    return [str(i) for i in exc.value.issues]


def test_missing_required_field_is_named() -> None:
    bad = copy.deepcopy(CAMPAIGN)
    del bad["rotor"]["hinge_offset_mm"]
    with pytest.raises(FormatError) as exc:
        parse_campaign(bad, "campaign.json")
    assert _issues(exc) == ["campaign.json: rotor.hinge_offset_mm: is required but missing"]


def test_wrong_type_is_named() -> None:
    bad = session_dict()
    bad["frames"][4]["revolution"] = "one"
    with pytest.raises(FormatError) as exc:
        parse_session(bad, "sessions/c6/session.json")
    assert _issues(exc) == [
        "sessions/c6/session.json: frames[4].revolution: must be an integer, not a string"
    ]


def test_boolean_is_not_a_number() -> None:
    bad = copy.deepcopy(CALIBRATION)
    bad["T"] = [True, 0.0, 0.0]
    with pytest.raises(FormatError) as exc:
        parse_calibration(bad, "calibration.json")
    assert "calibration.json: T[0]: must be a number, not a boolean" in _issues(exc)


def test_wrong_format_version_is_refused() -> None:
    with pytest.raises(FormatError) as exc:
        parse_session({**session_dict(), "format": "flapscope.session/2"}, "session.json")
    assert _issues(exc) == [
        "session.json: format: version 'flapscope.session/2' is not supported; expected 'flapscope.session/1'"
    ]


def test_wrong_format_kind_is_refused() -> None:
    with pytest.raises(FormatError) as exc:
        parse_campaign({**CAMPAIGN, "format": "flapscope.session/1"}, "campaign.json")
    assert _issues(exc) == ["campaign.json: format: 'flapscope.session/1' is not 'flapscope.campaign/1'"]


@pytest.mark.parametrize(
    ("path", "reason"),
    [
        ("../left/r0.png", "'../left/r0.png' leaves its folder ('..')"),
        ("left/../../x.png", "'left/../../x.png' leaves its folder ('..')"),
        ("/etc/passwd", "'/etc/passwd' is an absolute path; paths are relative to the file's folder"),
        ("C:/x.png", "'C:/x.png' is an absolute path; paths are relative to the file's folder"),
        ("left\\r0.png", "'left\\\\r0.png' uses '\\'; paths use '/'"),
    ],
)
def test_path_that_leaves_its_folder_is_refused(path: str, reason: str) -> None:
    bad = session_dict()
    bad["frames"][2]["left"] = path
    with pytest.raises(FormatError) as exc:
        parse_session(bad, "sessions/c6/session.json")
    assert _issues(exc) == [f"sessions/c6/session.json: frames[2].left: {reason}"]


def test_image_named_but_absent_is_named(tmp_path: Path) -> None:
    sj = session_dict()
    sj["label"] = "c6"
    root = write_campaign_folder(tmp_path / "c", sessions={"c6": sj})
    (root / "sessions/c6/left/r0001_a02.png").unlink()
    with pytest.raises(FormatError) as exc:
        read_campaign(root)
    assert _issues(exc) == [
        "sessions/c6/session.json: frames[5].left: 'left/r0001_a02.png' is not in the bundle"
    ]


def test_duplicate_revolution_and_azimuth_is_refused() -> None:
    bad = session_dict()
    bad["frames"][3]["revolution"] = 0
    bad["frames"][3]["azimuth_index"] = 1
    with pytest.raises(FormatError) as exc:
        parse_session(bad, "session.json")
    assert _issues(exc) == ["session.json: frames[3]: revolution 0, azimuth_index 1 is already frames[1]"]


def test_every_problem_of_a_file_is_listed_at_once() -> None:
    bad = copy.deepcopy(CAMPAIGN)
    bad["rotor"]["rotation"] = "sideways"
    bad["markers"][1]["id"] = 1
    bad["azimuths_per_rev"] = 0
    with pytest.raises(FormatError) as exc:
        parse_campaign(bad, "campaign.json")
    assert _issues(exc) == [
        "campaign.json: rotor.rotation: 'sideways' is not one of 'ccw', 'cw'",
        "campaign.json: markers[1].id: 1 is already the id of markers[0]",
        "campaign.json: azimuths_per_rev: 0 is less than 1",
    ]


def test_image_that_is_not_an_image_is_named(tmp_path: Path) -> None:
    sj = labelled("c6")
    root = write_campaign_folder(tmp_path / "c", sessions={"c6": sj})
    (root / "sessions/c6/right/r0000_a01.png").write_bytes(b"not an image at all")
    with pytest.raises(FormatError) as exc:
        read_campaign(root)
    assert _issues(exc) == [
        "sessions/c6/session.json: frames[1].right: 'right/r0000_a01.png' is not a PNG or TIFF image"
    ]


def test_not_json_is_named(tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c")
    (root / "calibration.json").write_text("{ nope")
    with pytest.raises(FormatError) as exc:
        read_campaign(root)
    assert len(exc.value.issues) == 1
    assert str(exc.value.issues[0]).startswith("calibration.json: is not valid JSON: ")


def test_session_folder_must_match_label_and_campaign(tmp_path: Path) -> None:
    sj = labelled("other")
    sj["campaign"] = "someone-else"
    root = write_campaign_folder(tmp_path / "c", sessions={"c6": sj})
    with pytest.raises(FormatError) as exc:
        read_campaign(root)
    assert _issues(exc) == [
        "sessions/c6/session.json: label: 'other' differs from its folder name 'c6'",
        "sessions/c6/session.json: campaign: 'someone-else' is not this campaign ('tunnel-2026-hover')",
    ]


def test_two_reference_sessions_are_refused(tmp_path: Path) -> None:
    root = write_campaign_folder(
        tmp_path / "c", sessions={"a": labelled("a", "reference"), "b": labelled("b", "reference")}
    )
    with pytest.raises(FormatError) as exc:
        read_campaign(root)
    assert _issues(exc) == ["sessions: 2 reference sessions (sessions/a, sessions/b); a campaign has one"]


def test_calibration_must_be_a_rotation() -> None:
    bad = copy.deepcopy(CALIBRATION)
    bad["R"] = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    with pytest.raises(FormatError) as exc:
        parse_calibration(bad, "calibration.json")
    assert _issues(exc) == ["calibration.json: R: must be a rotation matrix (orthonormal, determinant +1)"]


def test_zip_bundle_refuses_escaping_paths() -> None:
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("session.json", "{}")
    bundle = ZipBundle.open(buf.getvalue())
    assert not bundle.exists("../session.json")
    with pytest.raises(ValueError, match="leaves its folder"):
        bundle.read_bytes("../session.json")


def test_folder_bundle_refuses_a_symlinked_folder_that_leaves_it(tmp_path: Path) -> None:
    from flapscope.formats import FolderBundle

    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "a.png").write_bytes(png_bytes())
    root = tmp_path / "session"
    root.mkdir()
    (root / "left").symlink_to(outside, target_is_directory=True)
    bundle = FolderBundle(root)
    assert not bundle.exists("left/a.png")
    with pytest.raises(FileNotFoundError, match="is not a file inside the folder"):
        bundle.read_bytes("left/a.png")


def test_zip_bundle_takes_dot_paths_and_ignores_macos_folders(tmp_path: Path) -> None:
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("camp/session.json", "{}")
        zf.writestr("camp/left/a.png", png_bytes())
        zf.writestr("__MACOSX/camp/._session.json", "junk")
    bundle = open_session_archive(buf.getvalue())
    assert bundle.exists("session.json")
    assert bundle.exists("./left/a.png")
    assert bundle.read_head("./left/a.png", 8) == png_bytes()[:8]
