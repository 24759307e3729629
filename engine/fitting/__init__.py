"""Fitting landmarks to photos: face detection, the Active Shape Model (model, training, fitters), confidence and
evaluation."""
