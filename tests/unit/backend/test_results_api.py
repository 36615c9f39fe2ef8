"""Results of every kind as JSON and CSV, comparison across campaigns, the OpenAPI schema,
tokens and settings."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from sqlalchemy import select
from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, make_api, settings_for, zip_folder

from backend import models, tokens

API_MD_ROUTES = {
    ("post", "/api/v1/campaigns"): "201",
    ("get", "/api/v1/campaigns"): "200",
    ("get", "/api/v1/campaigns/{campaign_id}"): "200",
    ("post", "/api/v1/campaigns/{campaign_id}/sessions"): "202",
    ("post", "/api/v1/campaigns/{campaign_id}/streams"): "201",
    ("put", "/api/v1/sessions/{session_id}/frames/{revolution}/{azimuth_index}"): "202",
    ("post", "/api/v1/sessions/{session_id}/close"): "202",
    ("get", "/api/v1/jobs/{job_id}"): "200",
    ("get", "/api/v1/sessions/{session_id}"): "200",
    ("get", "/api/v1/sessions/{session_id}/flap"): "200",
    ("get", "/api/v1/sessions/{session_id}/flap.csv"): "200",
}


def processed(api: Api, tmp_path: Path, name: str = "c") -> dict[str, str]:
    sessions = {"ref": labelled("ref", "reference"), "m1": labelled("m1")}
    root = write_campaign_folder(tmp_path / name, sessions=sessions)
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201
    drain(api)
    return {"campaign": r.json()["id"], **{s["label"]: s["id"] for s in r.json()["sessions"]}}


def test_every_kind_of_result_is_served_as_json_and_csv(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    ids = processed(api, tmp_path)
    m1 = ids["m1"]
    modes = api.client.get(f"/api/v1/sessions/{m1}/modes").json()
    assert [m["azimuth_index"] for m in modes] == [0, 1, 2]
    assert api.client.get(f"/api/v1/sessions/{m1}/modes.csv").text.splitlines()[0] == (
        "azimuth_index,coefficients[0],coefficients[1],coefficients[2],rms_mm"
    )
    laws_csv = api.client.get(f"/api/v1/sessions/{m1}/laws.csv").text.splitlines()
    # One row per marker and harmonic; the long series and spectrum have their own tables.
    assert laws_csv[0] == (
        "marker_id,harmonic_fit.offset_mm,harmonic_fit.harmonics.k,harmonic_fit.harmonics.amplitude_mm,"
        "harmonic_fit.harmonics.phase_deg,harmonic_fit.harmonics.amplitude_se_mm"
    )
    assert laws_csv[1:] == ["1,1.0,1,2.0,10.0,0.1", "2,1.0,1,2.0,10.0,0.1"]
    spectra = api.client.get(f"/api/v1/sessions/{m1}/spectra").json()
    assert spectra[0]["spectrum"]["amplitude_mm"] == [0.0, 2.0, 0.1]
    spectra_csv = api.client.get(f"/api/v1/sessions/{m1}/spectra.csv").text.splitlines()
    assert spectra_csv[0] == "marker_id,spectrum.n_samples,spectrum.per_rev,spectrum.amplitude_mm"
    assert spectra_csv[2] == "1,6,1.0,2.0"
    assert len(api.client.get(f"/api/v1/sessions/{m1}/leadlag").json()) == 3
    assert api.client.get(f"/api/v1/sessions/{m1}/summary").json()["revolutions"] == 2
    points = api.client.get(f"/api/v1/sessions/{m1}/points").json()
    assert len(points) == 6 and set(points[0]) == {
        "revolution", "azimuth_index", "marker_id", "x_mm", "y_mm", "z_mm", "residual_px"
    }  # fmt: skip
    assert api.client.get(f"/api/v1/sessions/{m1}/points.csv").text.startswith(
        "revolution,azimuth_index,marker_id,x_mm,y_mm,z_mm,residual_px\n"
    )
    r = api.client.get(f"/api/v1/sessions/{ids['ref']}/modes")
    assert r.status_code == 409 and "is the reference session: it has no modes" in r.json()["detail"]
    assert api.client.get(f"/api/v1/campaigns/{ids['campaign']}/cyclic").json()[0]["label"] == "m1"
    assert api.client.get(f"/api/v1/campaigns/{ids['campaign']}/cyclic.csv").text.splitlines()[0] == (
        "label,cyclic_deg,deltas.azimuth_index,deltas.delta_mm"
    )


def test_sessions_of_several_campaigns_are_compared(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    a = processed(api, tmp_path, "a")
    b = processed(api, tmp_path, "b")
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},{b['m1']}")
    assert r.status_code == 200
    body = r.json()["sessions"]
    assert [s["session"]["campaign_id"] for s in body] == [a["campaign"], b["campaign"]]
    assert all(len(s["flap"]) == 6 and len(s["modes"]) == 3 for s in body)
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},{'0' * 32}")
    assert r.status_code == 404 and f"no session '{'0' * 32}'" in r.json()["detail"]
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},nope")
    assert r.status_code == 422 and "'nope' are not session ids" in r.json()["detail"]
    r = api.client.get("/api/v1/compare?sessions=,")
    assert r.status_code == 422


def test_the_openapi_schema_documents_every_route_of_api_md_with_its_errors(api: Api) -> None:
    schema = api.client.get("/openapi.json").json()
    for (method, path), ok in API_MD_ROUTES.items():
        op = schema["paths"][path][method]
        assert ok in op["responses"], (method, path)
        errors = [c for c in op["responses"] if c.startswith("4")]
        assert errors, (method, path)
        for code in errors:
            ref = op["responses"][code]["content"]["application/json"]["schema"]["$ref"]
            assert ref.endswith("/ErrorOut")
    body = schema["paths"]["/api/v1/campaigns"]["post"]["requestBody"]["content"]
    assert set(body) == {"application/zip", "application/octet-stream", "multipart/form-data"}
    for extra in (
        "/api/v1/sessions/{session_id}/reprocess",
        "/api/v1/jobs/{job_id}/retry",
        "/api/v1/compare",
        "/api/v1/sessions",
        "/api/v1/jobs",
    ):
        assert extra in schema["paths"]
    assert set(schema["paths"]["/api/v1/campaigns/{campaign_id}/sessions"]) == {"get", "post"}
    # The job's stage is one of the codes, its label beside it.
    job = schema["components"]["schemas"]["JobOut"]["properties"]
    assert job["stage"]["$ref"].endswith("/Stage") and job["stage_label"]["type"] == "string"
    assert "waiting_reference" in schema["components"]["schemas"]["Stage"]["enum"]


def test_the_interactive_docs_load_nothing_from_another_host(api: Api) -> None:
    """/docs and /redoc name only this server's own files (the e2e tests render them in Chromium
    with every other host blocked)."""
    for page, assets in (
        ("/docs", {"swagger-ui-bundle.js", "swagger-ui.css", "favicon.png"}),
        ("/redoc", {"redoc.standalone.js", "favicon.png"}),
    ):
        r = api.client.get(page)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        urls = set(re.findall(r"""(?:src|href)=["']([^"']+)["']""", r.text))
        assert urls == {f"/vendor/docs/{a}" for a in assets}, urls
        assert "http://" not in r.text and "https://" not in r.text
        for url in urls:
            asset = api.client.get(url)
            assert asset.status_code == 200 and len(asset.content) > 1000, url
    # No validator badge, which would send the schema to validator.swagger.io.
    assert '"validatorUrl": null' in api.client.get("/docs").text


def test_the_campaign_can_be_uploaded_as_multipart(api: Api, tmp_path: Path) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    r = api.client.post(
        "/api/v1/campaigns", files={"file": ("c.zip", zip_folder(root), "application/zip")}, headers=api.auth
    )
    assert r.status_code == 201 and r.json()["name"] == "tunnel-2026-hover"


def test_tokens_are_stored_only_as_their_hash(api: Api) -> None:
    with api.platform.database.transaction() as db:
        token = tokens.create(db, "rig-7")
        rows = db.scalars(select(models.ApiToken)).all()
    assert token.startswith("fst_") and len(token) > 40
    assert all(token not in (r.token_sha256, r.name) for r in rows)
    assert any(r.token_sha256 == tokens.digest(token) for r in rows)
    with api.platform.database.transaction() as db:
        assert tokens.revoke(db, "rig-7") == 1
        assert tokens.verify(db, token) is None


def test_reads_can_be_closed_by_a_setting(tmp_path: Path) -> None:
    for closed in make_api(tmp_path, reads_need_token=True):
        r = closed.client.get("/api/v1/campaigns")
        assert r.status_code == 401 and "missing token" in r.json()["detail"]
        assert closed.client.get("/api/v1/campaigns", headers=closed.auth).json() == []


def test_defaults_live_under_var_of_the_home_folder(tmp_path: Path) -> None:
    s = settings_for(tmp_path)
    assert s.resolved_database_url == f"sqlite:///{tmp_path.resolve()}/var/flapscope.db"
    assert s.resolved_broker_url == "filesystem://"
    assert s.resolved_storage_url == f"{tmp_path.resolve()}/var/storage"
    opts = s.broker_transport_options()
    assert opts["data_folder_in"] == opts["data_folder_out"] == f"{tmp_path.resolve()}/var/broker/queue"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"database_url": "sqlite://"}, "in-memory SQLite database is private to one process"),
        ({"broker_url": "memory://"}, "the memory transport does not cross processes"),
        ({"environment": "production"}, "production with SQLite"),
        ({"max_entry_bytes": 10, "max_uncompressed_bytes": 5}, "MAX_ENTRY_BYTES must not exceed"),
        ({"chunk_frames": 0}, "greater than 0"),
    ],
)
def test_unsafe_settings_are_refused(tmp_path: Path, overrides: dict[str, Any], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        settings_for(tmp_path, **overrides)


def test_settings_come_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLAPSCOPE_BROKER_URL", "redis://127.0.0.1:6379/3")
    monkeypatch.setenv("FLAPSCOPE_READS_NEED_TOKEN", "true")
    monkeypatch.setenv("FLAPSCOPE_CHUNK_FRAMES", "12")
    s = settings_for(tmp_path)
    assert (s.resolved_broker_url, s.reads_need_token, s.chunk_frames) == (
        "redis://127.0.0.1:6379/3",
        True,
        12,
    )
    assert s.broker_transport_options() == {}


def test_the_pages_are_served(api: Api) -> None:
    for path in ("/", "/campaigns/x", "/sessions/y", "/compare?sessions=a,b"):
        r = api.client.get(path)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert api.client.get("/vendor/plotly.min.js").status_code == 200
    assert api.client.get("/api/v1/health").json()["status"] == "ok"
