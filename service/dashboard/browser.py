"""A headless Chromium driven with selenium, to open the dashboard as a person would: the
browser tests and ``aural-servo bench dashboard``. Debian ``chromium`` and
``chromium-driver``; selenium from PyPI (the ``test`` extra), imported when used. Nothing is
downloaded: the driver is the installed one."""

from __future__ import annotations

import ctypes
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from service.errors import ConfigError

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
         "--enable-precise-memory-info")
PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23  # linux/prctl.h, linux/capability.h


def chromium_missing() -> str | None:
    """Why a headless Chromium cannot start here (None: it can)."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if not Path(path).is_file():
            return f"{path} is not installed (apt-get install chromium chromium-driver)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install selenium)"
    return None


def _as_a_user_would(nice: int) -> Callable[[], None]:
    """What the driver's child runs before it starts: niceness ``nice``, and no CAP_SYS_NICE
    for it or anything it starts. Chromium run by root raises its browser and GPU processes
    to nice -8 (above the service); a user's browser cannot, and neither can this one. The C
    function is found here, before the fork (the child of a threaded process loads nothing)."""
    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def in_child() -> None:
        os.nice(nice)
        prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0)

    return in_child


def headless_chromium(width: int = 1400, height: int = 1000, nice: int | None = None) -> Any:
    """A selenium WebDriver of a headless Chromium window of ``width`` x ``height`` px [px],
    its console kept (``driver.get_log("browser")``) and ``performance.memory`` precise.
    ``nice`` (None: as started): the driver and every Chromium process under it at that
    niceness, unable to raise their priority (``_as_a_user_would``). ConfigError when
    Chromium, its driver or selenium is missing; ``quit()`` it when done."""
    missing = chromium_missing()
    if missing:
        raise ConfigError(missing)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in (*FLAGS, f"--window-size={width},{height}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    popen_kw = {} if nice is None else {"preexec_fn": _as_a_user_would(nice)}
    return webdriver.Chrome(service=Service(CHROMEDRIVER, popen_kw=popen_kw), options=options)
