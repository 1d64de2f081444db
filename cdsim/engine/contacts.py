"""The contact-point buffer shared by the narrow phases and the solver.

Contract: a contact *point* joins body i to body j (j >= 0) or to wall w
(j = -1 - w). Its unit normal (nx, ny) points from i to j (towards the wall
for a wall contact), its gap is positive when apart, (x, y) is the contact
point. An edge-to-edge contact between polygons is two consecutive points of
kind KIND_EDGE_EDGE with slot 0 and slot 1 (the pair is one contact whose
force is the resultant of both); every other contact is one point, slot 0.
The features (fa, fb) name what touches on i and on j (a vertex or edge index,
0 for a disk or a wall) so that (i, j, fa, fb) identifies a point from one
step to the next (warm start).

Narrow-phase kernels write into the arrays of a :class:`ContactBuffer` from a
start index and return the new count, or -1 when the capacity would be
exceeded (the Python side grows the buffer and calls again).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KIND_DISK_DISK = 0
KIND_DISK_WALL = 1
KIND_VERTEX_EDGE = 2
KIND_EDGE_EDGE = 3
KIND_POLYGON_WALL = 4
KIND_POLYGON_DISK = 5
KIND_NAMES = ("disk-disk", "disk-wall", "vertex-edge", "edge-edge", "polygon-wall", "polygon-disk")

# Feature indices are < FEATURE_BASE (polygons with up to 64 sides).
FEATURE_BASE = 64
MAX_SIDES = FEATURE_BASE // 2


def contact_keys(i, j, fa, fb, n_walls: int, n_bodies: int) -> np.ndarray:
    """Persistent int64 key of contact points: ((i * (n + nw) + j + nw) * 64 + fa) * 64 + fb."""
    i = np.asarray(i, dtype=np.int64)
    jj = np.asarray(j, dtype=np.int64) + n_walls
    base = i * (n_bodies + n_walls) + jj
    return (base * FEATURE_BASE + np.asarray(fa, np.int64)) * FEATURE_BASE + np.asarray(
        fb, np.int64
    )


@dataclass
class ContactBuffer:
    """Struct-of-arrays buffer of contact points (capacity rows, first `count` valid)."""

    capacity: int
    count: int = 0
    i: np.ndarray = field(init=False)
    j: np.ndarray = field(init=False)
    kind: np.ndarray = field(init=False)
    slot: np.ndarray = field(init=False)
    fa: np.ndarray = field(init=False)
    fb: np.ndarray = field(init=False)
    x: np.ndarray = field(init=False)
    y: np.ndarray = field(init=False)
    nx: np.ndarray = field(init=False)
    ny: np.ndarray = field(init=False)
    gap: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self._alloc(self.capacity)

    def _alloc(self, cap: int) -> None:
        self.capacity = cap
        self.i = np.zeros(cap, np.int32)
        self.j = np.zeros(cap, np.int32)
        self.kind = np.zeros(cap, np.int8)
        self.slot = np.zeros(cap, np.int8)
        self.fa = np.zeros(cap, np.int32)
        self.fb = np.zeros(cap, np.int32)
        self.x = np.zeros(cap)
        self.y = np.zeros(cap)
        self.nx = np.zeros(cap)
        self.ny = np.zeros(cap)
        self.gap = np.zeros(cap)

    def arrays(self) -> tuple:
        """The output arrays in the order the narrow-phase kernels take them."""
        return (self.i, self.j, self.kind, self.slot, self.fa, self.fb,
                self.x, self.y, self.nx, self.ny, self.gap)  # fmt: skip

    def grow(self, needed: int) -> None:
        """Reallocate to at least `needed` rows (contents are discarded)."""
        self._alloc(max(needed, 2 * self.capacity, 64))
