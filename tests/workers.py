"""Under `-n` (pytest-xdist), each worker takes its share of the cores for the math libraries
(torch, OpenBLAS, OpenCV), so that the workers on two cores do not each run a thread per core.
Imported by conftest.py before anything imports numpy, cv2 or torch."""

from __future__ import annotations

import os

if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    THREADS = max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, str(THREADS))
    import cv2

    cv2.setNumThreads(THREADS)
