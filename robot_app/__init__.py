"""The robot application: detection, policy, calibration, the runner, views, evaluation.

``robot_app`` may import ``drivers`` and ``sim``; neither imports it.
"""

__version__ = "0.1.0"
