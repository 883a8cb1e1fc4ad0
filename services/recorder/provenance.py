"""Where a recording's software came from: the git revision for the ``pickbus`` metadata record."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pickbus

__all__ = ["git_revision"]


def git_revision(given: str = "") -> tuple[str, str]:
    """(revision, dirty) of the source tree pickbus runs from; ``given`` (the recorder's
    ``--git-revision``, ``PICKBUS_GIT_REVISION``) wins.
    ``unknown`` unless pickbus runs from a git checkout of its own (an installed wheel: its
    site-packages may lie inside some other repository, whose revision is not pickbus's)."""
    if given:
        return given, "unknown"
    root = Path(pickbus.__file__).resolve().parent.parent
    if not (root / "pyproject.toml").is_file() or not (root / ".git").exists():
        return "unknown", "unknown"
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=3).stdout.strip()
        if not rev:
            return "unknown", "unknown"
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=3).stdout.strip()
        return rev, "true" if st else "false"
    except (OSError, subprocess.SubprocessError):
        return "unknown", "unknown"
