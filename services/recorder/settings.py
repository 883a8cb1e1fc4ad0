"""The recorder's and the player's settings (``pickbus record|play --help``; ``pickbus config record``).

Sizes in MB, wall durations in wall s, log-time durations in s of the recording's clock.
"""

from __future__ import annotations

import argparse
import dataclasses

from bridge.sim.lockstep import GRACE_S
from pickbus.mcap.channels import DEFAULT_LATCHED
from pickbus.settings import ServiceSettings, setting

__all__ = ["RecordSettings", "PlaySettings", "parse_rate"]


def parse_rate(text: str) -> float:
    """``"1"`` -> 1.0; ``"max"`` or ``"0"`` -> 0.0 (as fast as possible)."""
    if str(text).lower() in ("max", "inf", "0", "0.0"):
        return 0.0
    r = float(text)
    if r < 0:
        raise argparse.ArgumentTypeError("rate must be >= 0 (0 or 'max' = as fast as possible)")
    return r


@dataclasses.dataclass(frozen=True)
class RecordSettings(ServiceSettings):
    """What ``pickbus record`` records, with which metadata, on which clock, into which files."""

    output: str | None = setting(None, "MCAP file to create (never overwritten), or a folder (an existing one, or a "
                                 "path ending in /) where each start writes a new <cell>-<UTC time>[-N].mcap, so a "
                                 "restarted recorder never fails on its own output (default recordings/)",
                                 env="PICKBUS_RECORD_OUTPUT", short="-o", group="recording")
    keys: str | None = setting(None, "key expression to record (default pickbus/<cell>/**)", env="PICKBUS_RECORD_KEYS",
                               group="recording")
    exclude: tuple[str, ...] = setting((), "keys not to record (globs)", nargs="*", metavar="GLOB", group="recording")
    latched: tuple[str, ...] = setting(DEFAULT_LATCHED, "keys marked latched for the player", nargs="*",
                                       metavar="GLOB", group="recording")
    duration: float = setting(0.0, "stop after this many wall seconds (0 = until SIGTERM)", low=0.0, group="recording")
    world: str | None = setting(None, "world config YAML stored in the 'world' metadata record", env="PICKBUS_WORLD",
                                group="recording")
    seed: str = setting("", "match seed for the metadata", env="PICKBUS_SEED", group="recording")
    strategy: str = setting("", "strategy name for the metadata", env="PICKBUS_STRATEGY", group="recording")
    git_revision: str = setting("", "the source revision the metadata names (default: read from git when pickbus runs "
                                "from its checkout, else unknown)", env="PICKBUS_GIT_REVISION", group="recording")
    meta: tuple[str, ...] = setting((), "extra key=value pairs for the metadata", nargs="*", metavar="K=V",
                                    group="recording")
    time_source: str = setting("auto", "log-time clock. auto: hold samples until the bus clock appears, then sim "
                               "time; wall time if none within --clock-wait s (or once held samples fill a quarter "
                               "of the queue). sim: always wait for the clock. wall: wall clock",
                               env="PICKBUS_RECORD_TIME", choices=("auto", "sim", "wall"), group="recording")
    clock_wait: float = setting(30.0, "auto: wall seconds to wait for a bus clock before settling on wall time",
                                low=0.0, group="recording")
    clock_extrapolate_ms: float = setting(50.0, "max extrapolation of the sim clock between ticks (ms)", low=0.0,
                                          group="recording")
    compression: str = setting("zstd", "chunk compression", choices=("zstd", "lz4", "none"), group="file")
    zstd_level: int = setting(1, "zstd level (1 = fast: noisy 800x448 images at 60 Hz need > 60 MB/s on one core)",
                              low=1, high=22, group="file")
    chunk_mb: float = setting(4.0, "uncompressed chunk size (MB)", low=0.001, group="file")
    chunk_s: float = setting(1.0, "close a chunk after this many wall seconds (bounds what SIGKILL loses)", low=0.0,
                             group="file")
    split_mb: float = setting(0.0, "rotate to a new file after this many MB (0 = off)", low=0.0, group="file")
    split_s: float = setting(0.0, "rotate to a new file after this many seconds of log time (0 = off)", low=0.0,
                             group="file")
    queue_mb: float = setting(1024.0, "byte budget of the receive queue (MB)", env="PICKBUS_RECORD_QUEUE_MB",
                              low=1.0, group="file")
    block_s: float = setting(2.0, "how long a full queue holds back the bus before a sample is dropped", low=0.0,
                             group="file")
    no_foxglove: bool = setting(False, "do not add derived foxglove.* channels", group="foxglove (derived channels)")
    fg_images: str = setting("jpeg", "derived image encoding", choices=("jpeg", "png", "raw", "off"),
                             group="foxglove (derived channels)")
    fg_jpeg_quality: int = setting(80, "derived JPEG quality", low=1, high=100, group="foxglove (derived channels)")
    fg_image_hz: float = setting(0.0, "derived image rate per camera (0 = every image)", low=0.0,
                                 group="foxglove (derived channels)")
    fg_tf_hz: float = setting(50.0, "arm link frames rate per arm (0 = every state)", low=0.0,
                              group="foxglove (derived channels)")


