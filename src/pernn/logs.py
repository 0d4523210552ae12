"""Logging set-up shared by the CLI and the stage scripts."""

from __future__ import annotations

import logging
import os


def setup_logging(level: str | int | None = None) -> None:
    """Configure the root logger once: ``LEVEL name: message`` on stderr.

    The level comes from the argument, else ``$PERNN_LOG_LEVEL``, else INFO."""
    level = level or os.environ.get("PERNN_LOG_LEVEL", "INFO")
    root = logging.getLogger()
    if getattr(setup_logging, "_done", False):
        root.setLevel(level)
        return
    handler = logging.StreamHandler()
    handler.setFormatter(
        logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    )
    root.addHandler(handler)
    root.setLevel(level)
    for noisy in ("great_expectations", "alembic", "urllib3", "matplotlib", "numexpr"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    setup_logging._done = True  # type: ignore[attr-defined]
