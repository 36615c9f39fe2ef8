"""The shared names of backend/states.py: stage codes and their labels, the task names the
workers register, values checked on their way into the database, and no state written as a
bare string in the services, the repository or the workers."""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest
from sqlalchemy.exc import StatementError
from support.platform import Api

from backend.models import Job, new_id
from backend.states import JobKind, JobStatus, Stage, TaskName

ROOT = Path(__file__).resolve().parents[3]


def migration(name: str) -> object:
    spec = importlib.util.spec_from_file_location(name, ROOT / "migrations" / "versions" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stage_codes_are_short_and_stable_and_each_has_its_sentence() -> None:
    assert [s.value for s in Stage] == [
        "queued",
        "waiting_calibration",
        "solving",
        "measuring",
        "streaming",
        "waiting_reference_frames",
        "waiting_reference",
        "fitting",
        "done",
    ]
    assert {s.value: s.label for s in Stage} == {
        "queued": "queued",
        "waiting_calibration": "waiting for calibration",
        "solving": "solving calibration",
        "measuring": "measuring",
        "streaming": "streaming",
        "waiting_reference_frames": "waiting for reference frames",
        "waiting_reference": "waiting for reference session",
        "fitting": "fitting",
        "done": "done",
    }
    for s in Stage:
        assert re.fullmatch(r"[a-z][a-z_]*", s) and len(s) <= 40  # jobs.stage is String(40)


def test_migration_0004_maps_each_stored_sentence_to_the_code_whose_label_it_is() -> None:
    mapping: dict[str, str] = migration("0004_stage_codes").SENTENCE_TO_CODE  # type: ignore[attr-defined]
    assert {Stage(code).label: code for code in mapping.values()} == mapping
    # The other stages were stored as their one word, which is their code.
    assert all(s.label == s.value for s in Stage if s.value not in mapping.values())


def test_the_workers_register_every_task_the_services_send() -> None:
    import workers.tasks  # noqa: F401  (registers the tasks)
    from workers.celery_app import app

    assert {t.value for t in TaskName} <= set(app.tasks)


def test_a_value_outside_its_enum_never_reaches_the_database(api: Api) -> None:
    job = Job(id=new_id(), kind=JobKind.SESSION, campaign_id="0" * 32, stage="waiting for reference session")
    with (
        pytest.raises(StatementError, match="'waiting for reference session' is not a valid Stage"),
        api.platform.database.transaction() as db,
    ):
        db.add(job)
        db.flush()
    with api.platform.database.transaction(read_only=True) as db:
        assert db.query(Job).count() == 0


def test_members_are_their_strings() -> None:
    assert JobStatus.RUNNING == "running" and f"{JobStatus.RUNNING}" == "running"
    assert Stage("waiting_reference") is Stage.WAITING_REFERENCE


STATE_ATTRIBUTES = {"status", "stage", "role", "kind", "reason_code"}
CHECKED = [
    *sorted((ROOT / "backend" / "services").glob("*.py")),
    ROOT / "backend" / "repository.py",
    *sorted((ROOT / "workers").glob("*.py")),
]


def _bare_strings(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return [s for e in node.elts for s in _bare_strings(e)]
    if isinstance(node, ast.IfExp):
        return _bare_strings(node.body) + _bare_strings(node.orelse)
    return []


def _is_state(node: ast.AST) -> bool:
    return isinstance(node, ast.Attribute) and node.attr in STATE_ATTRIBUTES


def _state_strings(node: ast.AST) -> list[str]:
    """Bare strings this node compares a state with or gives a state."""
    if isinstance(node, ast.Compare) and any(_is_state(n) for n in [node.left, *node.comparators]):
        return [s for n in [node.left, *node.comparators] for s in _bare_strings(n)]
    if isinstance(node, ast.Assign):
        out = []
        for target in node.targets:
            if _is_state(target):
                out += _bare_strings(node.value)
            elif isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple):
                for t, v in zip(target.elts, node.value.elts, strict=False):
                    out += _bare_strings(v) if _is_state(t) else []
        return out
    if isinstance(node, ast.Call):
        # flapscope.formats.Session takes its role as the formats' own literal.
        if isinstance(node.func, ast.Name) and node.func.id == "SessionSpec":
            return []
        return [s for k in node.keywords if k.arg in STATE_ATTRIBUTES for s in _bare_strings(k.value)]
    if isinstance(node, ast.Dict):
        return [
            s
            for k, v in zip(node.keys, node.values, strict=True)
            if isinstance(k, ast.Constant) and k.value in STATE_ATTRIBUTES
            for s in _bare_strings(v)
        ]
    return []


@pytest.mark.parametrize("path", CHECKED, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_state_is_compared_or_set_as_a_bare_string(path: Path) -> None:
    """`job.status == "running"`, `job.stage = "queued"`, `Job(kind="session")`: each a member of
    backend/states.py instead, so that a typo is an error and a rename reaches every use."""
    found = [
        f"line {getattr(node, 'lineno', '?')}: {s!r}"
        for node in ast.walk(ast.parse(path.read_text()))
        for s in _state_strings(node)
    ]
    assert found == [], f"{path.relative_to(ROOT)}: bare state strings: {found}"
