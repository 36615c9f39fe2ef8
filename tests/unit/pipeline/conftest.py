"""The `small` synthetic campaign, rendered once for every pipeline test that needs it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flapscope.synth.campaign import write_campaign


@pytest.fixture(scope="session")
def small_campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """5 states, 2 revolutions, 1024 x 1024, with one cut-short and one missing image in 750rpm-col8."""
    out = tmp_path_factory.mktemp("small") / "campaign"
    write_campaign(out, preset="small", revolutions=2, seed=3, workers=2)
    # A bad frame: a PNG that starts right but is cut short. Validation (which checks the
    # files' signatures) lets it through; decoding fails, so processing must skip it.
    session = json.loads((out / "sessions/750rpm-col8/session.json").read_text())
    victim = out / "sessions/750rpm-col8" / session["frames"][5]["left"]
    victim.write_bytes(victim.read_bytes()[:200])
    # And a missing image: `validate` refuses the campaign, `process` skips that frame.
    (out / "sessions/750rpm-col8" / session["frames"][9]["right"]).unlink()
    return out
