"""Re-export of the project's exception tree (defined in ``drivers.errors``)."""

from drivers.errors import (
    ConfigError,
    DriverError,
    EndOfStream,
    FrameLogError,
    ModelError,
    ModelFileError,
    ProtocolError,
    RobotError,
    SensorDisconnected,
    SensorTimeout,
    SimError,
)

__all__ = [
    "ConfigError",
    "DriverError",
    "EndOfStream",
    "FrameLogError",
    "ModelError",
    "ModelFileError",
    "ProtocolError",
    "RobotError",
    "SensorDisconnected",
    "SensorTimeout",
    "SimError",
]
