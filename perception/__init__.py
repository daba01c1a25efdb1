"""Perception for SafflowerPick: preprocessing, segmentation networks, picking points, metrics.

Never imports mujoco: it works the same on rendered clouds and on a user's reconstructed clouds.
"""
