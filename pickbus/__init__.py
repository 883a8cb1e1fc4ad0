"""pickbus: message-bus middleware for a Franka Emika Panda pick-and-place cell.

The core library: bus (typed Zenoh sessions, keys, clock), world config, errors, service base.
Services live in :mod:`services`, robot bridges in :mod:`bridge`.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
