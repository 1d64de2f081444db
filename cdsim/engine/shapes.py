"""Geometry of the two body shapes: disks and regular polygons.

Contract: bodies are 2D with unit thickness, so mass = density x area and the
moment of inertia is about the centre, per unit thickness. A regular polygon
is given by its number of sides n, its circumscribed radius R and its angle a;
vertex k sits at x + R (cos(a + 2 pi k / n), sin(a + 2 pi k / n)) and edge k
joins vertex k to vertex k + 1 (counter-clockwise).
"""

from __future__ import annotations

import math

import numpy as np

from . import jit
from .codes import SHAPE_DISK, SHAPE_NAMES, SHAPE_POLYGON

__all__ = ["SHAPE_DISK", "SHAPE_NAMES", "SHAPE_POLYGON"]


def disk_area(radius: float) -> float:
    """Area pi R^2."""
    return math.pi * radius * radius


def disk_inertia(mass: float, radius: float) -> float:
    """Polar moment of a uniform disk: m R^2 / 2."""
    return 0.5 * mass * radius * radius


def polygon_area(sides: int, radius: float) -> float:
    """Area of a regular n-gon of circumradius R: (n/2) R^2 sin(2 pi / n)."""
    return 0.5 * sides * radius * radius * math.sin(2.0 * math.pi / sides)


def polygon_inertia(mass: float, sides: int, radius: float) -> float:
    """Polar moment of a uniform regular n-gon about its centre.

    I = (m R^2 / 6) (1 + 2 cos^2(pi / n)); n = 4 gives m s^2 / 6 for side s,
    n -> infinity gives the disk's m R^2 / 2.
    """
    c = math.cos(math.pi / sides)
    return mass * radius * radius * (1.0 + 2.0 * c * c) / 6.0


def polygon_inradius(sides: int, radius: float) -> float:
    """Apothem (inscribed radius) R cos(pi / n)."""
    return radius * math.cos(math.pi / sides)


def body_area(shape: int, sides: int, radius: float) -> float:
    """Area of a disk (shape 0) or a regular polygon (shape 1)."""
    if shape == SHAPE_DISK:
        return disk_area(radius)
    return polygon_area(sides, radius)


def body_inertia(shape: int, sides: int, mass: float, radius: float) -> float:
    """Polar moment of inertia of a disk or a regular polygon."""
    if shape == SHAPE_DISK:
        return disk_inertia(mass, radius)
    return polygon_inertia(mass, sides, radius)


@jit.kernel
def polygon_vertices(x: float, y: float, angle: float, radius: float, sides: int, out: np.ndarray):
    """Write the n vertices of a regular polygon into out[:n, 0:2] (world frame)."""
    step = 2.0 * math.pi / sides
    for k in range(sides):
        a = angle + k * step
        out[k, 0] = x + radius * math.cos(a)
        out[k, 1] = y + radius * math.sin(a)
    return sides


def polygon_vertices_py(x: float, y: float, angle: float, radius: float, sides: int) -> np.ndarray:
    """Vertices (n, 2) of a regular polygon, pure numpy (for configs, tests, figures)."""
    a = angle + 2.0 * math.pi * np.arange(sides) / sides
    return np.column_stack([x + radius * np.cos(a), y + radius * np.sin(a)])
