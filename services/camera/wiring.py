"""The declared wiring of ``pickbus camera`` (:mod:`.service`), a real eye-in-hand camera.

Job: say which key-table rows the camera makes, for ``pickbus graph --check`` and the architecture
graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus; the camera reads a
video source, not the bus). Output: :data:`WIRING`; ``<arm>`` is the instance's arm.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(outputs=(K.CAMERA_IMAGE,))
