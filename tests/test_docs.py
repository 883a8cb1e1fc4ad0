"""The docs site: the generated pages match the code. Pure: in process, no services."""

from __future__ import annotations

from pathlib import Path

import pytest

from pickbus.cli import docs

REPO = Path(__file__).resolve().parent.parent


def test_generated_pages_are_current() -> None:
    assert docs.stale(REPO) == [], "generated docs pages differ from the code: run `pickbus docs` (or `make docs`)"


def test_cli_page_has_every_verb_and_bench() -> None:
    from pickbus.cli.bench import BENCHES
    from pickbus.cli.main import VERBS

    page = docs.cli_page()
    for verb in VERBS:
        assert f"\n## pickbus {verb}\n" in page and f"usage: pickbus {verb}" in page, verb
    for what in BENCHES:
        assert f"\n### pickbus bench {what}\n" in page and f"usage: pickbus bench {what}" in page, what
    assert "\n### pickbus course run\n" in page and "\n### pickbus mcap recover\n" in page


def test_cli_page_ignores_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """Defaults taken from PICKBUS_* variables show the code's value, not this shell's."""
    baseline = docs.cli_page()
    monkeypatch.setenv("PICKBUS_CELL", "not-the-default-cell")
    monkeypatch.setenv("PICKBUS_LISTEN", "tcp/10.9.8.7:1")
    monkeypatch.setenv("COLUMNS", "40")
    page = docs.cli_page()
    assert page == baseline and "not-the-default-cell" not in page

