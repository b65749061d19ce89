"""Small-array helpers for the per-step hot path.

At one world the core's arrays hold tens of elements, so a step costs what its numpy calls
cost, not what their arithmetic costs; these helpers avoid the Python layers of the
convenience methods.
"""

from __future__ import annotations

import numpy as np


def axis_mean(x: np.ndarray, axis: int) -> np.ndarray:
    """Mean over one axis; ``np.add.reduce`` skips the ~2 us of Python in ``ndarray.mean``."""
    return np.add.reduce(x, axis=axis) * (1.0 / x.shape[axis])
