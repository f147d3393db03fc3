"""Exceptions raised by teleskill. Every message says what went wrong and what to do next."""


class TeleskillError(Exception):
    """Base class of every error teleskill raises on purpose."""


class ConfigError(TeleskillError):
    """A configuration file or override is malformed or names an unknown field."""


class ConnectionLostError(TeleskillError):
    """A device or robot connection failed or dropped. The robot has been told to stop."""


class SafetyStop(TeleskillError):
    """A safety check stopped the robot (joint limits, collision, stale command, ...)."""


class DataError(TeleskillError):
    """A dataset file or catalog is missing, truncated or corrupt. The message names the file."""


class CheckpointError(TeleskillError):
    """A checkpoint does not exist, does not match its config, or has been tampered with."""


class WorkerLostError(TeleskillError):
    """A parallel worker process (or its node) died more often than an item may be retried."""
