"""Mien's PySide6 application: dataset browser, guided labelling, inspection and synthesis views (thin over the engine)."""
