"""The exact 2x2 Signorini-Coulomb local solve against the conditions it must satisfy."""

from __future__ import annotations

import numpy as np
import pytest

from cdsim.solver import local_solve


def _random_block(rng, coupling):
    a = rng.uniform(0.5, 2.0)
    b = rng.uniform(0.5, 2.0)
    c = coupling * np.sqrt(a * b) * rng.uniform(-1, 1)
    return a, b, c


@pytest.mark.parametrize("coupling", [0.0, 0.5, 0.95])
def test_local_solution_satisfies_signorini_and_coulomb(coupling):
    rng = np.random.default_rng(11)
    kinds = set()
    for _ in range(4000):
        wnn, wtt, wnt = _random_block(rng, coupling)
        bn, bt = rng.normal(size=2)
        mu = rng.choice([0.0, 0.1, 0.4, 1.0])
        rn, rt = local_solve(wnn, wtt, wnt, bn, bt, mu)
        un = wnn * rn + wnt * rt + bn
        ut = wnt * rn + wtt * rt + bt
        scale = 1e-9 * (1 + abs(bn) + abs(bt))
        assert rn >= 0.0
        assert un >= -scale
        assert abs(rn * un) <= scale * (1 + rn)
        assert abs(rt) <= mu * rn + scale
        if rn == 0.0:
            kinds.add("open")
        elif abs(rt) < mu * rn - 1e-9:
            assert abs(ut) <= scale  # stick
            kinds.add("stick")
        elif mu > 0:
            # slide: friction opposes the slip
            assert rt * ut <= scale
            kinds.add("slide")
    assert kinds >= {"open", "stick", "slide"} if coupling == 0.0 else kinds >= {"open", "slide"}


def test_bare_clip_is_wrong_when_wnt_is_not_zero():
    # a coupled block where clipping the stick tangential impulse violates u_n = 0
    wnn, wtt, wnt, bn, bt, mu = 1.0, 1.0, 0.6, -1.0, -2.0, 0.3
    rn, rt = local_solve(wnn, wtt, wnt, bn, bt, mu)
    assert wnn * rn + wnt * rt + bn == pytest.approx(0.0, abs=1e-12)
    det = wnn * wtt - wnt * wnt
    rn_stick = (wnt * bt - wtt * bn) / det
    rt_clip = np.clip((wnt * bn - wnn * bt) / det, -mu * rn_stick, mu * rn_stick)
    assert abs(wnn * rn_stick + wnt * rt_clip + bn) > 1e-3
