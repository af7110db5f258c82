"""The analysis stage: metrics, the paper's claims, the baseline gate, the comparison of runs
and its text renderings (``text``)."""
