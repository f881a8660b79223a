"""One exception tree for the product.

    PchpsError
    +-- ConfigError (ValueError)      a config file or parameter value that is not allowed
    +-- FrameError (ValueError)       a CAN frame that must not reach control (canbus.codec)
    +-- ProtocolError (ValueError)    a control-socket request that is malformed or not allowed
    +-- BusError (OSError)            the CAN interface could not be opened or went away

Faults of the press are *not* exceptions: they are data (core.supervisor.Fault).
"""


class PchpsError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(PchpsError, ValueError):
    """A config file or a parameter value is not allowed; the message names file, key, value and range."""


class ProtocolError(PchpsError, ValueError):
    """A control-socket request is malformed, too large, unknown or not allowed now."""


class BusError(PchpsError, OSError):
    """The CAN interface could not be opened, or it went away."""
