"""Results of every kind as JSON and CSV, comparison across campaigns, the OpenAPI schema,
tokens and settings."""

from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path
from typing import Any

import pytest
from pydantic import TypeAdapter, ValidationError
from sqlalchemy import select
from support.formats import CHORDWISE_MARKERS, labelled, write_campaign_folder
from support.platform import Api, drain, make_api, settings_for, zip_folder

from backend import models, tokens
from backend.result_schemas import KIND_MODELS
from backend.services.kinds import CAMPAIGN_KINDS, LAYOUT_KINDS, MEASUREMENT_KINDS, SESSION_KINDS, safe_name
from flapscope.formats.exports import csv_text
from flapscope.pipeline.kinds import table_from_dict, table_kind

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


def stored_json(api: Api, session_id: str, kind: str) -> Any:
    with api.platform.database.transaction(read_only=True) as db:
        row = db.scalars(
            select(models.Fit).where(models.Fit.session_id == session_id, models.Fit.kind == kind)
        ).first()
        assert row is not None, (session_id, kind)
        return row.data


def check_kind(api: Api, url: str, kind: str, data: Any, filename: str) -> None:
    """The kind's JSON in its documented model, and its CSV: csv_text of the table rebuilt from the
    stored JSON, named after what it holds, with exactly the table's columns."""
    table = table_from_dict(kind, data)
    r = api.client.get(f"{url}.csv")
    assert r.status_code == 200, (url, r.text)
    assert r.headers["content-type"].startswith("text/csv")
    assert r.headers["content-disposition"] == f'attachment; filename="{filename}"'
    assert r.text == csv_text(table)
    assert r.text.splitlines()[0] == ",".join(c.name for c in table.columns())
    body = api.client.get(url).json()
    if kind == "flap" or table_kind(kind).json != kind:
        assert body == [{k: (None if v is None else v) for k, v in row.items()} for row in table.rows()]
        TypeAdapter(KIND_MODELS[kind]).validate_python(body)
    else:
        model = KIND_MODELS[kind]
        assert set(body) == set(model.model_fields), kind  # every field documented, none left out
        assert model.model_validate(body) == model.model_validate(data)


