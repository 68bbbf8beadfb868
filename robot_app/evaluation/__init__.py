"""The paper's experiments: datasets, metrics, reports. May import drivers, sim and detection.

- ``datasets``: labelled datasets (a frame log + ``labels.jsonl``), lab JSON captures;
- ``simdata``: the paper's forward, top-down and cliff datasets rendered by the simulator;
- ``metrics``: AUROC, thresholds at a false-positive budget, detection rate by distance,
  cliff range, zone-column accuracy;
- ``study``: the experiments on a dataset (Tables I-III, the fitting-samples curve...);
- ``run``: ``evaluate(dataset)``, every experiment the labels allow;
- ``paper``: the paper's figures; ``tables``, ``report``, ``plots``: the report;
- ``pool``, ``progress``: a process pool and a progress bar for the commands.
"""
