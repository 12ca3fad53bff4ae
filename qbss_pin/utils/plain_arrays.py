"""Whether an array is what a compiled kernel takes as it is, without a copy.

The fast paths hand their arguments to Numba kernels that expect C-contiguous float64
arrays; anything else (a list, another dtype, a strided view, a subclass of ndarray) is
converted first or sent to the Python path, and the check itself must cost less than the
conversion it saves.
"""

from __future__ import annotations

import numpy as np


def plain_float64(a: object, shape: tuple[int, ...] | None = None) -> bool:
    """True when ``a`` is a C-contiguous float64 ``numpy.ndarray`` (of ``shape`` if given).

    Examples:
        >>> import numpy as np
        >>> plain_float64(np.zeros(3)), plain_float64(np.zeros(3), (3,))
        (True, True)
        >>> plain_float64(np.zeros(3), (4,)), plain_float64(np.zeros((3, 2)).T)
        (False, False)
        >>> plain_float64([0.0]), plain_float64(np.zeros(3, dtype=np.float32))
        (False, False)
    """
    return (
        type(a) is np.ndarray
        and a.dtype == np.float64
        and a.flags.c_contiguous
        and (shape is None or a.shape == shape)
    )
