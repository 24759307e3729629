"""Files from outside and to disk: image and model I/O with limits, atomic writes, photo metadata."""
