"""Shared fixtures of the steering unit tests: the real-data slices in tests/fixtures/torcs,
ingested once per session, and small helpers."""

from __future__ import annotations

from pathlib import Path

import pytest

from pernn.config import PROJECT_ROOT
from pernn.steering.config import IngestConfig, SourceConfig
from pernn.steering.ingest import ingest

FIXTURES = PROJECT_ROOT / "tests" / "fixtures" / "torcs"


def ingest_fixtures(root: Path = FIXTURES):
    return ingest(IngestConfig((SourceConfig(root),), workers=1), data_dir=None)


@pytest.fixture(scope="session")
def ingested():
    table, report = ingest_fixtures()
    return table, report


@pytest.fixture
def table(ingested):
    return ingested[0].copy()
