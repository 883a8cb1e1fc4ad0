"""The declared wiring of ``pickbus record`` (:mod:`.service`): the bus into MCAP files.

Job: say what the recorder reads (everything of the cell, none of it required), for ``pickbus graph
--check`` and the architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a
value, no bus). Output: :data:`WIRING` (the recorder publishes its status, implicit, and the gaps
of what it records: :mod:`.gaps`).
"""

from __future__ import annotations

from pickbus.bus import keys
from pickbus.bus.wiring import Wiring

WIRING = Wiring(outputs=(keys.RECORDING_GAP,), reads_all=True)
