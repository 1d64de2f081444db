"""End to end on small samples: generation, compaction to equilibrium, biaxial compression."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import BOX, STUDY_SIZES, TIGHT_EQUILIBRIUM, scene

from cdsim import read_run
from cdsim.analysis import curves
from cdsim.config import parse_text
from cdsim.run import build_scene, run_config

SIGMA0 = 1.0e4
VELOCITY = 0.01


def _tiny(shape: str, count: int) -> str:
    """``count`` grains (disks or pentagons) compacted to a tight equilibrium, then sheared
    to eq = 0.01."""
    polygons = {"sample.sides": 5} if shape == "polygon" else {}
    return scene(BOX, {
        "name": f"tiny-{shape}", "seed": 3, "sample.shape": shape, **polygons,
        "sample.count": count, "sample.size_classes": STUDY_SIZES, "sample.aspect_ratio": 2.0,
        "solver": {"dt": 1.0e-3, "tolerance": 1.0e-5, "max_iterations": 5000},
        "stages.compaction.max_duration": 6.0, "stages.compaction.until": TIGHT_EQUILIBRIUM,
        "stages.shear.until": {"eq": 0.01}, "output.every": 20,
    })  # fmt: skip


CONTACT_COLUMNS = {"i", "j", "kind", "x", "y", "nx", "ny", "fn", "ft", "gap", "lx", "ly", "contact"}
BODY_COLUMNS = {"x", "y", "angle", "vx", "vy", "omega", "shape", "diameter"}
WALL_COLUMNS = {"name", "x", "y", "nx", "ny", "fx", "fy"}


@pytest.fixture(scope="module", params=["disk", "polygon"])
def tiny_run(request, tmp_path_factory):
    shape = request.param
    text = _tiny(shape, 80 if shape == "disk" else 60)
    config = parse_text(text, source=f"tiny-{shape}.yaml")
    out = tmp_path_factory.mktemp("run") / f"tiny-{shape}.h5"
    run_config(config, out, quiet=True)
    run = read_run(out)
    yield shape, run
    run.close()


def test_the_solver_keys_reach_the_model():
    """The solver section's keys arrive in the engine's Model unchanged."""
    text = scene(_tiny("disk", 20), {
        "solver.theta": 0.6, "solver.relaxation": 1.2, "solver.gap_recovery_time": 0.05,
        "solver.gap_recovery_slop": 1.0e-4, "solver.threads": 2,
    })  # fmt: skip
    model = build_scene(parse_text(text, source="keys.yaml")).model
    assert (model.dt, model.theta, model.tolerance, model.max_iterations) == (1e-3, 0.6, 1e-5, 5000)
    assert (model.relaxation, model.threads) == (1.2, 2)
    assert (model.gap_recovery_time, model.gap_recovery, model.gap_recovery_slop) == (
        0.05, "position", 1e-4,
    )  # fmt: skip


def test_run_file_has_the_contract_columns(tiny_run):
    shape, run = tiny_run
    assert {"step", "time", "stage", "iterations", "residual"} <= set(run.steps.columns)
    k = len(run) - 1
    assert CONTACT_COLUMNS <= set(run.contacts(k).columns)
    assert BODY_COLUMNS <= set(run.bodies(k).columns)
    assert WALL_COLUMNS <= set(run.walls(k).columns)
    assert list(run.walls(k)["name"]) == ["left", "right", "bottom", "top"]
    kinds = set(run.contacts(k)["kind"])
    if shape == "disk":
        assert kinds <= {"disk-disk", "disk-wall"}
    else:
        assert kinds <= {"vertex-edge", "edge-edge", "polygon-wall"}
        assert "edge-edge" in kinds
    assert run.config["name"] == f"tiny-{shape}"


def test_compaction_ends_in_equilibrium(tiny_run):
    _, run = tiny_run
    steps = run.steps
    iso = steps.index[steps["stage"] == "compaction"]
    assert len(iso) > 0
    cv = curves(run)
    end = cv.loc[iso[-1]]
    # internal stress from the contact table equals the wall stress (force over length), and
    # the wall stress is isotropic. (The internal sxy need not vanish in a small sample: rigid
    # walls can carry a couple when the force centroids on the left and right walls differ.)
    assert end["sxx"] == pytest.approx(end["sxx_walls"], rel=0.01)
    assert end["syy"] == pytest.approx(end["syy_walls"], rel=0.01)
    assert end["p_walls"] == pytest.approx(SIGMA0, rel=0.01)
    assert end["q_over_p_walls"] < 0.01
    # the packing is dense and the box kept its aspect ratio
    assert end["phi"] > 0.7
    start = cv.iloc[0]
    assert end["h"] / end["l"] == pytest.approx(start["h"] / start["l"], rel=0.1)


def test_biaxial_walls_move_and_hold_as_imposed(tiny_run):
    _, run = tiny_run
    steps = run.steps
    bi = steps.index[steps["stage"] == "shear"]
    assert steps.loc[bi[-1], "eq"] >= 0.01
    t = steps.loc[bi, "time"].to_numpy()
    y_top = np.array([run.walls(k).set_index("name").loc["top", "y"] for k in bi])
    # the top wall moves down at the imposed velocity, exactly
    t0 = steps.loc[bi[0] - 1, "time"]
    y0 = run.walls(bi[0] - 1).set_index("name").loc["top", "y"]
    assert np.allclose(y_top, y0 - VELOCITY * (t - t0), rtol=0, atol=1e-12)
    bottom = np.array([run.walls(k).set_index("name").loc["bottom", "y"] for k in bi])
    assert np.all(bottom == bottom[0])
    # the lateral walls carry sigma0 x height (their imposed force) and hold it on average
    # (a 60-80 grain sample under shear fluctuates by a few percent from step to step)
    sxx = steps.loc[bi, "sxx_walls"].to_numpy()
    assert np.mean(sxx) == pytest.approx(SIGMA0, rel=0.05)
    for k in bi:
        w = run.walls(k).set_index("name")
        h = w.loc["top", "y"] - w.loc["bottom", "y"]
        assert w.loc["left", "force"] == pytest.approx(SIGMA0 * h, rel=1e-3)
    # shearing builds a deviator (compaction ended below 0.01)
    assert steps.loc[bi, "q_over_p_walls"].max() > 0.05
