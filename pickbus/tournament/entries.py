"""Tournament entries from the command line.

Input: strings ``[NAME=]builtin:POLICY`` (a pickbus strategy: :data:`BUILTINS`) or
``[NAME=]PATH`` (a course-style script, e.g. ``~/sol/labs/final/final.py``, or a folder holding
``labs/final/final.py``). Output: :class:`Entry` objects with unique names (the label, else
``builtin-POLICY`` / the repository folder's name), or :class:`EntryError` naming what is valid.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from pickbus.course.host import find_root
from pickbus.errors import ConfigError

__all__ = ["Entry", "EntryError", "BUILTINS", "parse_entry", "parse_entries"]

#: the built-in strategies an entry may name (services.strategy.policies)
BUILTINS = ("predictive", "periodic", "static")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}$")


class EntryError(ConfigError, ValueError):
    """A bad tournament setting (an entry, ``--seeds``, ``--format``): the message says what is wrong
    and what is valid. A :class:`~pickbus.errors.ConfigError` (the one error root) and a ValueError."""


@dataclass(frozen=True)
class Entry:
    """One contestant: ``kind`` builtin (``policy``) or course (``script`` inside ``root``)."""

    name: str
    kind: str
    policy: str = ""
    script: Path | None = None
    root: Path | None = None

    def describe(self) -> str:
        return f"builtin:{self.policy}" if self.kind == "builtin" else str(self.script)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "policy": self.policy,
                "script": str(self.script) if self.script else None, "root": str(self.root) if self.root else None}


def _script_of(path: Path) -> Path:
    if path.is_dir():
        for cand in (path / "labs" / "final" / "final.py", path / "final.py"):
            if cand.is_file():
                return cand
        raise EntryError(f"entry {path}: a folder without labs/final/final.py or final.py")
    if not path.is_file():
        raise EntryError(f"entry {path}: no such script (an entry is PATH/TO/final.py, a folder holding "
                         f"labs/final/final.py, or builtin:{{{','.join(BUILTINS)}}})")
    if path.suffix != ".py":
        raise EntryError(f"entry {path}: not a Python script")
    return path


def parse_entry(text: str) -> Entry:
    """One entry (see the module doc); EntryError when it is not one."""
    label, eq, spec = text.partition("=")
    if not eq or "/" in label or label.startswith("builtin:"):
        label, spec = "", text
    if label and not _NAME.match(label):
        raise EntryError(f"entry {text!r}: a NAME is letters, digits, '_', '-', '.' (at most 40)")
    if spec.startswith("builtin:"):
        policy = spec.split(":", 1)[1]
        if policy not in BUILTINS:
            raise EntryError(f"entry {text!r}: unknown built-in strategy {policy!r}; valid: "
                             + ", ".join(f"builtin:{b}" for b in BUILTINS))
        return Entry(label or f"builtin-{policy}", "builtin", policy=policy)
    if not spec:
        raise EntryError(f"entry {text!r}: empty")
    script = _script_of(Path(spec).expanduser()).resolve()
    root = find_root(script)
    name = label or re.sub(r"[^A-Za-z0-9_.-]", "_", root.name)[:40] or "entry"
    return Entry(name, "course", script=script, root=root)


def parse_entries(texts: Sequence[str]) -> list[Entry]:
    """Every entry, names made unique (``name-2``, ...); at least two."""
    out: list[Entry] = []
    seen: set[str] = set()
    for t in texts:
        e = parse_entry(t)
        name, n = e.name, 2
        while name in seen:
            name, n = f"{e.name}-{n}", n + 1
        seen.add(name)
        out.append(Entry(name, e.kind, e.policy, e.script, e.root))
    if len(out) < 2:
        raise EntryError(f"a tournament needs at least two entries (got {len(out)})")
    return out
