"""The server's error tree: what the robot's side reports, whatever backend it came from.

:class:`RobotError` is the root the command line catches: a source string naming no backend,
or an option or value its backend does not take (:class:`SourceSpecError`), a source's own
setting that is wrong (:class:`SourceSetupError`: a scene, a calibration file, the stereo
scan's settings) and a device that cannot be opened, read or commanded
(:class:`DeviceError`). :mod:`server.wiring` translates the backends' own
errors into this tree while it opens the sources.
"""


class RobotError(Exception):
    """The robot's side cannot do what was asked; the message is one line naming why."""


class DeviceError(RobotError):
    """A sensor or drive could not be opened, read or commanded."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer in time; the message names the command."""


class SourceSpecError(RobotError, ValueError):
    """A source string such as ``sim:corridor?seed=5`` that names no known backend, or
    gives an option its backend does not take or a value its setting does not allow."""


class SourceSetupError(RobotError, ValueError):
    """A source's own setting is wrong: its scene, calibration file or scan settings."""
