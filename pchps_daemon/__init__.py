"""pchps: position controller for pump-controlled hydraulic presses."""

__version__ = "0.1.0"
