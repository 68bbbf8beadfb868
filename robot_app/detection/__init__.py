"""The paper's detection method: pre-processing, the surface model, baselines, range<->bins.

Pure computation: imports numpy, scipy and scikit-learn, and ``drivers.errors`` for the
exception tree; no I/O module, no clock. See ``SurfaceModel`` for the entry point.
"""
