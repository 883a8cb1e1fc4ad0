"""What a pickbus recording's channels say about themselves: one channel per bus key and Zenoh
encoding, its MCAP message encoding, and the channel metadata the recorder writes and the player,
``pickbus inspect`` and ``pickbus mcap recover`` read.

Channel metadata: ``zenoh_encoding`` (the sample's encoding, e.g.
``application/protobuf;pickbus.v1.JointState``), ``derived`` (``true`` for the ``foxglove/...``
channels derived from the bus, never replayed, no sequence stats), and for the bus keys ``service``
(the key's service chunk) and ``latched`` (the key matches a latched glob: state, not a stream, so
the player re-serves its last value).

Inputs: a key and its Zenoh encoding (writing); an MCAP ``Channel`` and the file's schemas
(reading). Outputs: the message encoding and metadata of a new channel; the Zenoh encoding to
publish a recorded channel with, and whether it is derived or latched.
"""

from __future__ import annotations

import fnmatch
from typing import Mapping

from mcap.records import Channel, Schema

from pickbus.bus import keys
from pickbus.bus.wire import encoding_string
from pickbus.mcap.writer import PROTOBUF

__all__ = ["DEFAULT_LATCHED", "matches_any", "message_encoding", "channel_metadata",
           "zenoh_encoding", "is_derived", "is_latched"]

#: Keys whose last value is state, not a stream (the player re-serves them to late subscribers).
DEFAULT_LATCHED: tuple[str, ...] = (
    "pickbus/*/world/**",
    "pickbus/*/**/camera_info",
    "pickbus/*/**/intrinsics",
    "pickbus/*/**/config",
)


def matches_any(key: str, globs: tuple[str, ...]) -> bool:
    """True if ``key`` matches one of the shell-style ``globs`` (``*`` and ``**`` match any text)."""
    return any(fnmatch.fnmatchcase(key, g.replace("**", "*")) for g in globs)


def message_encoding(mime: str, schema_id: int) -> str:
    """The MCAP message encoding of a channel: ``protobuf`` with a schema, else the MIME type."""
    return PROTOBUF if schema_id else (mime or "")


def channel_metadata(key: str, encoding: str, derived: bool, latched: tuple[str, ...]) -> dict[str, str]:
    """The metadata of a new channel for ``key`` (see the module docstring); ``latched``: the globs."""
    meta = {"zenoh_encoding": encoding, "derived": "true" if derived else "false"}
    if not derived:
        p = keys.split_key(key)
        meta["service"] = p.service if p is not None else ""
        meta["latched"] = "true" if matches_any(key, latched) else "false"
    return meta


def zenoh_encoding(ch: Channel, schemas: Mapping[int, Schema]) -> str:
    """The encoding to publish a recorded channel with: the recorded one, else from its schema."""
    enc = ch.metadata.get("zenoh_encoding")
    if enc:
        return enc
    if ch.message_encoding == PROTOBUF and ch.schema_id in schemas:
        return encoding_string(schemas[ch.schema_id].name)
    return ch.message_encoding or "zenoh/bytes"


def is_derived(metadata: Mapping[str, str]) -> bool:
    """A channel derived by the recorder (``foxglove/...``), not recorded from the bus."""
    return metadata.get("derived") == "true"


def is_latched(metadata: Mapping[str, str]) -> bool:
    """A channel the recorder marked latched."""
    return metadata.get("latched") == "true"
