"""Errors of the device side: sources that fail, time out or are not available."""


class DeviceError(Exception):
    """A sensor or drive could not be opened, read or commanded."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer in time; the message names the command."""


class SourceSpecError(ValueError):
    """A source string such as ``lms200:/dev/ttyUSB0`` that names no known backend."""
