"""The docs site: the generated pages match the code, and `mkdocs build --strict` passes (every page in
the nav, every link and anchor resolved). Pure: in process, no services."""

from __future__ import annotations

import importlib.util
import logging
import os
from pathlib import Path

import pytest

from pickbus.cli import docs

REPO = Path(__file__).resolve().parents[2]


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


def test_mkdocs_build_strict(tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """`mkdocs build --strict` into a temp dir: any warning (a broken link or anchor, a page outside the
    nav, a missing page) aborts it."""
    for module, package in (("mkdocs", "mkdocs"), ("material", "mkdocs-material")):
        if importlib.util.find_spec(module) is None:
            why = f"{package} is not installed: `pip install -c constraints.txt -e '.[docs]'` (make setup installs it)"
            if os.environ.get("CI"):  # CI installs the docs extra: a missing package is a broken set-up, not a skip
                pytest.fail(why)
            pytest.skip(why)
    from mkdocs.commands.build import build
    from mkdocs.config import load_config
    from mkdocs.exceptions import Abort

    monkeypatch.setenv("NO_MKDOCS_2_WARNING", "1")  # Material's banner about MkDocs 2.0 (not a build warning)
    site = tmp_path / "site"
    caplog.set_level(logging.WARNING, logger="mkdocs")
    try:
        cfg = load_config(str(REPO / "mkdocs.yml"), strict=True, site_dir=str(site))
        build(cfg)
    except Abort as exc:
        warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
        pytest.fail(f"mkdocs build --strict: {exc}\n" + "\n".join(warnings))
    assert (site / "index.html").is_file() and (site / "reference" / "cli" / "index.html").is_file()
    assert "pickbus/&lt;cell&gt;/robot/&lt;arm&gt;/joint_state" in (site / "reference" / "keys" / "index.html").read_text()
