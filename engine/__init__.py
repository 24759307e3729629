"""Mien's numerical engine: landmark schemes, shape models, expression decomposition, warping.

Never imports Qt or :mod:`gui`. Landmark arrays are ``(n_points, 2)`` float64 in pixel ``(x, y)``,
origin at the top-left corner of the image.
"""

import os as _os

# The engine's linear algebra is many small solves (RBF warps ~120², PDM fits); multi-threaded OpenBLAS makes each
# 10–100× slower on a busy 2-core machine (1 MP preview warp: 60–195 ms threaded vs 6–14 ms single-threaded).
# Set before numpy is first imported; an explicit environment setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

# OpenCV's own decoders refuse images over this many pixels (its default, 2^30, lets a 35-byte GIF declaring
# 32000×32000 allocate 8 GB): the second line of defence behind the header check in engine.files.imageio. Read once,
# when OpenCV loads, so it is set here, before any engine module imports cv2.
from engine.constants import MAX_IMAGE_PIXELS as _MAX_PIXELS  # noqa: E402

_os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(_MAX_PIXELS))

__version__ = "0.1.0"
