"""Generation of a loose, non-overlapping random packing in a rectangular box.

Contract: :func:`generate_sample` returns the grains of a sample (shape code,
sides, circumscribed diameter, position, angle) and the box (width l,
height h), reproducible from the seed.

- Size classes are by number: class k gets round(fraction_k x count) grains
  (the rounding remainder goes to the largest fractions), and the sizes are
  shuffled over the sites.
- Sites form a square lattice of pitch p >= 1.02 d_max (d_max the largest
  circumscribed diameter) with n_cols = round(sqrt(count / aspect_ratio))
  columns, so the box (l = n_cols p, h = n_rows p) has h / l close to the
  aspect ratio. Each grain is placed at its site's centre plus a uniform
  random offset that keeps its circumscribed circle inside the site, so no two
  grains and no grain and wall overlap, whatever their orientation.
- The pitch is the one giving the requested loose solid fraction when it is
  possible, else the densest lattice (p = 1.02 d_max); the achieved fraction is
  returned. Polygons get uniform random angles in [0, 2 pi / n) unless a fixed
  angle is asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cdsim.config import Config
from cdsim.engine.shapes import SHAPE_DISK, SHAPE_POLYGON, body_area

WALL_MASS_FACTOR = 10.0  # auto wall mass: 10 x density x side length x <d>


@dataclass(frozen=True)
class Sample:
    """A generated packing (arrays of length count) and its box [0, width] x [0, height]."""

    shape: np.ndarray  # int8
    sides: np.ndarray  # int32
    diameter: np.ndarray  # m
    x: np.ndarray  # m
    y: np.ndarray  # m
    angle: np.ndarray  # rad
    width: float  # m
    height: float  # m
    solid_fraction: float  # grain area / box area


def class_counts(count: int, fractions: list[float]) -> np.ndarray:
    """Numbers of grains per class, by number, summing exactly to count."""
    f = np.asarray(fractions, dtype=float)
    raw = f * count
    n = np.floor(raw).astype(int)
    rest = count - n.sum()
    order = np.argsort(-(raw - n), kind="stable")
    n[order[:rest]] += 1
    return n


def max_loose_fraction(shape: str, sides: int, diameters, fractions) -> float:
    """Largest solid fraction the lattice generator can give (pitch 1.02 d_max)."""
    code = SHAPE_DISK if shape == "disk" else SHAPE_POLYGON
    areas = [body_area(code, sides, d / 2) for d in diameters]
    mean_area = float(np.dot(areas, fractions) / np.sum(fractions))
    return mean_area / (1.02 * max(diameters)) ** 2


def generate_sample(
    *,
    shape: str,
    sides: int,
    count: int,
    diameters: list[float],
    fractions: list[float],
    aspect_ratio: float,
    packing_fraction: float | None,
    seed: int,
    angle: float | None = None,
) -> Sample:
    """Loose random packing of `count` grains; see the module docstring for the method."""
    rng = np.random.default_rng(seed)
    code = SHAPE_DISK if shape == "disk" else SHAPE_POLYGON
    nsides = 0 if code == SHAPE_DISK else int(sides)
    counts = class_counts(count, fractions)
    diam = np.repeat(np.asarray(diameters, dtype=float), counts)
    rng.shuffle(diam)
    dmax = float(max(diameters))
    area = np.array([body_area(code, nsides, d / 2) for d in diam])
    n_cols = max(1, int(round(math.sqrt(count / aspect_ratio))))
    n_rows = int(math.ceil(count / n_cols))
    pitch = 1.02 * dmax
    if packing_fraction is not None:
        pitch = max(pitch, math.sqrt(area.sum() / (packing_fraction * n_cols * n_rows)))
    site = np.arange(count)
    col = site % n_cols
    row = site // n_cols
    slack = 0.5 * (pitch - diam)
    x = (col + 0.5) * pitch + rng.uniform(-1.0, 1.0, count) * slack
    y = (row + 0.5) * pitch + rng.uniform(-1.0, 1.0, count) * slack
    if code == SHAPE_POLYGON:
        if angle is None:
            ang = rng.uniform(0.0, 2.0 * math.pi / nsides, count)
        else:
            ang = np.full(count, float(angle))
    else:
        ang = np.zeros(count)
    width = n_cols * pitch
    height = n_rows * pitch
    return Sample(
        shape=np.full(count, code, np.int8),
        sides=np.full(count, nsides, np.int32),
        diameter=diam,
        x=x,
        y=y,
        angle=ang,
        width=width,
        height=height,
        solid_fraction=float(area.sum() / (width * height)),
    )


def config_sample(config: Config) -> Sample:
    """The generated sample of a config with ``sample:`` (seeded by ``config.seed``)."""
    sp = config.sample
    return generate_sample(
        shape=sp.shape, sides=sp.sides, count=sp.count,
        diameters=[c.diameter for c in sp.size_classes],
        fractions=[c.fraction for c in sp.size_classes], aspect_ratio=sp.aspect_ratio,
        packing_fraction=sp.packing_fraction, seed=config.seed, angle=sp.angle,
    )  # fmt: skip


def box_wall_mass(config: Config, sample: Sample) -> np.ndarray:
    """(4,) kg: the masses of the box's walls (left, right, bottom, top) in box stages.

    ``sample.wall_mass`` if given, else auto: WALL_MASS_FACTOR x density x the wall's
    length x the mean diameter by number (of the generated, loose box).
    """
    if config.sample.wall_mass is not None:
        return np.full(4, float(config.sample.wall_mass))
    dmean = float(np.mean(sample.diameter))
    sides = np.array([sample.height, sample.height, sample.width, sample.width])
    return WALL_MASS_FACTOR * config.density * dmean * sides
