"""Perception: camera model, segmentation, 6-DoF pose estimation and tracking from RGB-D."""