def test_every_kind_of_result_is_served_as_json_and_csv_from_its_stored_json(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    sessions = {
        "ref": labelled("ref", "reference"),
        "m0": {**labelled("m0"), "cyclic_deg": 0.0},
        "m1": labelled("m1"),
    }
    root = write_campaign_folder(tmp_path / "c", sessions=sessions)
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201
    drain(api)
    ids = {s["label"]: s["id"] for s in r.json()["sessions"]}
    campaign = r.json()["id"]
    for label, sid in ids.items():
        role = "reference" if label == "ref" else "measurement"
        for kind in SESSION_KINDS:
            url = f"/api/v1/sessions/{sid}/{kind}"
            if (
                (role == "reference" and kind in MEASUREMENT_KINDS)
                or (role != "reference" and kind == "hub_residuals")
                or kind in LAYOUT_KINDS  # this layout has one line of markers (test_torsion_api.py)
            ):
                r = api.client.get(url)
                assert r.status_code == 409, (label, kind)
                assert api.client.get(f"{url}.csv").status_code == 409
                continue
            data = stored_json(api, sid, table_kind(kind).json)
            check_kind(api, url, kind, data, f"tunnel-2026-hover_{label}_{kind}.csv")
    r = api.client.get(f"/api/v1/sessions/{ids['ref']}/modes")
    assert "is the reference session: it has no modes" in r.json()["detail"]
    # The former name of the spectrum's routes still answers it.
    assert api.client.get(f"/api/v1/sessions/{ids['m1']}/spectra").json() == (
        api.client.get(f"/api/v1/sessions/{ids['m1']}/spectrum").json()
    )
    assert api.client.get(f"/api/v1/sessions/{ids['m1']}/spectra.csv").text == (
        api.client.get(f"/api/v1/sessions/{ids['m1']}/spectrum.csv").text
    )
    # The campaign's kinds: the cyclic deltas as stored at fit time (m1 against m0), the hub frame
    # of the reference, and summary.json with sessions.csv.
    with api.platform.database.transaction(read_only=True) as db:
        cyclic = db.scalars(
            select(models.CampaignResult.data).where(models.CampaignResult.kind == "cyclic")
        ).one()
    assert [(c["label"], c["base_label"]) for c in cyclic["cyclic"]] == [("m1", "m0")]
    base = f"/api/v1/campaigns/{campaign}"
    for kind in ("cyclic", "cyclic_fits", "cyclic_marker_fits", "cyclic_marker_deltas"):
        check_kind(api, f"{base}/{kind}", kind, cyclic, f"tunnel-2026-hover_{kind}.csv")
    hub = stored_json(api, ids["ref"], "hub_residuals")
    check_kind(api, f"{base}/hub_residuals", "hub_residuals", hub, "tunnel-2026-hover_hub_residuals.csv")
    summary = api.client.get(f"{base}/summary").json()
    assert [s["label"] for s in summary["sessions"]] == ["ref", "m0", "m1"]
    r = api.client.get(f"{base}/sessions.csv")
    assert r.text == csv_text(table_from_dict("sessions", summary))
    assert r.headers["content-disposition"] == 'attachment; filename="tunnel-2026-hover_sessions.csv"'
    assert [line.split(",")[0] for line in r.text.splitlines()] == ["label", "ref", "m0", "m1"]


def test_the_cyclic_deltas_are_stored_when_a_session_changes_never_on_a_read(
    api: Api, tmp_path: Path, fake_pipeline: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    sessions = {
        "ref": labelled("ref", "reference"),
        "m0": {**labelled("m0"), "cyclic_deg": 0.0},
        "m1": labelled("m1"),
    }
    root = write_campaign_folder(tmp_path / "c", sessions=sessions)
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    drain(api)
    ids = {s["label"]: s["id"] for s in r.json()["sessions"]}
    url = f"/api/v1/campaigns/{r.json()['id']}/cyclic"
    assert [c["base_label"] for c in api.client.get(url).json()["cyclic"]] == ["m0"]

    def no_computing(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the cyclic deltas were computed on a read")

    computed = fake_pipeline.cyclic_deltas
    monkeypatch.setattr(fake_pipeline, "cyclic_deltas", no_computing)
    for _ in range(2):
        assert api.client.get(url).status_code == 200 and api.client.get(f"{url}.csv").status_code == 200
    monkeypatch.setattr(fake_pipeline, "cyclic_deltas", computed)
    # Deleting the base: m1 has none now. Reprocessing m1: no deltas until it is fitted again.
    assert api.client.delete(f"/api/v1/sessions/{ids['m0']}", headers=api.auth).status_code == 204
    assert api.client.get(url).json()["cyclic"][0]["base_label"] is None
    assert api.client.post(f"/api/v1/sessions/{ids['m1']}/reprocess", headers=api.auth).status_code == 202
    assert api.client.get(url).json() == {"cyclic": []}
    drain(api)
    assert [c["label"] for c in api.client.get(url).json()["cyclic"]] == ["m1"]


def read_zip(data: bytes) -> dict[str, str]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return {name: zf.read(name).decode() for name in zf.namelist()}


def test_a_session_and_a_campaign_export_as_one_zip_of_every_csv_with_a_readme(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    sessions = {
        "ref": labelled("ref", "reference"),
        "m0": {**labelled("m0"), "cyclic_deg": 0.0},
        "m1": labelled("m1"),
    }
    root = write_campaign_folder(tmp_path / "c", sessions=sessions)
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    drain(api)
    ids = {s["label"]: s["id"] for s in r.json()["sessions"]}
    campaign = r.json()["id"]
    measurement = [k for k in SESSION_KINDS if k != "hub_residuals" and k not in LAYOUT_KINDS]
    reference = [k for k in SESSION_KINDS if k not in MEASUREMENT_KINDS]

    r = api.client.get(f"/api/v1/sessions/{ids['m1']}/export.zip")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    assert r.headers["content-disposition"] == 'attachment; filename="tunnel-2026-hover_m1.zip"'
    files = read_zip(r.content)
    assert set(files) == {"README.md"} | {f"m1/{k}.csv" for k in measurement}
    for kind in measurement:
        assert files[f"m1/{kind}.csv"] == api.client.get(f"/api/v1/sessions/{ids['m1']}/{kind}.csv").text
    assert_readme_lists_columns(files)
    files = read_zip(api.client.get(f"/api/v1/sessions/{ids['ref']}/export.zip").content)
    assert set(files) == {"README.md"} | {f"ref/{k}.csv" for k in reference}

    r = api.client.get(f"/api/v1/campaigns/{campaign}/export.zip")
    assert r.headers["content-disposition"] == 'attachment; filename="tunnel-2026-hover.zip"'
    files = read_zip(r.content)
    want = {"README.md", *(f"{k}.csv" for k in CAMPAIGN_KINDS)}
    want |= {f"ref/{k}.csv" for k in reference if k != "hub_residuals"}
    want |= {f"{s}/{k}.csv" for s in ("m0", "m1") for k in measurement}
    assert set(files) == want
    for kind in CAMPAIGN_KINDS:
        assert files[f"{kind}.csv"] == api.client.get(f"/api/v1/campaigns/{campaign}/{kind}.csv").text
    for label in ("m0", "m1"):
        for kind in measurement:
            got = api.client.get(f"/api/v1/sessions/{ids[label]}/{kind}.csv").text
            assert files[f"{label}/{kind}.csv"] == got, (label, kind)
    assert_readme_lists_columns(files)


def assert_readme_lists_columns(files: dict[str, str]) -> None:
    """README.md has a section for each CSV listing exactly its header's columns, in order."""
    sections = files["README.md"].split("\n## ")[1:]
    by_path = {s.split("\n", 1)[0]: s for s in sections}
    assert set(by_path) == {p for p in files if p.endswith(".csv")}
    for path, section in by_path.items():
        listed = [line.split("`")[1] for line in section.splitlines() if line.startswith("| `")]
        assert listed == files[path].splitlines()[0].split(","), path


def test_a_file_name_is_made_safe() -> None:
    assert safe_name("tunnel 2026/hover") == "tunnel_2026_hover"
    assert safe_name("750rpm-col4-down-cyc1.0") == "750rpm-col4-down-cyc1.0"
    assert safe_name('a"b\\c;d\ne') == "a_b_c_d_e"
    assert safe_name("../..") == "unnamed"


def test_sessions_of_several_campaigns_are_compared(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    a = processed(api, tmp_path, "a")
    b = processed(api, tmp_path, "b")
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},{b['m1']}")
    assert r.status_code == 200
    body = r.json()["sessions"]
    assert [s["session"]["campaign_id"] for s in body] == [a["campaign"], b["campaign"]]
    assert all(len(s["flap"]) == 6 and len(s["modes"]["fits"]) == 3 for s in body)
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},{'0' * 32}")
    assert r.status_code == 404 and f"no session '{'0' * 32}'" in r.json()["detail"]
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},nope")
    assert r.status_code == 422 and "'nope' are not session ids" in r.json()["detail"]
    r = api.client.get("/api/v1/compare?sessions=,")
    assert r.status_code == 422


def test_compare_gives_a_minus_b_with_its_combined_u95(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    # The stand-in's flap: (grey level - the reference's) x r / 1000, each row's errors two parts
    # of 0.1 mm (its own scatter, and the reference's: shared by the sessions of one campaign).
    sessions = {
        "ref": labelled("ref", "reference"),
        "m0": {**labelled("m0"), "cyclic_deg": 0.0},
        "m1": labelled("m1"),
    }
    root = write_campaign_folder(tmp_path / "a", sessions=sessions)
    created = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert created.status_code == 201
    drain(api)
    a = {s["label"]: s["id"] for s in created.json()["sessions"]}
    b = processed(api, tmp_path, "b")
    r = api.client.get(f"/api/v1/compare?sessions={a['m1']},{a['m0']},{b['m1']}&diff=true")
    assert r.status_code == 200
    body = r.json()
    assert [s["session"]["id"] for s in body["sessions"]] == [a["m1"], a["m0"], b["m1"]]
    same, other = body["differences"]
    assert (same["a"], same["b"], other["b"]) == (a["m1"], a["m0"], b["m1"])
    flap = {s["session"]["id"]: {(x["azimuth_index"], x["marker_id"]): x["flap_mm"] for x in s["flap"]}
            for s in body["sessions"]}  # fmt: skip
    for d, b_id in ((same, a["m0"]), (other, b["m1"])):
        assert len(d["flap"]) == 6 and d["counts"]["flap"]["compared"] == 6
        for row in d["flap"]:
            key = (row["azimuth_index"], row["marker_id"])
            assert row["diff"] == pytest.approx(flap[a["m1"]][key] - flap[b_id][key], abs=1e-12)
            assert row["beyond_noise"] == (abs(row["diff"]) > row["u95"])
    # One campaign shares its reference: only the two scatters (0.1 mm each, 3 dof) remain;
    # two campaigns share nothing: the references' parts add too.
    assert same["shared"] == ["reference"] and other["shared"] == []
    assert same["flap"][0]["u"] == pytest.approx(0.1 * 2**0.5, rel=1e-9)
    assert other["flap"][0]["u"] == pytest.approx(0.2, rel=1e-9)
    assert {x["quantity"] for x in same["harmonics"]} == {"a_cos_mm", "b_sin_mm", "amplitude_mm", "phase_deg"}
    assert api.client.get(f"/api/v1/compare?sessions={a['m1']}&diff=true").status_code == 422
    assert api.client.get(f"/api/v1/compare?sessions={a['m1']},{a['m0']}").json()["differences"] is None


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
        ({"job_heartbeat_s": 30, "stalled_job_after_s": 40}, "at least twice FLAPSCOPE_JOB_HEARTBEAT_S"),
        ({"visibility_timeout_s": 40}, "VISIBILITY_TIMEOUT_S must exceed"),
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
    assert s.broker_transport_options() == {"visibility_timeout": 900}


def test_the_pages_are_served(api: Api) -> None:
    for path in ("/", "/campaigns/x", "/sessions/y", "/compare?sessions=a,b"):
        r = api.client.get(path)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert api.client.get("/vendor/plotly.min.js").status_code == 200
    assert api.client.get("/api/v1/health").json()["status"] == "ok"


# Torsion: a kind of a chordwise layout only ------------------------------------------------


def upload_folder(api: Api, root: Path) -> tuple[str, dict[str, str]]:
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    drain(api)
    return r.json()["id"], {s["label"]: s["id"] for s in r.json()["sessions"]}


def test_a_chordwise_layout_gives_every_measurement_session_its_torsion(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    sessions = {"ref": labelled("ref", "reference"), "m1": labelled("m1")}
    root = write_campaign_folder(tmp_path / "c", sessions=sessions, markers=CHORDWISE_MARKERS)
    _, ids = upload_folder(api, root)
    data = stored_json(api, ids["m1"], "torsion")
    assert [s["marker_ids"] for s in data["stations"]] == [[1, 3], [2, 4]]
    check_kind(
        api, f"/api/v1/sessions/{ids['m1']}/torsion", "torsion", data, "tunnel-2026-hover_m1_torsion.csv"
    )
    table = table_from_dict("torsion", data)
    csv = api.client.get(f"/api/v1/sessions/{ids['m1']}/torsion.csv").text
    assert csv == csv_text(table) and len(csv.splitlines()) == 1 + 2 * 3  # 2 stations, 3 azimuths
    assert data["commanded"] == {"collective_deg": 4.0, "cyclic_deg": 1.0}
    files = read_zip(api.client.get(f"/api/v1/sessions/{ids['m1']}/export.zip").content)
    assert files["m1/torsion.csv"] == csv
    # The reference has none: its twist is the zero.
    r = api.client.get(f"/api/v1/sessions/{ids['ref']}/torsion")
    assert r.status_code == 409 and "is the reference session" in r.json()["detail"]
    assert "ref/torsion.csv" not in read_zip(
        api.client.get(f"/api/v1/sessions/{ids['ref']}/export.zip").content
    )


def test_a_one_line_layout_has_no_torsion_and_says_why(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    sessions = {"ref": labelled("ref", "reference"), "m1": labelled("m1")}
    _, ids = upload_folder(api, write_campaign_folder(tmp_path / "c", sessions=sessions))
    for url in (f"/api/v1/sessions/{ids['m1']}/torsion", f"/api/v1/sessions/{ids['m1']}/torsion.csv"):
        r = api.client.get(url)
        assert r.status_code == 409
        assert "its marker layout has no torsion station" in r.json()["detail"]
        assert "markers[].chord_mm" in r.json()["detail"]
