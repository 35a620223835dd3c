"""Geometry helpers shared by the engine tests."""
import numpy as np


def add_box_of_planes(sim, lower, upper, top=False):
    """Planes on the faces of the box [lower, upper] facing inwards (floor and four sides, optionally a lid)."""
    for axis in range(3):
        for side, corner in ((1.0, lower), (-1.0, upper)):
            if axis == 2 and side < 0 and not top:
                continue
            normal = np.zeros(3)
            normal[axis] = side
            sim.add_plane(corner, normal)
