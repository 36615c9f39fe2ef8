"""The list routes filter and page: campaigns (api.md's plain list, its total in X-Total-Count),
a campaign's sessions, sessions and jobs of any campaigns (``{"items", "total", "limit",
"offset"}``), a session's frames; limits bounded by FLAPSCOPE_MAX_PAGE_SIZE, in the schema too;
and an unknown query parameter is a 422 that names it, on every route of the API."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError
from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, make_api, settings_for, zip_folder

from flapscope.formats.images import encode_png


def upload(
    api: Api, tmp_path: Path, name: str, sessions: dict[str, dict[str, Any]], *, black: str = ""
) -> dict[str, Any]:
    """A campaign uploaded (the session ``black`` with black frames: it fails) and processed."""
    root = write_campaign_folder(tmp_path / name, sessions=sessions)
    if black:
        for p in (root / "sessions" / black).rglob("*.png"):
            p.write_bytes(encode_png(np.zeros((48, 64), dtype=np.uint8)))
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    drain(api)
    body = r.json()
    return {"id": body["id"], **{s["label"]: s["id"] for s in body["sessions"]}}


def three_campaigns(api: Api, tmp_path: Path) -> list[dict[str, Any]]:
    return [
        upload(
            api,
            tmp_path,
            f"c{i}",
            {"ref": labelled("ref", "reference"), "m1": labelled("m1"), "m2": labelled("m2")},
            black="m2" if i == 0 else "",
        )
        for i in range(3)
    ]


def test_campaigns_stay_a_plain_list_and_page_with_a_limit(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    ids = [c["id"] for c in three_campaigns(api, tmp_path)]
    r = api.client.get("/api/v1/campaigns")
    # Without a limit: every campaign, as api.md's "the campaigns" always was.
    assert r.status_code == 200 and [c["id"] for c in r.json()] == ids
    assert r.headers["X-Total-Count"] == "3"
    r = api.client.get("/api/v1/campaigns?limit=2&offset=1")
    assert [c["id"] for c in r.json()] == ids[1:3] and r.headers["X-Total-Count"] == "3"
    r = api.client.get("/api/v1/campaigns?offset=2")
    assert [c["id"] for c in r.json()] == ids[2:]
    r = api.client.get("/api/v1/campaigns?offset=10&limit=5")
    assert r.json() == [] and r.headers["X-Total-Count"] == "3"
    # Every campaign of the write_campaign_folder fixture has the one name.
    r = api.client.get("/api/v1/campaigns?name=tunnel-2026-hover&limit=1")
    assert len(r.json()) == 1 and r.headers["X-Total-Count"] == "3"
    r = api.client.get("/api/v1/campaigns?name=tunnel")
    assert r.json() == [] and r.headers["X-Total-Count"] == "0"  # exact, not a substring


def test_a_campaigns_sessions_filter_and_page(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    first = three_campaigns(api, tmp_path)[0]
    path = f"/api/v1/campaigns/{first['id']}/sessions"
    page = api.client.get(path).json()
    assert (page["total"], page["limit"], page["offset"]) == (3, 100, 0)
    assert sorted(s["label"] for s in page["items"]) == ["m1", "m2", "ref"]
    assert page["items"][0]["job"]["stage"] == "done" and page["items"][0]["frames"]["total"] == 6
    assert page["items"] == api.client.get(f"/api/v1/campaigns/{first['id']}").json()["sessions"]

    def labels(query: str) -> tuple[list[str], int]:
        r = api.client.get(f"{path}?{query}")
        assert r.status_code == 200, r.text
        return sorted(s["label"] for s in r.json()["items"]), r.json()["total"]

    assert labels("status=failed") == (["m2"], 1)
    assert labels("status=failed&status=succeeded") == (["m1", "m2", "ref"], 3)
    assert labels("status=pending") == ([], 0)
    assert labels("role=reference") == (["ref"], 1)
    assert labels("role=measurement&status=succeeded") == (["m1"], 1)
    assert labels("label=m1") == (["m1"], 1)
    everyone = [s["label"] for s in page["items"]]  # oldest first, as the campaign lists them
    assert labels("limit=1&offset=1") == ([everyone[1]], 3)
    assert labels("limit=2&offset=2") == ([everyone[2]], 3)
    measurements = [label for label in everyone if label != "ref"]
    assert labels("role=measurement&limit=1&offset=1") == ([measurements[1]], 2)
    r = api.client.get(f"/api/v1/campaigns/{'0' * 32}/sessions")
    assert r.status_code == 404 and "no campaign" in r.json()["detail"]
    r = api.client.get(f"{path}?status=done")
    assert r.status_code == 422 and "query.status" in r.json()["detail"]


def test_sessions_and_jobs_of_every_campaign_filter_and_page(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    campaigns = three_campaigns(api, tmp_path)
    page = api.client.get("/api/v1/sessions?role=reference").json()
    assert page["total"] == 3 and [s["campaign_id"] for s in page["items"]] == [c["id"] for c in campaigns]
    page = api.client.get(f"/api/v1/sessions?campaign={campaigns[1]['id']}&label=m2").json()
    assert [s["id"] for s in page["items"]] == [campaigns[1]["m2"]]
    page = api.client.get("/api/v1/sessions?status=failed").json()
    assert [s["id"] for s in page["items"]] == [campaigns[0]["m2"]]
    assert api.client.get(f"/api/v1/sessions?campaign={'0' * 32}").json()["total"] == 0

    jobs = api.client.get("/api/v1/jobs").json()
    assert jobs["total"] == 9 and all(j["kind"] == "session" for j in jobs["items"])
    failed = api.client.get("/api/v1/jobs?status=failed").json()
    assert [j["session_id"] for j in failed["items"]] == [campaigns[0]["m2"]]
    stage = failed["items"][0]["stage"]
    assert api.client.get(f"/api/v1/jobs?status=failed&stage={stage}").json()["total"] == 1
    assert api.client.get("/api/v1/jobs?status=failed&stage=queued").json()["total"] == 0
    assert api.client.get("/api/v1/jobs?stage=done&kind=session").json()["total"] == 8
    mine = api.client.get(f"/api/v1/jobs?session={campaigns[2]['m1']}").json()["items"]
    assert [j["session_id"] for j in mine] == [campaigns[2]["m1"]]
    assert api.client.get(f"/api/v1/jobs?campaign={campaigns[1]['id']}&limit=2").json()["total"] == 3
    assert api.client.get("/api/v1/jobs?reason_code=reference_failed").json()["total"] == 0


def test_a_sessions_frames_filter_and_page(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    first = three_campaigns(api, tmp_path)[0]
    path = f"/api/v1/sessions/{first['m1']}/frames"
    r = api.client.get(path)
    assert len(r.json()) == 6 and r.headers["X-Total-Count"] == "6"
    r = api.client.get(f"{path}?limit=2&offset=2")
    assert [(f["revolution"], f["azimuth_index"]) for f in r.json()] == [(0, 2), (1, 0)]
    assert r.headers["X-Total-Count"] == "6"
    assert api.client.get(f"{path}?status=failed").json() == []
    r = api.client.get(f"/api/v1/sessions/{first['m2']}/frames?status=failed&limit=1")
    assert len(r.json()) == 1 and r.headers["X-Total-Count"] == "6"


def test_page_sizes_are_bounded_by_the_settings_and_the_schema_says_so(tmp_path: Path) -> None:
    for api in make_api(tmp_path, max_page_size=3, default_page_size=2):
        r = api.client.get("/api/v1/sessions?limit=4")
        assert r.status_code == 422
        assert r.json()["detail"].startswith(
            "limit: 4 is more than the largest page, 3 (FLAPSCOPE_MAX_PAGE_SIZE)"
        )
        assert api.client.get("/api/v1/campaigns?limit=4").status_code == 422
        assert api.client.get("/api/v1/sessions?limit=3").json()["limit"] == 3
        assert api.client.get("/api/v1/jobs").json()["limit"] == 2
        for query in ("limit=0", "limit=-1", "offset=-1", f"offset={2**31}", "limit=x"):
            r = api.client.get(f"/api/v1/jobs?{query}")
            assert r.status_code == 422, query
            assert r.json()["detail"].startswith("invalid request: query."), query
        schema = api.client.get("/openapi.json").json()
        limits = [
            branch
            for path in schema["paths"].values()
            for op in path.values()
            for p in op.get("parameters", [])
            if p["name"] == "limit"
            for branch in p["schema"]["anyOf"]
            if branch.get("type") == "integer"
        ]
        assert len(limits) == 5 and all(b["maximum"] == 3 and b["minimum"] == 1 for b in limits)
    with pytest.raises(ValidationError, match="DEFAULT_PAGE_SIZE must not exceed"):
        settings_for(tmp_path, default_page_size=20, max_page_size=10)


def _operations(schema: dict[str, Any]) -> list[tuple[str, str, list[str]]]:
    out = []
    for path, operations in schema["paths"].items():
        for method, op in operations.items():
            declared = sorted(p["name"] for p in op.get("parameters", []) if p["in"] == "query")
            out.append(
                (
                    method,
                    re.sub(r"\{[a-z_]+_id\}", "0" * 32, path)
                    .replace("{revolution}", "0")
                    .replace("{azimuth_index}", "0"),
                    declared,
                )
            )
    return out


def test_an_unknown_query_parameter_is_a_422_that_names_it_on_every_route(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    schema = api.client.get("/openapi.json").json()
    operations = _operations(schema)
    assert len(operations) > 30
    for method, path, declared in operations:
        r = api.client.request(method, f"{path}?stauts=failed", headers=api.auth)
        assert r.status_code == 422, (method, path, r.text)
        detail = r.json()["detail"]
        assert detail.startswith("unknown query parameter 'stauts' for "), detail
        assert detail.endswith(
            f"it takes {', '.join(declared)}" if declared else "it takes no query parameter"
        )
        assert r.json()["issues"] == ["query.stauts: not a parameter of this route"]
    # Refused before anything happens: the campaign is still there.
    created = upload(api, tmp_path, "c", {"ref": labelled("ref", "reference")})
    r = api.client.delete(f"/api/v1/campaigns/{created['id']}?force=1", headers=api.auth)
    assert r.status_code == 422 and "'force'" in r.json()["detail"]
    assert api.client.get(f"/api/v1/campaigns/{created['id']}").status_code == 200
    # Several, each named; the declared ones are still fine.
    r = api.client.get("/api/v1/campaigns?name=x&b=1&a=2")
    assert r.status_code == 422 and r.json()["detail"].startswith("unknown query parameters 'a', 'b' for")
    # The dashboard's pages are for people (and carry their own ?sessions=): not checked.
    assert api.client.get("/compare?sessions=a,b&utm_source=mail").status_code == 200
