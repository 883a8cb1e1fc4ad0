"""The declared wiring of ``pickbus kinematics`` (:mod:`.service`): FK, Jacobian, IK and plans.

Job: say which key-table rows the kinematics service answers, for ``pickbus graph --check`` and the
architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus; the
service itself reads nothing but queries). Output: :data:`WIRING`.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(outputs=(K.FK, K.JACOBIAN, K.IK, K.PLAN))
