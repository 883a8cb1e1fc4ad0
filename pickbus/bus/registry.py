"""Message classes by full protobuf type name: every pickbus.v1 type and Foxglove's schemas."""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache

from google.protobuf import descriptor_pool, message_factory
from google.protobuf.message import Message

__all__ = ["message_class", "load_all"]


@lru_cache(maxsize=1)
def load_all() -> None:
    """Import every generated module so their types are in the default descriptor pool."""
    import foxglove_schemas_protobuf

    import pickbus.v1

    for pkg in (pickbus.v1, foxglove_schemas_protobuf):
        for mod in pkgutil.iter_modules(pkg.__path__):
            if mod.name.endswith("_pb2"):
                importlib.import_module(f"{pkg.__name__}.{mod.name}")


def message_class(full_name: str) -> type[Message] | None:
    """The class of ``full_name`` (e.g. ``pickbus.v1.JointState``), or None if unknown."""
    load_all()
    pool = descriptor_pool.Default()
    try:
        desc = pool.FindMessageTypeByName(full_name)
    except KeyError:
        return None
    return message_factory.GetMessageClass(desc)
