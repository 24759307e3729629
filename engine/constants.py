"""Constants and defaults of the engine, stated once."""

from typing import Final

BASE_EXPRESSIONS: Final = ("happy", "sad", "angry", "fear", "disgust", "surprise")
INTENSITIES: Final = ("moderate", "extreme")
NEUTRAL: Final = "neutral"
#: The 13 expression ids, in tensor order: neutral, then each base expression moderate and extreme.
EXPRESSIONS: Final = (NEUTRAL,) + tuple(f"{b}-{i}" for b in BASE_EXPRESSIONS for i in INTENSITIES)
N_EXPRESSIONS: Final = len(EXPRESSIONS)

#: Strength of each intensity on the Lagrange interpolation axis.
STRENGTH_OF: Final = {"neutral": 0.0, "moderate": 0.5, "extreme": 1.0}
MAX_STRENGTH: Final = 1.5
#: How a target shape is made: keep the observed shape and move it (default), or rebuild it from the HOSVD (paper).
SYNTHESIS_MODES: Final = ("transfer", "paper")

DEFAULT_SCHEME: Final = "face78"
PDM_VARIANCE_KEPT: Final = 0.98
PDM_CLAMP_SIGMAS: Final = 3.0

#: Largest image we agree to decode, in pixels (guards against decompression bombs).
MAX_IMAGE_PIXELS: Final = 200_000_000
#: Largest image file we agree to read (an uncompressed 8-bit RGB image of MAX_IMAGE_PIXELS is 600 MB).
MAX_IMAGE_FILE_BYTES: Final = 1 << 30

MODEL_FORMAT_VERSION: Final = 1
