"""The project's one exception tree.

It lives in ``drivers`` because that is the bottom layer: ``sim`` and ``robot_app`` may
import it, ``drivers`` imports neither of them. Library errors are wrapped with
``raise ... from err`` so the original stays visible.
"""


class RobotError(Exception):
    """Base class of every error this project raises on purpose."""


class DriverError(RobotError):
    """A device could not be used as asked."""


class ProtocolError(DriverError):
    """A line or byte sequence does not follow the device's protocol."""


class SensorTimeout(DriverError):
    """No complete frame arrived within the timeout."""


class SensorDisconnected(DriverError):
    """The sensor's port vanished (unplugged cable, closed device)."""


class BaseSensorsSilent(DriverError):
    """A drive base's own sensor stream (bumpers, wheel drops, cliff sensors) has gone
    silent: a bump or a cliff would go unseen. The command link may still work and the
    stream may come back; what to do meanwhile is the caller's policy."""


class EndOfStream(DriverError):
    """A finite source (a replayed log) has no more frames."""


class FrameLogError(RobotError):
    """A frame log or imported capture file is unreadable or malformed."""


class ConfigError(RobotError, ValueError):
    """A configuration file or value is wrong; the message names the file and key."""


class ModelError(RobotError, ValueError):
    """A detection model was used wrongly (unfitted, wrong input shape, bad values)."""


class ModelFileError(ModelError):
    """A saved model file is missing, truncated, tampered with or of another version."""


class SimError(RobotError):
    """The simulator was asked something it cannot do."""
