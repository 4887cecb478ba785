"""Shared fixtures and options."""

from __future__ import annotations

import pytest
from click.testing import CliRunner


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="rewrite the golden files in tests/golden/ from the current code instead of comparing")


@pytest.fixture
def regen_golden(request) -> bool:
    return bool(request.config.getoption("--regen-golden"))


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()
