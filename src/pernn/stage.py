"""Shared plumbing for the thin stage scripts in ``pipelines/`` and the ``pernn`` CLI."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from typing import ParamSpec, TypeVar

from pernn.errors import PernnError
from pernn.logs import setup_logging

P = ParamSpec("P")
R = TypeVar("R")

log = logging.getLogger("pernn")


def stage(func: Callable[P, R]) -> Callable[P, R]:
    """Run ``func`` with logging set up; a :class:`PernnError` (bad input, bad config, missing
    simulator) is printed as one clear line and exits with status 1, without a traceback."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        setup_logging()
        try:
            return func(*args, **kwargs)
        except PernnError as exc:
            print(f"error: {exc}", file=sys.stderr)  # one line, no traceback, no log prefix
            raise SystemExit(1) from None

    return wrapper
