"""scripts/lab/export_problem.py: a record's next step exported as the run took it, written in
FCLIB's layout and read back unchanged; the laboratory's NLGS over W's rows
(scripts/lab/methods.py) reproduces the engine's solve of the exported step."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from scenes import BOX, TIGHT_EQUILIBRIUM, run_scene, scene

from cdsim import read_run
from cdsim.engine.solver.problem import natural_map_residual
from scripts.lab import export_problem, methods

# 30 elongated pentagons compacted tightly, then 10 steps of shear recorded one by one
CONFIG = scene(BOX, {
    "name": "tiny-export", "seed": 3, "sample.shape": "polygon", "sample.sides": 5,
    "sample.count": 30, "sample.aspect_ratio": 2.0,
    "sample.size_classes": [{"diameter": 0.025, "fraction": 0.5},
                            {"diameter": 0.0375, "fraction": 0.5}],
    "solver.tolerance": 1.0e-5, "solver.max_iterations": 5000, "solver.gap_recovery_slop": 1.0e-4,
    "stages.compaction.max_duration": 0.3,
    "stages.compaction.until": TIGHT_EQUILIBRIUM,
    "stages.shear.until": {"duration": 0.01}, "output.every": 1,
})  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    out = run_scene(CONFIG, d)
    return d / "tiny.yaml", out, d


@pytest.fixture(scope="module")
def ex():
    return export_problem


@pytest.fixture(scope="module")
def lm():
    return methods


def _records(run) -> dict[str, int]:
    s = run.steps
    last_compaction = int(np.flatnonzero(s["stage"] == "compaction")[-1])
    return {"early compaction": 60, "stage end": last_compaction, "shear": len(run) - 4}


def test_export_takes_the_runs_next_step(tiny, ex):
    """The exported step is the run's next step: same points, same impulses, same sweeps
    (the phase-0 wall drive, the switch to the shear stage and the shear's walls)."""
    cfg, out, _ = tiny
    with read_run(out) as run:
        for what, k in _records(run).items():
            p, engine, info = ex.export_record(cfg, out, k)
            assert info["record"] == k
            assert engine["iterations"] == run.steps["iterations"].iloc[k + 1], what
            c = run.contacts(k + 1)
            assert p.n_c == len(c)
            # the table stores forces, impulse / dt: equal to the last bit or so
            fn, ft = c["fn"].to_numpy()[p.order], c["ft"].to_numpy()[p.order]
            np.testing.assert_allclose(engine["r"][0::2], fn * p.dt, rtol=1e-14, atol=1e-300)
            np.testing.assert_allclose(engine["r"][1::2], ft * p.dt, rtol=1e-14, atol=1e-300)
            if what == "stage end":
                assert info["stage"] == "shear"


def test_written_problem_reads_back(tiny, ex):
    cfg, out, d = tiny
    p, engine, info = ex.export_record(cfg, out, -4)
    path = d / "p.h5"
    ex.write_problem(path, p, engine, info)
    with h5py.File(path, "r") as f:  # FCLIB's local problem and guess
        assert int(f["fclib_local/spacedim"][0]) == 2
        assert int(f["fclib_local/W/nz"][0]) == -1
        assert f["fclib_local/W/p"].size == 2 * p.n_c + 1
        assert int(f["guesses/number_of_guesses"][0]) == 1
    back, engine2, info2 = ex.read_problem(path)
    assert (back.W != p.W).nnz == 0 and (back.H != p.H).nnz == 0
    np.testing.assert_array_equal(back.q, p.q)
    np.testing.assert_array_equal(back.mu, p.mu)
    np.testing.assert_array_equal(back.r0, p.r0)
    np.testing.assert_array_equal(back.kind, p.kind)
    np.testing.assert_array_equal(back.px, p.px)
    np.testing.assert_array_equal(back.py, p.py)
    # a grain-wall point lies on its wall's line (the box: left, right, bottom, top)
    model, data, _ = ex.record_step(cfg, out, -4)
    w = p.kind == 1
    along = (p.px[w] - data.wall_px[p.wall[w]]) * model.wall_nx[p.wall[w]] + (
        p.py[w] - data.wall_py[p.wall[w]]
    ) * model.wall_ny[p.wall[w]]
    assert w.any() and np.abs(along).max() < 1e-3
    np.testing.assert_array_equal(engine2["r"], engine["r"])
    assert engine2["iterations"] == engine["iterations"]
    assert info2["record"] == info["record"] and back.tolerance == p.tolerance
    np.testing.assert_allclose(back.wall_forces(engine["r"]), p.wall_forces(engine["r"]))


def test_lab_nlgs_reproduces_the_engine(tiny, ex, lm):
    """NLGS over W's rows from the exported warm start: the engine's sweep count and
    impulses; the natural map of the numba monitor equals the reference function's."""
    cfg, out, d = tiny
    with read_run(out) as run:
        records = list(_records(run).values())
    for k in records:
        p, engine, _ = ex.export_record(cfg, out, k)
        path = d / f"p{k}.h5"
        ex.write_problem(path, p, engine)
        back, engine, _ = ex.read_problem(path)
        P = lm.Problem(back)
        sweeps, _ = lm.nlgs_engine_count(P, back.r0, back.tolerance, back.max_iterations)
        assert abs(sweeps - engine["iterations"]) <= 3
        r = back.r0.copy()
        for _ in range(sweeps):
            P.sweep(r)
        scale = np.linalg.norm(engine["r"])
        assert np.linalg.norm(r - engine["r"]) <= 1e-6 * scale
        ref, _ = natural_map_residual(back.W, back.q, back.mu, r)
        assert P.residual(r) == pytest.approx(ref, rel=1e-10)


def test_bad_record_is_refused(tiny, ex):
    cfg, out, _ = tiny
    with pytest.raises(ValueError, match="has records 0 to"):
        ex.export_record(cfg, out, 10**6)
