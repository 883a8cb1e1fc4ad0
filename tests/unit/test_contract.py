"""One source of truth: generated code, the key table of docs/reference/keys.md, the CLI and the package layout.
(Every verb's --help, each its own process: tests/bus/test_contract.py.)"""

from __future__ import annotations

import re
from pathlib import Path

from pickbus.bus.keys import KEYS, markdown_table
from pickbus.protogen import check

REPO = Path(__file__).resolve().parents[2]


def test_generated_code_is_fresh() -> None:
    assert check() == [], "generated code differs from proto/: run `make proto`"


def test_readme_key_table_matches_code() -> None:
    text = (REPO / "docs" / "reference" / "keys.md").read_text()
    inner = text.split("<!-- keys:begin -->")[1].split("<!-- keys:end -->")[0].strip()
    assert inner == markdown_table(), "docs/reference/keys.md key table is stale: run `pickbus docs`"
    assert len({k.name for k in KEYS}) == len(KEYS)


def test_readme_key_table_renders_every_row_with_the_header_cells() -> None:
    text = (REPO / "docs" / "reference" / "keys.md").read_text()
    inner = text.split("<!-- keys:begin -->")[1].split("<!-- keys:end -->")[0].strip().splitlines()
    cells = [len(re.split(r"(?<!\\)\|", line.strip().strip("|"))) for line in inner]
    assert len(inner) == len(KEYS) + 2 and cells[0] == 8
    assert [i for i, n in enumerate(cells) if n != cells[0]] == [], "rows whose cell count is not the header's"


def test_key_table_rates_are_numbers_on_a_time_basis() -> None:
    from pickbus.bus import keys

    for k in KEYS:
        assert (k.rate_hz is None) == (k.basis == ""), k.name
        assert k.rate_hz is None or (k.rate_hz > 0 and k.basis in keys.BASES), k.name
        assert (k.kind == "query") == bool(k.reply_type), k.name
    # the camera row states the world's camera rate (the sim renders at the world's)
    from pickbus.world.config import load_world

    assert keys.CAMERA_IMAGE.rate_hz == load_world().camera.rate_hz


def test_the_packages_are_the_checkout_folders() -> None:
    """pickbus, services and bridge import from this checkout's folders of those names (setup.py:
    no links, no remapping), not from a copy somewhere else."""
    import importlib

    for name in ("pickbus", "services", "bridge", "bridge.sim"):
        mod = importlib.import_module(name)
        assert Path(mod.__file__ or "").resolve().parent == REPO.joinpath(*name.split(".")), (name, mod.__file__)


def test_every_bench_exists() -> None:
    import importlib

    from pickbus.cli.bench import BENCHES

    for what, module in BENCHES.items():
        mod = importlib.import_module(module)
        assert callable(mod.run) and callable(mod.add_arguments), what
