"""Sample generation: loose, non-overlapping, exact class counts, reproducible from the seed."""

from __future__ import annotations

import numpy as np
import pytest

from cdsim.engine import partition
from cdsim.protocol.generate import class_counts, generate_sample, max_loose_fraction

CLASSES = dict(diameters=[0.025, 0.0375, 0.05], fractions=[0.5, 0.34, 0.16])


def sample(shape="polygon", count=500, seed=3, packing=None):
    return generate_sample(shape=shape, sides=5, count=count, aspect_ratio=2.0,
                           packing_fraction=packing, seed=seed, **CLASSES)  # fmt: skip


@pytest.mark.parametrize("shape", ["disk", "polygon"])
def test_no_overlap_and_inside_the_box(shape):
    s = sample(shape)
    r = s.diameter / 2
    # circumscribed circles never overlap, whatever the orientation of the polygons
    assert partition.build_pairs(s.x, s.y, r, 0.0).shape[1] == 0
    assert np.all(s.x - r >= 0) and np.all(s.x + r <= s.width)
    assert np.all(s.y - r >= 0) and np.all(s.y + r <= s.height)
    assert s.height / s.width == pytest.approx(2.0, rel=0.1)


def test_class_counts_are_exact_by_number():
    s = sample(count=777)
    counts = [int(np.sum(np.isclose(s.diameter, d))) for d in CLASSES["diameters"]]
    assert counts == list(class_counts(777, CLASSES["fractions"]))
    assert sum(counts) == 777
    assert abs(counts[0] - 0.5 * 777) <= 1 and abs(counts[2] - 0.16 * 777) <= 1


def test_same_seed_same_sample_other_seed_other_sample():
    a, b, c = sample(seed=4), sample(seed=4), sample(seed=5)
    for name in ("x", "y", "angle", "diameter"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.x, c.x)
    # random orientations for polygons, spread over the symmetry period 2 pi / 5
    assert a.angle.min() >= 0 and a.angle.max() < 2 * np.pi / 5
    assert np.std(a.angle) > 0.3


def test_requested_loose_fraction_is_met_and_bounded():
    dense = max_loose_fraction("disk", 0, **CLASSES)
    s = sample("disk", packing=0.25)
    assert s.solid_fraction == pytest.approx(0.25, rel=0.05)
    assert sample("disk").solid_fraction == pytest.approx(dense, rel=0.05)
