"""The contract between flapscope's pipeline and the platform: the stand-in pipeline of the
platform's tests (support/fake_pipeline.py) gives every result kind with exactly the keys and
types of the real pipeline's, and the API's models (backend/result_schemas.py) document
exactly those fields, so that neither can drift from the real results unnoticed.

The real pipeline runs in this process on the tiny synthetic campaign (support/tiny.py: the
``small`` preset's 1024 x 1024 rig with an aft line of markers, three states, two revolutions), rendered and processed once
for the module; the stand-in runs on the same campaign's sessions with frames of its own.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from pydantic import BaseModel, TypeAdapter
from support.tiny import write_tiny_campaign

from backend.result_schemas import KIND_MODELS
from flapscope.formats import read_campaign
from flapscope.formats.images import read_image
from flapscope.pipeline.kinds import TABLE_KINDS, table_from_dict, table_kind

# Objects whose keys are data (a rejection reason, an azimuth index), not fields.
MAPS = {"rejected", "mode_failures"}


def shape_mismatches(real: Any, fake: Any, path: str = "") -> list[str]:
    """Where the fake's JSON differs from the real's in keys or types (an empty list matches any)."""
    if isinstance(real, Mapping) and isinstance(fake, Mapping):
        if path.rsplit(".", 1)[-1] in MAPS:
            values = [(r, f) for r in list(real.values())[:1] for f in list(fake.values())[:1]]
            return [m for r, f in values for m in shape_mismatches(r, f, path + ".*")]
        if set(real) != set(fake):
            return [f"{path or '.'}: keys {sorted(real)} (real) != {sorted(fake)} (stand-in)"]
        return [m for k in real for m in shape_mismatches(real[k], fake[k], f"{path}.{k}")]
    if isinstance(real, list) and isinstance(fake, list):
        if not real or not fake:
            return []
        # First with first, last with last: a list may hold the reference's entry, then others.
        return [m for i in (0, -1) for m in shape_mismatches(real[i], fake[i], path + "[]")]
    if type(real) is not type(fake):
        # A number the uncertainty budget may not know (one revolution) is null: either matches.
        if {type(real), type(fake)} in ({type(None), float}, {type(None), bool}, {type(None), str}):
            return []
        return [f"{path}: {type(real).__name__} (real) != {type(fake).__name__} (stand-in)"]
    return []


def load_fake() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "fake_pipeline_contract", Path(__file__).parents[2] / "support" / "fake_pipeline.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def run(
    pipeline: Any, campaign: Any, sessions: list[tuple[Any, list[Any]]], scene: dict[str, Any], rig: Any
) -> dict[str, Any]:
    """Every JSON kind of a campaign from one pipeline: reference.<kind>, measurement.<kind>, <kind>."""
    from flapscope.pipeline.summary import RunSummary

    (ref_session, ref_frames), *measured = sessions
    ref = pipeline.reference_result(campaign, ref_session, ref_frames, rig=rig)
    out: dict[str, Any] = {}
    summaries = [pipeline.session_summary(ref_session, ref, frames_used=len(ref_frames))]
    for kind, table in ref.tables().items():
        out[f"reference.{kind}"] = table.to_dict()
    out["reference.hub_residuals"] = ref.hub.to_dict()
    out["reference.summary"] = summaries[0].to_dict()
    results = []
    rotors = []
    for session, frames in measured:
        result = pipeline.session_result(campaign, session, frames, ref, rig=rig)
        results.append((session, result.flap_table))
        rotors.append((session, result.rotor))
        for kind, table in result.tables().items():
            out[f"measurement.{kind}"] = table.to_dict()
        summaries.append(pipeline.session_summary(session, result, frames_used=len(frames)))
        out["measurement.summary"] = summaries[-1].to_dict()
    cyclic = pipeline.cyclic_deltas(campaign, results)
    out["cyclic"] = cyclic.to_dict()
    out["tpp"] = pipeline.tip_path_planes(rotors).to_dict()
    out["sessions"] = RunSummary(
        campaign.name, "out", False, None, scene, tuple(summaries), cyclic, 1, 0.0
    ).to_dict()
    return out


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[str, Any]]:
    """The real pipeline's and the stand-in's JSON of every kind, on the tiny campaign."""
    from flapscope import pipeline as real
    from flapscope.process import campaign_scene

    folder = write_tiny_campaign(tmp_path_factory.mktemp("contract") / "campaign")
    cb = read_campaign(folder, check_files=False)
    scene = campaign_scene(cb, cb.calibration)
    measurer = real.Measurer(cb.campaign, cb.calibration, scene)
    ordered = [cb.reference, *(e for e in cb.sessions if e is not cb.reference)]
    real_sessions = []
    for entry in ordered:
        frames = [
            measurer.measure(
                read_image(entry.bundle, f.left),
                read_image(entry.bundle, f.right),
                revolution=f.revolution,
                azimuth_index=f.azimuth_index,
            )
            for f in entry.session.frames
        ]
        real_sessions.append((entry.session, frames))
    fake = load_fake()
    fake_sessions = [
        (
            entry.session,
            [
                fake.FramePoints(
                    f.revolution, f.azimuth_index, len(cb.campaign.markers), 10.0 + i + f.azimuth_index
                )
                for f in entry.session.frames
            ],
        )
        for i, entry in enumerate(ordered)
    ]
    return (
        run(real, cb.campaign, real_sessions, scene.to_dict(), measurer.rig),
        run(fake, cb.campaign, fake_sessions, scene.to_dict(), None),
    )


def test_the_stand_in_gives_every_kind_with_the_real_keys_and_types(
    both: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    real, fake = both
    assert set(fake) == set(real)
    mismatches = [m for key in real for m in shape_mismatches(real[key], fake[key], key)]
    assert mismatches == []
    # Every kind of table is among them, its JSON read back by the real classes, rows alike.
    json_kinds = {key.split(".")[-1] for key in real}
    assert {table_kind(k.kind).json for k in TABLE_KINDS} <= json_kinds  # the tiny layout has torsion too
    for key in real:
        role, kind = key.split(".") if "." in key else ("campaign", key)
        for view in (k.kind for k in TABLE_KINDS if k.json == kind):
            if role == "reference" and table_kind(view).sessions == "measurement":
                continue  # a view of the blades' JSON that only measurement sessions fill (modes_blades)
            real_rows, fake_rows = (table_from_dict(view, d[key]).rows() for d in (real, fake))
            assert real_rows and fake_rows, (role, view)
            assert shape_mismatches(real_rows, fake_rows, f"{role}.{view} rows") == []


def _fields(model: Any) -> set[str]:
    return set(model.model_fields) if isinstance(model, type) and issubclass(model, BaseModel) else set()


def test_the_api_models_document_every_field_of_the_real_results(
    both: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    real, _fake = both
    for key, data in real.items():
        kind = key.split(".")[-1]
        if kind == "flap" or table_kind(kind).json != kind:
            continue  # served as rows (flap: api.md), checked below
        model = KIND_MODELS[kind]
        assert set(data) <= _fields(model), (key, sorted(set(data) - _fields(model)))
        dumped = model.model_validate(data).model_dump()
        assert set(dumped) == _fields(model)
    # The rows of every view have exactly the model's fields, in the table's column order.
    for key, data in real.items():
        kind = key.split(".")[-1]
        for view in (
            k.kind for k in TABLE_KINDS if k.json == kind and (k.kind != k.json or k.kind == "flap")
        ):
            rows = table_from_dict(view, data).rows()
            if not rows and key.startswith("reference.") and table_kind(view).sessions == "measurement":
                continue  # modes_blades and laws_blades: the reference has no fits
            row_model = KIND_MODELS[view].__args__[0]
            assert list(row_model.model_fields) == list(rows[0]), view
            TypeAdapter(KIND_MODELS[view]).validate_python(rows)
