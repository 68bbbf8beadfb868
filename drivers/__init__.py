"""Hardware and its stand-ins: the TMF8820 sensor, the drive base, frame logs, replay.

Nothing here knows about robots' decisions: this package imports neither ``sim`` nor
``robot_app``. It holds the project's exception tree (``drivers.errors``) because it is
the bottom layer that every other package may import.
"""
