"""Bounds on the demand keys (``detection_demand``, ``camera_demand``): how many requesters a
receiver keeps per arm and how long a requester's name may be. A demand beyond them is refused
and counted by its receiver (perception: ``demand_refused``; the sim: ``camera_demand_refused``)."""

from __future__ import annotations

__all__ = ["MAX_REQUESTERS", "MAX_REQUESTER_CHARS"]

#: requesters a receiver keeps per arm; a new one beyond this is refused
MAX_REQUESTERS = 32
#: the longest requester name, characters
MAX_REQUESTER_CHARS = 128
