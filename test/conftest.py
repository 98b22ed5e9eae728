"""Shared test fixtures: repository paths and the paper scenarios."""

from __future__ import annotations

from pathlib import Path

import pytest

from amphi_formation.scenario import Scenario, load_scenario

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"


@pytest.fixture(scope="session")
def paper_fig8() -> Scenario:
    return load_scenario(CONFIG / "paper_fig8.yaml")


@pytest.fixture(scope="session")
def paper_tuned() -> Scenario:
    return load_scenario(CONFIG / "paper_tuned.yaml")
