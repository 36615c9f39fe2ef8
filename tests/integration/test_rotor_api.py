"""The whole rotor through the platform: a campaign with every blade marked, uploaded over HTTP
and processed by a real Celery worker on PostgreSQL + Redis, serves rotor.json, track.csv, the
per-blade tables and tpp.csv, every CSV byte for byte the file `flapscope process` writes.

The paper rig at its small size, every blade marked (support.blade_campaigns), the reference
and the 8 deg state at one revolution (the values' U95 are empty then: none is needed to
compare bytes), the true calibration.
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
from support.blade_campaigns import write_blade_campaign
from support.flap_tables import zip_rendered
from support.platform_checks import check_every_csv_is_the_bytes_of_flapscope_process, upload
from support.stack import Stack

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def blade_campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The campaign and `flapscope process`'s exports of it."""
    root = tmp_path_factory.mktemp("blades")
    write_blade_campaign(root / "campaign", "paper", ("50rpm-col0", "750rpm-col8"), revolutions=1)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flapscope.cli",
            "process",
            str(root / "campaign"),
            "--out",
            str(root / "out"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    return root / "campaign", root / "out"


def test_every_blade_served_as_flapscope_process_wrote_it(
    pg_stack: Stack, blade_campaign: tuple[Path, Path]
) -> None:
    campaign, processed = blade_campaign
    created = upload(pg_stack, zip_rendered(campaign))
    ids = {s["label"]: s["id"] for s in created["sessions"]}
    with pg_stack.client() as c:
        check_every_csv_is_the_bytes_of_flapscope_process(c, created, processed)
        sid = ids["750rpm-col8"]
        rotor = c.get(f"/api/v1/sessions/{sid}/rotor")
        assert rotor.status_code == 200, rotor.text
        assert rotor.json() == json.loads((processed / "750rpm-col8" / "rotor.json").read_text())
        assert len(rotor.json()["blades"]) == 4 and rotor.json()["tip_path_plane"]["cone_deg"] > 3.0
        track = c.get(f"/api/v1/sessions/{sid}/track").json()
        with open(processed / "750rpm-col8" / "track.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert [(r["azimuth_index"], r["blade"], r["track_mm"]) for r in track] == [
            (int(r["azimuth_index"]), int(r["blade"]), float(r["track_mm"])) for r in rows
        ]
        text = c.get(f"/api/v1/sessions/{sid}/track.csv").text
        assert next(csv.reader(io.StringIO(text)))[:8] == [
            "azimuth_index", "azimuth_deg", "blade", "station_r_mm", "tip_flap_mm", "track_mm", "track_u95_mm", "lag_deg"
        ]  # fmt: skip
        tpp = c.get(f"/api/v1/campaigns/{created['id']}/tpp").json()
        assert tpp == json.loads((processed / "tpp.json").read_text())
        blades = c.get(f"/api/v1/sessions/{sid}/blades").json()
        assert [b["blade"] for b in blades["blades"]] == [0, 1, 2, 3] and blades["naming"]["by"] == "guide"
        # The reference has no blade comparison: it says so, and where its results are.
        ref = c.get(f"/api/v1/sessions/{ids['50rpm-col0']}/rotor")
        assert ref.status_code == 409 and "reference session" in ref.json()["detail"]
