"""Benchmarks run by ``mien bench`` (engine side)."""
