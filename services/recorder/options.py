"""What a recording is asked to be: :class:`RecorderOptions` (built from the flags by
:func:`services.recorder.service.options_from_args`) and the names of rotated files
(:func:`split_path`). Input: the settings; output: the options the recorder runs on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pickbus.mcap.channels import DEFAULT_LATCHED

__all__ = ["RecorderOptions", "split_path"]


def split_path(base: Path, index: int, rotating: bool) -> Path:
    """The path of file number ``index``: ``base`` itself, or ``<stem>_<NNN><suffix>`` when rotating."""
    if not rotating:
        return base
    return base.with_name(f"{base.stem}_{index:03d}{base.suffix or '.mcap'}")


@dataclass
class RecorderOptions:
    """Everything the recorder needs (built from flags by :func:`services.recorder.service.options_from_args`)."""

    output: Path
    cell: str = "default"
    key_expr: str = ""
    exclude: tuple[str, ...] = ()
    latched: tuple[str, ...] = DEFAULT_LATCHED
    git_revision: str = ""          # the revision the metadata names ("" = read it from git)
    chunk_size: int = 4 * 1024 * 1024
    chunk_interval_s: float = 1.0
    compression: str = "zstd"
    level: int = 1
    queue_bytes: int = 1024 * 1024 * 1024
    block_s: float = 2.0
    split_bytes: int = 0
    split_s: float = 0.0
    foxglove: bool = True
    image_format: str = "jpeg"
    jpeg_quality: int = 80
    image_hz: float = 0.0
    tf_hz: float = 50.0
    world_path: Path | None = None
    seed: str = ""
    strategy: str = ""
    time_source: str = "auto"
    clock_wait_s: float = 30.0
    extra_metadata: dict[str, str] = field(default_factory=dict)
    make_dirs: bool = True
