"""The real-TORCS fixtures (installed simulator, no orphaned processes) of the TORCS tests."""

from tests.integration.torcs.conftest import no_orphans, torcs_cfg  # noqa: F401
