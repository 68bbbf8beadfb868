"""The paper's experiments: datasets, metrics, reports. May import drivers, sim and detection."""
