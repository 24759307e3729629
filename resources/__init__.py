"""Data shipped with Mien: landmark schemes, trained default models, sample photos."""

from importlib.resources import files
from pathlib import Path


def path(*parts: str) -> Path:
    """Return the filesystem path of a bundled resource."""
    return Path(str(files(__name__).joinpath(*parts)))
