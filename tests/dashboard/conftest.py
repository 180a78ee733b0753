"""A real browser for the dashboard's tests: headless Chromium (Debian ``chromium`` and
``chromium-driver``) driven with selenium (service.dashboard.browser); the tests skip, saying
why, only when Chromium is absent."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from service.dashboard.browser import chromium_missing, headless_chromium


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """A headless Chromium window of 1400 x 1000 px, its console log kept."""
    missing = chromium_missing()
    if missing:
        pytest.skip(missing)
    driver = headless_chromium()
    try:
        yield driver
    finally:
        driver.quit()
