"""``pickbus bench report``: the tables of the benchmark results kept in ``bench/*.json``, as Markdown.

A result file is what a benchmark printed as its last line (``pickbus bench <what> --json >
bench/<name>.json``, one object). The report renders every file the same way, with no per-bench
code: a file's scalar figures form one ``figure | value`` table; a list of objects (runs, scenarios,
matches) becomes a table with a column per scalar field; a nested object is a section of its own
(to :data:`MAX_DEPTH`). Long lists and wide rows are cut, saying so. ``pickbus docs`` writes the
report as ``docs/reference/bench-results.md`` and ``tests/unit/test_docs.py`` fails when the page
is stale, so the tables always come from the files and are never typed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["report", "render_file", "MAX_DEPTH", "MAX_ROWS", "MAX_COLUMNS"]

HELP = "Render the benchmark results kept in bench/*.json as Markdown tables (what the docs show)."

#: sections below a file's top level rendered (deeper objects are summarised in one cell)
MAX_DEPTH = 3
#: rows of a list-of-objects table, and columns of any table
MAX_ROWS = 40
MAX_COLUMNS = 12
_CELL = 60


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dir", default="bench", help="the folder of result files (default bench/)")


def run(args: argparse.Namespace) -> int:
    print(report(Path(args.dir)), end="")
    return 0


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _cell(v: Any) -> str:
    if isinstance(v, float):
        text = f"{v:.4g}" if abs(v) < 1e4 else f"{v:,.1f}"
    elif isinstance(v, (dict, list)):
        text = f"({len(v)} {'fields' if isinstance(v, dict) else 'items'})"
    else:
        text = json.dumps(v) if isinstance(v, bool) or v is None else str(v)
    text = text.replace("|", "\\|").replace("\n", " ")
    return text if len(text) <= _CELL else text[: _CELL - 1] + "…"


def _figures(obj: dict[str, Any]) -> list[str]:
    rows = [(k, v) for k, v in obj.items() if _scalar(v) or (isinstance(v, list) and all(map(_scalar, v)))]
    if not rows:
        return []
    out = ["| figure | value |", "|---|---|"]
    out += [f"| `{k}` | {_cell(v if _scalar(v) else ', '.join(map(str, v)))} |" for k, v in rows]
    return out + [""]


def _table(items: list[dict[str, Any]]) -> list[str]:
    cols: list[str] = []
    for it in items:
        cols += [k for k, v in it.items() if _scalar(v) and k not in cols]
    cut_cols = len(cols) > MAX_COLUMNS
    cols = cols[:MAX_COLUMNS]
    if not cols:
        return [f"({len(items)} entries without scalar fields)", ""]
    out = ["| " + " | ".join(f"`{c}`" for c in cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(_cell(it.get(c, "")) for c in cols) + " |" for it in items[:MAX_ROWS]]
    notes = []
    if len(items) > MAX_ROWS:
        notes.append(f"{len(items) - MAX_ROWS} more rows in the file")
    if cut_cols:
        notes.append(f"the first {MAX_COLUMNS} columns")
    return out + ([f"({'; '.join(notes)})"] if notes else []) + [""]


def _section(title: str, obj: Any, depth: int) -> list[str]:
    head = "#" * min(6, depth + 2) + f" {title}"
    if isinstance(obj, list) and obj and all(isinstance(x, dict) for x in obj):
        return [head, "", *_table(obj)]
    if not isinstance(obj, dict):
        return []
    out = [head, "", *_figures(obj)]
    for k, v in obj.items():
        if isinstance(v, dict) or (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
            if depth < MAX_DEPTH:
                out += _section(f"{title} / {k}", v, depth + 1)
    return out


def render_file(path: Path) -> list[str]:
    """The Markdown of one result file (a section titled by its name)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return [f"## {path.stem}", "", f"(not readable as JSON: {exc})", ""]
    return _section(path.stem, data, 0)


def report(folder: Path) -> str:
    """The whole report of ``folder``'s ``*.json`` files, in name order."""
    files = sorted(folder.glob("*.json"))
    out = ["# Benchmark results", "",
           f"The result files in `{folder.name}/` ({len(files)}), as `pickbus bench <what> --json` printed them; "
           "the narrative of each run (machine, load, what changed) is in [Results](../results.md).", ""]
    for p in files:
        out += render_file(p)
    return "\n".join(out).rstrip() + "\n"
