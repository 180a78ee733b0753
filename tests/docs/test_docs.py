"""The documentation is reference: current facts, links that resolve, a changelog."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.docs.conftest import ROOT

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SUBJECTS = ("sources-and-devices", "configuration", "bus-and-ros2", "tracking", "control",
            "deployment", "experiments", "performance", "robustness")
HISTORY = re.compile(r"[a-z]+th session|helper|before (this|the) change|used to be", re.I)
LINK = re.compile(r"\]\(([\w./-]+)(?:#[^)]*)?\)")  # markdown links to files


def test_one_page_per_subject() -> None:
    for subject in SUBJECTS:
        assert (ROOT / "docs" / f"{subject}.md").is_file(), subject


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_a_page_tells_no_history(page: Path) -> None:
    found = [line for line in page.read_text(encoding="utf-8").splitlines()
             if HISTORY.search(line)]
    assert not found, found


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page: Path) -> None:
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if "://" in target:
            continue
        assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_the_changelog_has_an_unreleased_section() -> None:
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert "## [Unreleased]" in text
    assert re.search(r"^## \[\d+\.\d+\.\d+\]", text, re.M)
