"""pickbus: message-bus middleware for a Franka Emika Panda pick-and-place cell.

The core library: bus (typed Zenoh sessions, keys, clock), world config, errors, service base.
Services live in :mod:`services`, robot bridges in :mod:`bridge`.
"""

from pickbus import numerics as _numerics

_numerics.pin()   # before numpy is imported: the same kernels, so the same matches, on every CPU

__version__ = "0.1.0"

__all__ = ["__version__"]
