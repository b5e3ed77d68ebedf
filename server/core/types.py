"""Array types shared by every package."""

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""A float64 array (shapes and units are given where it is used)."""
