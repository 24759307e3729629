"""Whole jobs over photos and videos: animations, batches, face tracking, one photo through fit and render."""
