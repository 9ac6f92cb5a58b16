"""Small mathematical building blocks: rotations, angle wrapping, safe expressions."""

from shoal.math.rotation import rotation, rotation_dot, wrap_angle

__all__ = ["rotation", "rotation_dot", "wrap_angle"]
