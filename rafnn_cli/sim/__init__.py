"""The simulation stage: plain specs (``specs``, no numba), the arm's dynamics (``arm``) and the
closed-loop kernels (``loop``)."""
