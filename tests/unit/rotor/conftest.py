"""Fixtures of the rotor tests: the synthetic rig of ``support.rotor_rig``."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from support.rotor_rig import Rig, make_rig


@pytest.fixture
def rig() -> Rig:
    return make_rig()


@pytest.fixture
def rig_factory() -> Callable[..., Rig]:
    return make_rig
