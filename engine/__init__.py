"""Mien's numerical engine: landmark schemes, shape models, expression decomposition, warping.

Never imports Qt or :mod:`gui`. Landmark arrays are ``(n_points, 2)`` float64 in pixel ``(x, y)``,
origin at the top-left corner of the image.
"""

__version__ = "0.1.0"
