"""iRobot Create 2 over its Open Interface: ``protocol`` (bytes), ``device``, ``fake``."""
