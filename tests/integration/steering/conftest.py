"""The real-TORCS fixtures (installed simulator, no orphaned processes) of the TORCS tests."""

from tests.integration.torcs.conftest import (  # noqa: F401
    no_orphans,
    session_runs,
    torcs_cfg,
)
