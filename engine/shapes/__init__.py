"""Landmark shapes: schemes, annotation formats, datasets, Procrustes alignment and the point distribution model."""