@dataclasses.dataclass(frozen=True)
class PlaySettings(ServiceSettings):
    """What ``pickbus play`` replays from ``file``, how fast, onto which cell (``cell``: the recorded one
    when not given)."""

    file: str = setting("", "the MCAP recording", positional=True)
    rate: float = setting(1.0, "speed factor of the recorded timing (0 or 'max' = as fast as possible)",
                          parse=parse_rate)
    loop: bool = setting(False, "start again at the end, until stopped")
    topics: tuple[str, ...] = setting((), "only these keys (globs)", nargs="+", metavar="GLOB")
    start: float = setting(0.0, "start S seconds after the first message", low=0.0)
    end: float | None = setting(None, "end E seconds after the first message", low=0.0)
    clock: bool = setting(False, "publish the bus clock from the recording")
    clock_hz: float = setting(100.0, "rate of a synthesised clock (no clock channel)", low=0.001)
    replace: tuple[str, ...] = setting((), "do not replay the keys of these services (pickbus/<cell>/<service>/... "
                                       "and pickbus/<cell>/<service>-<instance>/...)", nargs="+", metavar="SERVICE")
    latched: tuple[str, ...] = setting(DEFAULT_LATCHED, "keys treated as latched, besides those the recorder marked",
                                       nargs="*", metavar="GLOB")
    latch_period: float = setting(1.0, "re-publish latched keys every S wall seconds (0 = never; queries still "
                                  "answered)", low=0.0)
    delay: float = setting(0.5, "seconds between declaring the publishers and the first message", low=0.0)
    no_progress: bool = setting(False, "no progress bar / progress log lines")
    progress_bar: bool = setting(False, "draw the bar even if stderr is not a terminal")
    realtime: bool = setting(False, "publish from a SCHED_FIFO thread (needs CAP_SYS_NICE; tighter timing on a busy "
                             "machine)")
    lease: bool = setting(True, "play arm commands exactly as recorded, with the recorded lease (default: take each "
                          "commanded arm's lease as the player and put it in every command played)", flag="--no-lease")
    drain: float = setting(5.0, "at the end, wall seconds to wait for the bridge's answers before releasing the lease",
                           low=0.0)
    follow_clock: bool = setting(False, "time the replay on the live bus clock (a sim's) instead of the wall clock")
    after_arrivals: bool = setting(False, "hold each arm motion the recorded client sent after its previous motion "
                                   "ended until that motion has ended on the live bridge, then keep the recorded "
                                   "delay (a slower arm gets no motion early)")
    arrival_timeout: float = setting(30.0, "under --after-arrivals, wall seconds a motion waits for its predecessor's "
                                     "end at most", low=0.001)
    lockstep: tuple[str, ...] = setting((), "coordinate lockstep time for these services (run with PICKBUS_CLOCK="
                                        "lockstep and their names in PICKBUS_LOCKSTEP_PARTICIPANTS): bus time is "
                                        "the recording's, each message waits until they are done with it; "
                                        "--rate does not apply", nargs="+", metavar="SERVICE")
    lockstep_grace: float = setting(GRACE_S, "under --lockstep, wall s a silent participant holds the replay before "
                                    "it is dropped", low=0.001)
    json: bool = setting(False, "print a JSON summary of the replay at the end")
    dry_run: bool = setting(False, "print what would be replayed and exit")
