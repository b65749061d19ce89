"""Small-array helpers for the per-step hot path.

At one world the core's arrays hold tens of elements, so a step costs what its numpy calls
cost, not what their arithmetic costs; these helpers avoid the Python layers of the
convenience methods.
"""

from __future__ import annotations

import numbers

import numpy as np


def axis_mean(x: np.ndarray, axis: int) -> np.ndarray:
    """Mean over one axis; ``np.add.reduce`` skips the ~2 us of Python in ``ndarray.mean``."""
    return np.add.reduce(x, axis=axis) * (1.0 / x.shape[axis])


def real_array(values: object, name: str = "values") -> np.ndarray:
    """`values` as a float64 array, refusing what is not a real number.

    ``np.asarray(x, dtype=float)`` would parse numeric strings ("0.5"), drop the imaginary part
    of complex numbers and read booleans as 0 and 1 (a mask handed over by mistake); all three
    are a TypeError here. Integers are accepted.
    """
    array = np.asarray(values)
    kind = array.dtype.kind
    if kind == "O" and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in array.flat):
        kind = "f"  # an object array of Python numbers
    if kind not in "iuf":
        example = next(iter(array.flat), None) if array.size else None
        raise TypeError(f"{name}: got {array.dtype} values (such as {example!r}); expected real numbers "
                        "(numeric strings, complex numbers and booleans are refused)")
    return array.astype(np.float64, copy=False)
