"""Helper of the kill test: writes deterministic records into a run file.

Usage: python _kill_writer.py PATH N_RECORDS create|resume [DELAY_S]

Creates (or resumes) the run file at PATH and appends records up to
N_RECORDS - 1, printing ``start N`` once open and then each record index as
soon as ``append`` has returned (i.e. once it is durable). Record k's content
is a pure function of k (:func:`record`), so a reader can check it exactly.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from cdsim.io import RunWriter

CONFIG_TEXT = "name: kill-test\nseed: 7\nsolver: {dt: 0.001}\n"
CONFIG_HASH = "kill-test-0001"
N_BODIES = 200
N_WALLS = 4
KINDS = ["disk-disk", "disk-wall", "vertex-edge", "edge-edge", "polygon-wall"]
META = {
    "name": "kill-test",
    "cdsim_version": "test",
    "units": {"time": "s", "contacts/fn": "N", "contacts/ft": "N", "bodies/x": "m"},
    "stages": ["compact", "shear"],
}


def static() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(99)
    return {
        "body_shape": (np.arange(N_BODIES) % 2).astype(np.int8),
        "body_sides": np.where(np.arange(N_BODIES) % 2 == 1, 5, 0).astype(np.int32),
        "body_diameter": rng.uniform(0.02, 0.05, N_BODIES),
        "body_mass": rng.uniform(1.0, 2.0, N_BODIES),
        "wall_name": np.array(["bottom", "top", "left", "right"]),
    }


def n_contacts(k: int) -> int:
    return 1500 + (k * 389) % 1000


def record(k: int) -> tuple[dict, dict, dict, dict, dict]:
    """(step, contacts, bodies, walls, state) of record k."""
    rng = np.random.default_rng(1000 + k)
    n = n_contacts(k)
    # a new kind appears at record 5, another at record 9 (name-table growth)
    kinds = KINDS[: 2 + (k >= 5) + (k >= 9) + (k >= 9)]
    step = {
        "step": 10 * k,
        "time": 0.01 * k,
        "stage": "compact" if k < 12 else "shear",
        "iterations": int(rng.integers(1, 5000)),
        "residual": float(rng.random() * 1e-4),
        "n_contacts": n,
    }
    contacts = {
        "i": rng.integers(0, N_BODIES, n).astype(np.int32),
        "j": rng.integers(-N_WALLS, N_BODIES, n).astype(np.int32),
        "kind": np.array(kinds)[rng.integers(0, len(kinds), n)],
        "contact": np.arange(n, dtype=np.int64),
        "slot": rng.integers(0, 2, n).astype(np.int8),
        "x": rng.random(n),
        "y": rng.random(n),
        "nx": rng.random(n),
        "ny": rng.random(n),
        "fn": rng.random(n) * 10.0,
        "ft": rng.standard_normal(n),
        "gap": (rng.random(n) * 1e-4).astype(np.float32),
        "lx": rng.random(n),
        "ly": rng.random(n),
    }
    bodies = {
        "x": rng.random(N_BODIES),
        "y": rng.random(N_BODIES),
        "angle": rng.random(N_BODIES),
        "vx": rng.random(N_BODIES),
        "vy": rng.random(N_BODIES),
        "omega": rng.random(N_BODIES),
        "shape": np.where(np.arange(N_BODIES) % 2 == 1, "polygon", "disk"),
        "diameter": np.full(N_BODIES, 0.03),
    }
    walls = {
        "name": np.array(["bottom", "top", "left", "right"]),
        "x": rng.random(N_WALLS),
        "y": rng.random(N_WALLS),
        "nx": rng.random(N_WALLS),
        "ny": rng.random(N_WALLS),
        "fx": rng.random(N_WALLS),
        "fy": rng.random(N_WALLS),
    }
    state = {
        "body_state": rng.random((N_BODIES, 6)),
        "contact_keys": rng.integers(0, 2**40, n).astype(np.int64),
        "contact_impulses": rng.random((n, 2)),
        "progress": np.array([k, 10.0 * k, 0.5]),
    }
    return step, contacts, bodies, walls, state


def write(path: str, n_records: int, mode: str, delay: float = 0.0) -> None:
    if mode == "create":
        w = RunWriter.create(
            path,
            config_text=CONFIG_TEXT,
            config_hash=CONFIG_HASH,
            meta=META,
            static=static(),
            force=True,
        )
        start = 0
    else:
        w, start = RunWriter.resume(path, config_hash=CONFIG_HASH)
    print("start", start, flush=True)
    for k in range(start, n_records):
        if delay:
            time.sleep(delay)
        got = w.append(*record(k))
        assert got == k, (got, k)
        print(k, flush=True)
    w.close()
    print("done", flush=True)


if __name__ == "__main__":
    write(
        sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4]) if len(sys.argv) > 4 else 0
    )
