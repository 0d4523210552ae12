"""Loaded before any test module is collected: pernn first, so that numpy and torch load with
its pinned numerics (pernn.numerics) in the test process too, whichever module imports them."""

import pernn  # noqa: F401
