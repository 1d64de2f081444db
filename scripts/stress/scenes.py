"""Hostile but legal scenes and the stability monitor shared by the stress script and the tests.

A scene is a Model and a Data built with the engine's Python API, a number of steps and
whether it is *closed* (no gravity, no moving or force-driven wall: no external work).
:func:`run_scene` steps it and checks, after every step:

1. Finite state: every body, wall and contact-impulse value is finite (the run stops at
   the first NaN or infinity).
2. Penetration bound. For every pair of bodies whose circumscribed circles overlap at the
   end of the step, and every body against every wall, the end-of-step penetration ``p+``
   is measured independently of the engine's narrow phase (disks: centre distance;
   polygons: separating axes, i.e. the minimum translation distance; walls: deepest
   vertex or disk surface). The engine's documented bound (:mod:`cdsim.engine.solver`): a pair
   approaching at relative speed ``u`` may end a step penetrated by at most
   ``(1 - theta) h u`` beyond what it already had, so it is required that::

       p+ <= max(0, p-) + (1 - theta) h u + c + s + e

   with ``p-`` the penetration at the start of the step. ``u`` is the approach speed
   along the line of centres for two disks (along the wall normal for a disk and a wall,
   relative to the wall); for polygons, which rotate, the largest relative speed of any
   two of their material points, ``|v_j - v_i| + R_i |w_i| + R_j |w_j|`` (plus
   ``R |w|`` against a wall). ``c`` is the second order the engine's linearised
   kinematics leave out (polygons only): ``sum R (theta h w+)^2 / 2`` for each body's
   own rotation (a vertex moves on a circle, not on its tangent), and for a pair
   ``(theta h)^2 (|w_i+| + |w_j+|) u+``: a vertex sliding by ``theta h u+`` along a
   face that turns by ``theta h |w+|`` over the part of the step the linearised gap
   covers ends off the face by up to their product (``u+`` the relative speed bound
   above, from the end-of-step velocities). ``s = theta h
   v_sig`` is the solver's share: ``v_sig`` is the largest violation
   ``max(0, -(u_n+ + max(0, g_m) / (theta h)))`` of the Signorini condition that the NLGS
   left at the step's contact points (recomputed here from the end-of-step velocities);
   it is zero for an exact solve and scales with ``model.tolerance``; with the position
   projection (:mod:`cdsim.engine.projection`) ``s`` also holds :func:`projection_trade`,
   ``TRADE f p_max``, what one step's projection may push into a point. ``e = ROUND_OFF x
   (largest coordinate + smallest radius)`` is round-off. With an exact solve the bound
   is the documented one; a pair missing from the contact set, a wrong normal or gap or
   a wrong integration shows as an excess.
3. No creation of kinetic energy, in closed scenes only. Contacts only dissipate in
   Moreau-Jean with theta >= 1/2 when the contact problem is solved exactly, so the kinetic
   energy ``E_k`` of step k may rise only by round-off and by what the NLGS tolerance
   leaves. NLGS stops when the impulses change by less than ``tol`` (``model.tolerance``,
   relative), which leaves velocity errors of relative size ~tol, whose first-order effect
   on the energy is ~tol E_0 (``E_0`` the initial kinetic energy). Required, for every
   step k, with ``E_min`` the lowest energy of the steps before it::

       E_k - E_min <= (ENERGY_RTOL + tol) E_0

   which bounds every step-to-step rise and also a slow pump spread over many steps.
   (Measured on the initial-overlap scene, at rest on penetrated contacts, the only
   scene with a visible rise: it scales as tol^2 for tolerances from 1.7e-4 down to 1e-8,
   i.e. it is NLGS stopping noise, and stays below 0.005 tol E_0 up to 900 bodies.)
4. The run completes: an exception is caught and reported with its message and step;
   the run stops with a diagnostic when it exceeds its wall-clock budget.

Reported, not pass criteria: the largest penetration over the run (relative to the
smaller radius of the pair), the largest solver share ``s``, the share of steps where
the NLGS iteration cap was hit (``data.converged`` False), mean and largest iteration
counts.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cdsim.config import DEFAULT_SEED, Friction, SolverSpec
from cdsim.engine.contacts import KIND_NAMES
from cdsim.engine.model import (
    WALL_FIXED,
    WALL_FORCE,
    WALL_VELOCITY,
    Data,
    Model,
    make_data,
    make_model,
)
from cdsim.engine.simulate import kinetic_energy, step

ENERGY_RTOL = 1e-12  # x E_0: round-off of a kinetic-energy sum
ROUND_OFF = 1e-12  # x (largest coordinate + smallest radius): round-off of a penetration
TRADE = 4.0  # x f p_max: what one step of the position projection may push into a point
DENSITY = 2600.0
G = 9.81


def specs(*, grain_grain: float = 0.4, grain_wall: float = 0.0, gravity=(0.0, 0.0), **solver):
    """make_model's ``solver=``, ``friction=`` and ``gravity=`` keywords of a scene: dt 1 ms,
    friction 0.4 between grains and 0 with walls, no gravity unless given; every other
    solver setting is the schema's default (:class:`cdsim.config.SolverSpec`)."""
    friction = Friction(grain_grain=grain_grain, grain_wall=grain_wall)
    return {"solver": SolverSpec(**{"dt": 1e-3} | solver), "friction": friction, "gravity": gravity}


BOX_NAMES = ("bottom", "top", "left", "right")
BOX_NORMALS = ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0))


def box_points(width: float, height: float) -> np.ndarray:
    """Points of the BOX_NAMES walls of the box [0, width] x [0, height]."""
    return np.array([[0.0, 0.0], [0.0, height], [0.0, 0.0], [width, 0.0]])


@dataclass
class Scene:
    """A model, its initial state, a step count and whether no external work is done."""

    name: str
    model: Model
    data: Data
    steps: int
    closed: bool
    note: str = ""


@dataclass
class Result:
    """Figures of one run of a scene; ``status`` is PASS or FAIL, ``message`` says why."""

    scene: str
    n_bodies: int = 0
    dt: float = 0.0
    steps: int = 0
    steps_done: int = 0
    wall_s: float = 0.0
    finite: bool = True
    max_pen_rel: float = 0.0  # largest p+ / smaller radius of the pair (or of the body)
    pen_margin_rel: float = -math.inf  # largest (p+ - bound) / radius; <= 0 is required
    pen_margin_step: int = -1
    slack_rel: float = 0.0  # largest solver share s / smallest radius
    energy_check: bool = False
    energy_rise: float = -math.inf  # largest step-to-step (E_k - E_{k-1}) / E_0 (closed)
    energy_creep: float = -math.inf  # largest (E_k - E_min) / E_0; <= energy_bound required
    energy_creep_step: int = -1
    energy_bound: float = 0.0  # ENERGY_RTOL + tol (closed scenes)
    cap_steps: int = 0  # steps with data.converged False
    cap_share: float = 0.0
    iterations_mean: float = 0.0
    iterations_max: int = 0
    status: str = "FAIL"
    message: str = ""  # every failed criterion, first occurrence
    diagnostic: str = ""  # the worst pair of the first step beyond the penetration bound
    worst: str = ""  # the worst pair of the step with the largest margin, if beyond the bound
    note: str = ""


# ----------------------------------------------------------------------------- geometry


def _polygon_frames(model: Model, x, y, a):
    """Vertices (n, K, 2), outward edge normals (n, K, 2), apothems (n,) of the polygons.

    K is the largest side count; shorter polygons repeat vertex 0 and normal 0, which
    changes no minimum or maximum below.
    """
    sides = np.maximum(model.body_sides.astype(np.int64), 1)
    K = int(sides.max())
    k = np.arange(K)[None, :]
    k = np.where(k < sides[:, None], k, 0)
    ang_v = a[:, None] + 2.0 * np.pi * k / sides[:, None]
    ang_m = a[:, None] + np.pi * (2 * k + 1) / sides[:, None]
    R = model.body_radius[:, None]
    vx = x[:, None] + R * np.cos(ang_v)
    vy = y[:, None] + R * np.sin(ang_v)
    apothem = model.body_radius * np.cos(np.pi / sides)
    return vx, vy, np.cos(ang_m), np.sin(ang_m), apothem


def _sat_separation(vx, vy, mx, my, ap, x, y, i, j):
    """Largest separation of polygons j from the faces of polygons i, per pair (P,)."""
    px = vx[j][:, None, :] - x[i][:, None, None]
    py = vy[j][:, None, :] - y[i][:, None, None]
    proj = px * mx[i][:, :, None] + py * my[i][:, :, None]  # (P, K faces of i, K verts of j)
    return np.max(np.min(proj, axis=2), axis=1) - ap[i]


def pair_penetrations(
    model: Model, x: np.ndarray, y: np.ndarray, a: np.ndarray, i: np.ndarray, j: np.ndarray
) -> np.ndarray:
    """Penetration (positive when overlapping) of the body pairs (i, j)."""
    if i.size == 0:
        return np.zeros(0)
    shape = model.body_shape
    if np.any(shape[i] != shape[j]):
        raise ValueError("mixed disk-polygon pairs are not measured by this monitor")
    if shape[i[0]] == 0:
        d = np.hypot(x[j] - x[i], y[j] - y[i])
        return model.body_radius[i] + model.body_radius[j] - d
    vx, vy, mx, my, ap = _polygon_frames(model, x, y, a)
    s = np.maximum(
        _sat_separation(vx, vy, mx, my, ap, x, y, i, j),
        _sat_separation(vx, vy, mx, my, ap, x, y, j, i),
    )
    return -s


def wall_penetrations(
    model: Model, x: np.ndarray, y: np.ndarray, a: np.ndarray, px: np.ndarray, py: np.ndarray
) -> np.ndarray:
    """(n, nw) penetration of every body into every wall line (positive when overlapping)."""
    nx, ny = model.wall_nx[None, :], model.wall_ny[None, :]
    if model.has_polygons:
        vx, vy, _, _, _ = _polygon_frames(model, x, y, a)
        d = (vx[:, :, None] - px[None, None, :]) * nx[:, None, :] + (
            vy[:, :, None] - py[None, None, :]
        ) * ny[:, None, :]
        poly = -np.min(d, axis=1)
        if not model.has_disks:
            return poly
    disk = model.body_radius[:, None] - (
        (x[:, None] - px[None, :]) * nx + (y[:, None] - py[None, :]) * ny
    )
    if not model.has_polygons:
        return disk
    return np.where(model.body_shape[:, None] == 0, disk, poly)


def close_pairs(model: Model, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs i < j whose circumscribed circles overlap (brute force, chunked)."""
    n = x.size
    R = model.body_radius
    out_i, out_j = [], []
    chunk = max(1, 2_000_000 // max(n, 1))
    for s in range(0, n, chunk):
        rows = np.arange(s, min(n, s + chunk))
        dx = x[None, :] - x[rows, None]
        dy = y[None, :] - y[rows, None]
        hit = dx * dx + dy * dy < (R[None, :] + R[rows, None]) ** 2
        hit &= np.arange(n)[None, :] > rows[:, None]
        r, c = np.nonzero(hit)
        out_i.append(rows[r])
        out_j.append(c)
    return np.concatenate(out_i), np.concatenate(out_j)


# ----------------------------------------------------------------------------- monitor


@dataclass
class _State:
    x: np.ndarray
    y: np.ndarray
    a: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    om: np.ndarray
    wpx: np.ndarray
    wpy: np.ndarray
    wvx: np.ndarray
    wvy: np.ndarray

    @classmethod
    def of(cls, d: Data) -> _State:
        return cls(d.body_x.copy(), d.body_y.copy(), d.body_angle.copy(), d.body_vx.copy(),
                   d.body_vy.copy(), d.body_omega.copy(), d.wall_px.copy(), d.wall_py.copy(),
                   d.wall_vx.copy(), d.wall_vy.copy())  # fmt: skip


def signorini_violation(model: Model, s0: _State, data: Data) -> float:
    """Largest violation max(0, -(u_n+ + max(0, g_m) / (theta h))) the NLGS left (m/s).

    Over the step's contact points (gap g_m, normal and point on the predicted
    configuration x_m = x + (1 - theta) h v), u_n+ from the end-of-step velocities.
    """
    c = data.contacts
    nc = c.count
    if nc == 0:
        return 0.0
    c_h = (1.0 - model.theta) * model.dt
    xm = s0.x + c_h * s0.vx
    ym = s0.y + c_h * s0.vy
    i, j = c.i[:nc], c.j[:nc]
    nx, ny, px, py = c.nx[:nc], c.ny[:nc], c.x[:nc], c.y[:nc]
    vx, vy, om = data.body_vx, data.body_vy, data.body_omega
    # velocity of the contact point as a point of i: v + w x a, a = p - x_m
    ui_x = vx[i] - om[i] * (py - ym[i])
    ui_y = vy[i] + om[i] * (px - xm[i])
    grain = j >= 0
    jj = np.where(grain, j, 0)
    w = np.where(grain, 0, -1 - j)
    uj_x = np.where(grain, vx[jj] - om[jj] * (py - ym[jj]), data.wall_vx[w])
    uj_y = np.where(grain, vy[jj] + om[jj] * (px - xm[jj]), data.wall_vy[w])
    un = (uj_x - ui_x) * nx + (uj_y - ui_y) * ny
    ut = un + np.maximum(0.0, c.gap[:nc]) / (model.theta * model.dt)
    return float(max(0.0, -ut.min()))


@dataclass
class StepCheck:
    """Penetration figures of one step (criterion 2 of the module docstring)."""

    margin: float  # m, largest p+ - bound (bound with s and e); <= 0 is required
    margin_rel: float  # the same pair's margin / its smaller radius
    slack: float  # m, solver share s
    pen_rel: float  # largest p+ / smaller radius
    where: str  # the pair (or body and wall) of the largest margin


def _engine_points(model: Model, data: Data, i: int, j: int) -> str:
    c = data.contacts
    nc = c.count
    sel = ((c.i[:nc] == i) & (c.j[:nc] == j)) | ((c.i[:nc] == j) & (c.j[:nc] == i))
    pts = [f"{KIND_NAMES[c.kind[q]]} fa={c.fa[q]} fb={c.fb[q]} g_m={c.gap[q]:.3g}"
           for q in np.flatnonzero(sel)]  # fmt: skip
    return "[" + ", ".join(pts) + "]" if pts else "none"


def projection_trade(model: Model, s0: _State) -> float:
    """TRADE f p_max: what the position projection may push into a point in one step (m).

    f = h / T, p_max the deepest penetration at the start of the step (pairs and walls);
    0 without the projection. Where the projection's problem is infeasible (a box too
    small for its grains) or a penetrated point, soft, passes a push on, the correction of
    one point moves others by a share of it: measured up to 1.7 f p_max in the closed
    overlapped box of 324 disks and 2.1 f p_max in its 25-disk version (T = 0.05 s,
    PROJECTION_SOFTNESS 0.01), where the hard problem under the warm start threw grains
    1.9 R deep. An estimate from those figures, not a derived bound. With a slop s
    (solver.gap_recovery_slop) a point within it counts as open from -s, so a push may
    deepen it to s: the term grows by s, exactly (the slop's definition).
    """
    t = model.gap_recovery_time
    if t <= 0.0 or model.gap_recovery != "position":
        return 0.0
    deepest = 0.0
    i, j = close_pairs(model, s0.x, s0.y)
    if i.size:
        deepest = max(deepest, float(np.max(pair_penetrations(model, s0.x, s0.y, s0.a, i, j))))
    if model.n_walls:
        pw = wall_penetrations(model, s0.x, s0.y, s0.a, s0.wpx, s0.wpy)
        deepest = max(deepest, float(pw.max()))
    return TRADE * (model.dt / t) * deepest + model.gap_recovery_slop


def penetration_check(model: Model, s0: _State, data: Data, round_off: float) -> StepCheck:
    """Criterion 2 for the step that took the state s0 to data."""
    h, th = model.dt, model.theta
    R = model.body_radius
    x1, y1, a1 = data.body_x, data.body_y, data.body_angle
    slack = th * h * signorini_violation(model, s0, data) + projection_trade(model, s0)
    out = StepCheck(-math.inf, -math.inf, slack, 0.0, "")
    best = None
    curv = 0.5 * R * (th * h * data.body_omega) ** 2 if model.has_polygons else np.zeros(R.size)
    i, j = close_pairs(model, x1, y1)
    if i.size:
        p1 = pair_penetrations(model, x1, y1, a1, i, j)
        keep = p1 > 0.0
        i, j, p1 = i[keep], j[keep], p1[keep]
    if i.size:
        p0 = pair_penetrations(model, s0.x, s0.y, s0.a, i, j)
        if model.has_polygons:
            u = np.hypot(s0.vx[j] - s0.vx[i], s0.vy[j] - s0.vy[i])
            u += R[i] * np.abs(s0.om[i]) + R[j] * np.abs(s0.om[j])
        else:
            ex, ey = s0.x[j] - s0.x[i], s0.y[j] - s0.y[i]
            dist = np.hypot(ex, ey)
            dist = np.where(dist > 0.0, dist, 1.0)
            u = np.maximum(0.0, -((s0.vx[j] - s0.vx[i]) * ex + (s0.vy[j] - s0.vy[i]) * ey) / dist)
        bound = np.maximum(0.0, p0) + (1.0 - th) * h * u + curv[i] + curv[j] + slack + round_off
        if model.has_polygons:  # a vertex sliding along a turning face (docstring, c)
            w1 = data.body_omega
            u1 = np.hypot(data.body_vx[j] - data.body_vx[i], data.body_vy[j] - data.body_vy[i])
            u1 += R[i] * np.abs(w1[i]) + R[j] * np.abs(w1[j])
            bound = bound + (th * h) ** 2 * (np.abs(w1[i]) + np.abs(w1[j])) * u1
        r = np.minimum(R[i], R[j])
        q = int(np.argmax(p1 - bound))
        out.margin, out.margin_rel = float(p1[q] - bound[q]), float((p1[q] - bound[q]) / r[q])
        out.pen_rel = float(np.max(p1 / r))
        best = ("pair", int(i[q]), int(j[q]), p0[q], p1[q], bound[q], r[q])
    if model.n_walls:
        p1 = wall_penetrations(model, x1, y1, a1, data.wall_px, data.wall_py)
        b, w = np.nonzero(p1 > 0.0)
        if b.size:
            p1 = p1[b, w]
            p0 = wall_penetrations(model, s0.x, s0.y, s0.a, s0.wpx, s0.wpy)[b, w]
            nx, ny = model.wall_nx[w], model.wall_ny[w]
            u = np.maximum(0.0, -((s0.vx[b] - s0.wvx[w]) * nx + (s0.vy[b] - s0.wvy[w]) * ny))
            if model.has_polygons:
                u = u + R[b] * np.abs(s0.om[b])
            bound = np.maximum(0.0, p0) + (1.0 - th) * h * u + curv[b] + slack + round_off
            q = int(np.argmax(p1 - bound))
            m = float(p1[q] - bound[q])
            out.pen_rel = max(out.pen_rel, float(np.max(p1 / R[b])))
            if m > out.margin:
                out.margin, out.margin_rel = m, m / float(R[b[q]])
                best = ("wall", int(b[q]), int(w[q]), p0[q], p1[q], bound[q], R[b[q]])
    if best is not None:
        kind, bi, bj, p0, p1, bound, r = best
        if kind == "pair":
            who, pts = f"bodies ({bi}, {bj})", _engine_points(model, data, bi, bj)
        else:
            who = f"body {bi} / wall {model.wall_name[bj]}"
            pts = _engine_points(model, data, bi, -1 - bj)
        out.where = (f"{who}: p- {p0 / r:.6g} R -> p+ {p1 / r:.6g} R, bound {bound / r:.6g} R "
                     f"(R {r:.3g} m); engine contact points {pts}")  # fmt: skip
    return out


def _non_finite(data: Data) -> str:
    """Name of the first state array holding a NaN or an infinity, or ''."""
    names = ("body_x", "body_y", "body_angle", "body_vx", "body_vy", "body_omega", "wall_px",
             "wall_py", "wall_vx", "wall_vy", "contact_rn", "contact_rt")  # fmt: skip
    for name in names:
        if not np.all(np.isfinite(getattr(data, name))):
            return name
    return ""


StepFn = Callable[[Model, Data], None]


def run_scene(scene: Scene, budget_s: float = math.inf, step_fn: StepFn = step) -> Result:
    """Step the scene, checking the module docstring's criteria after each step; never raises.

    `step_fn` is the engine's step; tests pass a faulty one to check the monitor.
    """
    model, data = scene.model, scene.data
    res = Result(scene=scene.name, n_bodies=model.n_bodies, dt=model.dt, steps=scene.steps,
                 energy_check=scene.closed, note=scene.note)  # fmt: skip
    fails: dict[str, str] = {}
    its: list[int] = []
    t0 = time.perf_counter()
    e_prev = e_min = e_0 = kinetic_energy(model, data)
    res.energy_bound = ENERGY_RTOL + model.tolerance if scene.closed else 0.0
    scale = e_0 if e_0 > 0.0 else 1e-300
    rmin = float(model.body_radius.min())
    extent = float(np.max(np.abs(np.concatenate([data.body_x, data.body_y]))))
    round_off = ROUND_OFF * (extent + rmin)
    try:
        for k in range(1, scene.steps + 1):
            s0 = _State.of(data)
            step_fn(model, data)
            res.steps_done = k
            its.append(data.iterations)
            res.cap_steps += not data.converged
            bad = _non_finite(data)
            if bad:
                res.finite = False
                fails["finite"] = f"non-finite {bad} at step {k}"
                break
            chk = penetration_check(model, s0, data, round_off)
            res.max_pen_rel = max(res.max_pen_rel, chk.pen_rel)
            res.slack_rel = max(res.slack_rel, chk.slack / rmin)
            if chk.margin_rel > res.pen_margin_rel:
                res.pen_margin_rel, res.pen_margin_step = chk.margin_rel, k
                if chk.margin > 0.0:
                    res.worst = f"step {k}: {chk.where}"
            if chk.margin > 0.0 and "penetration" not in fails:
                fails["penetration"] = (
                    f"penetration beyond the bound at step {k}: by {chk.margin:.3g} m "
                    f"({chk.margin_rel:.3g} R)"
                )
                res.diagnostic = f"step {k}: {chk.where}"
            if scene.closed:
                e_k = kinetic_energy(model, data)
                res.energy_rise = max(res.energy_rise, (e_k - e_prev) / scale)
                creep = (e_k - e_min) / scale
                if creep > res.energy_creep:
                    res.energy_creep, res.energy_creep_step = creep, k
                if creep > res.energy_bound and "energy" not in fails:
                    fails["energy"] = (
                        f"kinetic energy rises at step {k}: {e_min:.6g} J (lowest so far) -> "
                        f"{e_k:.6g} J, {creep:.3g} E_0 > {res.energy_bound:.3g} E_0"
                    )
                e_prev, e_min = e_k, min(e_min, e_k)
            if time.perf_counter() - t0 > budget_s and k < scene.steps:
                fails["budget"] = (
                    f"wall-clock budget {budget_s:.0f} s exceeded at step {k}/{scene.steps}"
                )
                break
    except Exception as exc:  # reported, never raised: the matrix goes on
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        fails["exception"] = (
            f"{type(exc).__name__}: {exc} at step {res.steps_done + 1} "
            f"({tb.filename.rsplit('/', 1)[-1]}:{tb.lineno})"
        )
    res.wall_s = time.perf_counter() - t0
    if its:
        res.iterations_mean = float(np.mean(its))
        res.iterations_max = int(np.max(its))
        res.cap_share = res.cap_steps / len(its)
    if res.steps_done < scene.steps and not fails:
        fails["incomplete"] = f"stopped at step {res.steps_done}/{scene.steps}"
    res.status = "FAIL" if fails else "PASS"
    res.message = "; ".join(fails.values())
    return res


# ----------------------------------------------------------------------------- placements


def random_placement(diam: np.ndarray, width: float, height: float, seed: int,
                     tries: int = 20000) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Non-overlapping random positions in the box, largest grains first (RSA)."""
    rng = np.random.default_rng(seed)
    order = np.argsort(-diam, kind="stable")
    r = 0.5 * diam
    x = np.full(diam.size, np.nan)
    y = np.full(diam.size, np.nan)
    done = np.zeros(diam.size, bool)
    for b in order:
        for _ in range(tries):
            px = rng.uniform(r[b], width - r[b])
            py = rng.uniform(r[b], height - r[b])
            d2 = (x[done] - px) ** 2 + (y[done] - py) ** 2
            if np.all(d2 > (r[done] + r[b]) ** 2 * 1.0001):
                x[b], y[b] = px, py
                done[b] = True
                break
        else:
            raise RuntimeError(f"could not place grain {b} (d={diam[b]:.3g}) in the box")
    return x, y


def square_lattice(n: int, pitch: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Centres of n points of a square lattice of ``pitch`` filled row by row from
    (pitch/2, pitch/2), and the lattice's side (points per row)."""
    side = int(math.ceil(math.sqrt(n)))
    gx, gy = np.meshgrid(np.arange(side), np.arange(side))
    return (gx.ravel()[:n] + 0.5) * pitch, (gy.ravel()[:n] + 0.5) * pitch, side


def hex_lattice(
    rows: int, cols: int, pitch: float, x0: float, y0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centres of a triangular lattice (rows of `cols` points, odd rows shifted by pitch/2)."""
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    x = x0 + c * pitch + 0.5 * pitch * (r % 2)
    y = y0 + r * pitch * math.sqrt(3.0) / 2.0
    return x.ravel(), y.ravel()


def _disks(diam, **kw) -> Model:
    n = len(diam)
    walls = {
        k: kw.pop(k) for k in ("wall_name", "wall_normal", "wall_mode", "wall_mass") if k in kw
    }
    return make_model(shape=np.zeros(n), sides=np.zeros(n), diameter=diam, density=DENSITY,
                      **walls, **specs(**kw))  # fmt: skip


def _random_velocities(n: int, seed: int, speed: float, R: np.ndarray):
    rng = np.random.default_rng(seed + 1000)
    v = rng.normal(size=(n, 2)) * speed
    om = rng.normal(size=n) * speed / R
    return v[:, 0], v[:, 1], om


# ----------------------------------------------------------------------------- scenes


def settling(n: int = 150, steps: int = 300, dt: float = 1e-2, presettle: int = 0,
             seed: int = DEFAULT_SEED) -> Scene:  # fmt: skip
    """Polydisperse disks (d 2-3 cm) falling from a loose random placement onto a floor.

    With `presettle` > 0 the packing first settles for that many steps at dt = 1e-3 (set-up,
    not monitored) and the monitored steps then use `dt`.
    """
    rng = np.random.default_rng(seed)
    diam = rng.uniform(0.02, 0.03, n)
    width = 0.03 * max(4, int(math.sqrt(n)))
    height = 1.3 * np.sum(diam**2) / width * 2.2
    x, y = random_placement(diam, width, height, seed)
    walls = BOX_NAMES[:1] + BOX_NAMES[2:]  # no top wall
    kw = dict(wall_name=walls, wall_normal=BOX_NORMALS[:1] + BOX_NORMALS[2:], gravity=(0.0, -G),
              grain_grain=0.4, grain_wall=0.4)  # fmt: skip
    pts = np.delete(box_points(width, height), 1, axis=0)
    model = _disks(diam, dt=1e-3 if presettle else dt, **kw)
    data = make_data(model, x=x, y=y, wall_point=pts)
    for _ in range(presettle):
        step(model, data)
    if presettle:
        model = dataclasses.replace(model, dt=dt)
        data.contact_rn = data.contact_rn * (dt / 1e-3)  # warm start: same forces
        data.contact_rt = data.contact_rt * (dt / 1e-3)
    name = f"settle dt={dt:g}" + (" (settled)" if presettle else "")
    return Scene(name, model, data, steps, closed=False, note="gravity: not closed")


def closed_box(n: int = 250, steps: int = 400, mu: float = 0.4, ratio: float = 1.5,
               n_large: int = 0, speed: float = 1.0, fraction: float = 0.45,
               seed: int = DEFAULT_SEED, name: str = "") -> Scene:  # fmt: skip
    """Disks with random velocities in a fixed box, no gravity (closed: energy must not rise).

    Without `n_large`, diameters are uniform in [d, ratio d]; with it, `n_large` disks of
    diameter ratio x d among n - n_large disks of diameter d (a bidisperse mixture).
    """
    d = 0.01
    rng = np.random.default_rng(seed)
    if n_large:
        diam = np.concatenate([np.full(n_large, ratio * d), np.full(n - n_large, d)])
    else:
        diam = rng.uniform(d, ratio * d, n)
    side = math.sqrt(np.sum(np.pi * diam**2 / 4) / fraction)
    side = max(side, 1.2 * diam.max())
    x, y = random_placement(diam, side, side, seed)
    model = _disks(diam, wall_name=BOX_NAMES, wall_normal=BOX_NORMALS, grain_grain=mu,
                   grain_wall=mu, dt=1e-3)  # fmt: skip
    vx, vy, om = _random_velocities(n, seed, speed, 0.5 * diam)
    data = make_data(model, x=x, y=y, vx=vx, vy=vy, omega=om, wall_point=box_points(side, side))
    return Scene(name or f"closed box mu={mu:g}", model, data, steps, closed=True)


def mass_ratio_bed(n_small: int = 200, steps: int = 400, seed: int = DEFAULT_SEED) -> Scene:
    """Two heavy disks (mass ratio 1000: diameter ratio sqrt(1000)) dropped on a bed of light ones.

    Gravity; the bed is a loose random placement of small disks (d 5 mm, +-10%) in a box two
    heavy diameters wide; the heavy disks start just above it.
    """
    d = 0.005
    D = d * math.sqrt(1000.0)
    width = 2.05 * D
    rng = np.random.default_rng(seed)
    small = d * rng.uniform(0.9, 1.1, n_small)
    bed_h = np.sum(small**2) / width / 0.55
    xs, ys = random_placement(small, width, bed_h, seed)
    diam = np.concatenate([np.full(2, D), small])
    x = np.concatenate([[0.5 * D + 0.01 * D, 1.5 * D + 0.03 * D], xs])
    y = np.concatenate([[bed_h + 0.51 * D, bed_h + 0.55 * D], ys])
    walls = BOX_NAMES[:1] + BOX_NAMES[2:]
    normals = BOX_NORMALS[:1] + BOX_NORMALS[2:]
    model = _disks(diam, wall_name=walls, wall_normal=normals, gravity=(0.0, -G), grain_grain=0.4,
                   grain_wall=0.4, dt=1e-3)  # fmt: skip
    pts = np.delete(box_points(width, 1.0), 1, axis=0)
    data = make_data(model, x=x, y=y, wall_point=pts)
    return Scene("mass ratio 1000, gravity", model, data, steps, closed=False,
                 note="gravity: not closed")  # fmt: skip


def wall_impact(rows: int = 10, cols: int = 20, steps: int = 500, speed: float = 2.0,
                dt: float = 2e-4, seed: int = DEFAULT_SEED) -> Scene:  # fmt: skip
    """A dense triangular packing (d 1.9-2 cm, pitch 2 cm) hit by a wall moving at `speed`.

    No gravity. The left wall has an imposed velocity `speed` along +x and starts 1 mm
    from the packing; free space ahead of the packing exceeds the wall's travel, so the
    scene stays legal (the packing is shoved, never crushed against the far wall).
    """
    pitch = 0.02
    rng = np.random.default_rng(seed)
    x, y = hex_lattice(rows, cols, pitch, 0.5 * pitch + 0.001, 0.5 * pitch)
    n = x.size
    diam = pitch * rng.uniform(0.95, 0.999, n)
    travel = speed * dt * steps
    width = (cols + 1) * pitch + 0.001 + 1.5 * travel
    height = (rows - 1) * pitch * math.sqrt(3.0) / 2.0 + pitch
    model = _disks(diam, wall_name=BOX_NAMES, wall_normal=BOX_NORMALS,
                   wall_mode=[WALL_FIXED, WALL_FIXED, WALL_VELOCITY, WALL_FIXED], grain_grain=0.4,
                   grain_wall=0.4, dt=dt)  # fmt: skip
    wv = np.zeros((4, 2))
    wv[2, 0] = speed
    data = make_data(model, x=x, y=y, wall_point=box_points(width, height), wall_velocity=wv)
    return Scene(f"wall impact {speed:g} m/s", model, data, steps, closed=False,
                 note="imposed wall velocity: not closed")  # fmt: skip


def tall_column(n: int = 100, steps: int = 600, d: float = 0.02) -> Scene:
    """n equal disks stacked on a floor under gravity, touching, at rest."""
    model = _disks(np.full(n, d), wall_name=("floor",), wall_normal=[[0.0, 1.0]],
                   gravity=(0.0, -G), grain_grain=0.4, grain_wall=0.4, dt=1e-3)  # fmt: skip
    data = make_data(model, x=np.zeros(n), y=d / 2 + d * np.arange(n), wall_point=[[0.0, 0.0]])
    return Scene(f"column of {n} disks", model, data, steps, closed=False,
                 note="gravity: not closed")  # fmt: skip


def pentagon_jam(n: int = 100, steps: int = 600, sigma: float = 1e4, seed: int = DEFAULT_SEED,
                 recovery: float = 0.0, slop: float = 0.0) -> Scene:  # fmt: skip
    """Pentagons (d 2-3 cm) in a box compressed by a force-driven top wall to a jammed state.

    No gravity. Loose random placement (circumscribed circles apart); the top wall carries
    sigma x width (N) and has the mass of 10 grain layers.
    """
    rng = np.random.default_rng(seed)
    diam = rng.uniform(0.02, 0.03, n)
    cols = max(3, int(math.sqrt(n)))
    width = 0.031 * cols
    height = np.sum(diam**2) / width / 0.45
    x, y = random_placement(diam, width, height, seed)
    ang = rng.uniform(0.0, 2.0 * math.pi / 5.0, n)
    wall_mass = 10.0 * DENSITY * 0.025 * width
    model = make_model(
        shape=np.ones(n),
        sides=np.full(n, 5),
        diameter=diam,
        density=DENSITY,
        wall_name=BOX_NAMES,
        wall_normal=BOX_NORMALS,
        wall_mode=[WALL_FIXED, WALL_FORCE, WALL_FIXED, WALL_FIXED],
        wall_mass=[0.0, wall_mass, 0.0, 0.0],
        **specs(
            grain_grain=0.4,
            grain_wall=0.0,
            dt=1e-3,
            gap_recovery_time=recovery,
            gap_recovery_slop=slop,
        ),
    )
    data = make_data(model, x=x, y=y, angle=ang, wall_point=box_points(width, height),
                     wall_force=[0.0, sigma * width, 0.0, 0.0])  # fmt: skip
    return Scene("pentagons jammed by a force wall", model, data, steps, closed=False,
                 note="force-driven wall: not closed")  # fmt: skip


def initial_overlaps(rows: int = 14, cols: int = 14, steps: int = 400, overlap: float = 0.1,
                     speed: float = 0.05, seed: int = DEFAULT_SEED,
                     recovery: float = 0.0, slop: float = 0.0) -> Scene:  # fmt: skip
    """Equal disks on a triangular lattice, each neighbour pair and wall overlapping by 10% R.

    Pitch 2R - overlap R, walls overlap the outer disks by overlap R; small random velocities,
    no gravity, fixed walls (closed: IQS never pushes penetrations apart, so nothing may be
    expelled and the energy must not rise). With `recovery` T > 0 the position projection
    tries to push the overlaps out of a box too small for the grains (infeasible): it may
    only move them around, within criterion 2's trade term, and never add kinetic energy.
    """
    R = 0.01
    pitch = 2 * R - overlap * R
    x, y = hex_lattice(rows, cols, pitch, R - overlap * R, R - overlap * R)
    n = x.size
    width = float(x.max()) + R - overlap * R
    height = float(y.max()) + R - overlap * R
    model = _disks(np.full(n, 2 * R), wall_name=BOX_NAMES, wall_normal=BOX_NORMALS, grain_grain=0.4,
                   grain_wall=0.4, dt=1e-3, gap_recovery_time=recovery,
                   gap_recovery_slop=slop)  # fmt: skip
    vx, vy, om = _random_velocities(n, seed, speed, np.full(n, R))
    data = make_data(model, x=x, y=y, vx=vx, vy=vy, omega=om, wall_point=box_points(width, height))
    return Scene(f"initial overlaps {overlap:.0%} R", model, data, steps, closed=True)


def steady_piston(n: int = 200, steps: int = 3000, force: float = 100.0, seed: int = 1,
                  recovery: float = 0.0, slop: float = 0.0) -> Scene:  # fmt: skip
    """Disks (d 2-2.8 cm) in a box under a force-driven top piston (10 kg) for many steps."""
    rng = np.random.default_rng(seed)
    pitch = 0.03
    x, y, side = square_lattice(n, pitch)
    L = side * pitch
    diam = rng.uniform(0.02, 0.028, n)
    model = _disks(diam, wall_name=BOX_NAMES, wall_normal=BOX_NORMALS,
                   wall_mode=[WALL_FIXED, WALL_FORCE, WALL_FIXED, WALL_FIXED],
                   wall_mass=[0.0, 10.0, 0.0, 0.0], grain_grain=0.4, grain_wall=0.0, dt=1e-3,
                   gap_recovery_time=recovery, gap_recovery_slop=slop)  # fmt: skip
    pts = box_points(L, L + 0.01)
    data = make_data(model, x=x, y=y, wall_point=pts, wall_force=[0.0, force, 0.0, 0.0])
    return Scene(f"steady piston {steps} steps", model, data, steps, closed=False,
                 note="force-driven wall: not closed")  # fmt: skip


@dataclass(frozen=True)
class Case:
    """A scene of the matrix: its builder, full-size and small arguments, wall-clock budget."""

    name: str
    build: Callable[..., Scene]
    full: dict
    small: dict
    budget_s: float

    def scene(self, small: bool = False) -> Scene:
        """Build the scene (full size, or the test suite's small version), named as the case."""
        sc = self.build(**(self.small if small else self.full))
        sc.name = self.name
        return sc


R1000 = math.sqrt(1000.0)  # diameter ratio of a mass ratio 1000

# Engine bugs this matrix found, reported to the lead (case name -> what fails).
# "pentagons jammed" (one vertex-edge point per polygon pair) was fixed in
# collide_polygon.polygon_polygon: every vertex within alert of the other polygon has a point.
KNOWN_ENGINE_BUGS: dict[str, str] = {}

CASES = (
    Case("settle dt=1e-2", settling, dict(n=300, steps=400, dt=1e-2),
         dict(n=30, steps=200, dt=1e-2), 60.0),
    Case("settle dt=1e-6", settling, dict(n=300, steps=500, dt=1e-6, presettle=800),
         dict(n=30, steps=200, dt=1e-6, presettle=150), 60.0),
    Case("friction 0", closed_box, dict(n=400, steps=800, mu=0.0), dict(n=40, steps=200, mu=0.0),
         60.0),
    Case("friction 1", closed_box, dict(n=400, steps=800, mu=1.0), dict(n=40, steps=200, mu=1.0),
         60.0),
    Case("size ratio 10", closed_box, dict(n=400, steps=800, ratio=10.0, n_large=10),
         dict(n=40, steps=200, ratio=10.0, n_large=3), 60.0),
    Case("mass ratio 1000", closed_box,
         dict(n=400, steps=800, ratio=R1000, n_large=2, fraction=0.4),
         dict(n=40, steps=200, ratio=R1000, n_large=1, fraction=0.3), 60.0),
    Case("mass ratio 1000 bed", mass_ratio_bed, dict(n_small=300, steps=600),
         dict(n_small=40, steps=200), 90.0),
    Case("wall impact 2 m/s", wall_impact, dict(rows=12, cols=25, steps=600),
         dict(rows=4, cols=6, steps=200), 60.0),
    Case("column of disks", tall_column, dict(n=100, steps=1500), dict(n=20, steps=200), 90.0),
    Case("pentagons jammed", pentagon_jam, dict(n=150, steps=800), dict(n=16, steps=200), 120.0),
    Case("initial overlaps", initial_overlaps, dict(rows=18, cols=18, steps=500),
         dict(rows=5, cols=5, steps=200), 60.0),
    Case("steady piston", steady_piston, dict(n=200, steps=3000), dict(n=30, steps=300), 120.0),
    # the position projection (solver.gap_recovery_time, the study's 0.05 s)
    Case("initial overlaps, projected", initial_overlaps,
         dict(rows=18, cols=18, steps=500, recovery=0.05),
         dict(rows=5, cols=5, steps=200, recovery=0.05), 60.0),
    Case("pentagons jammed, projected", pentagon_jam, dict(n=150, steps=800, recovery=0.05),
         dict(n=16, steps=200, recovery=0.05), 120.0),
    Case("steady piston, projected", steady_piston, dict(n=200, steps=3000, recovery=0.05),
         dict(n=30, steps=300, recovery=0.05), 120.0),
    # with the study's slop, 1e-4 m (solver.gap_recovery_slop)
    Case("initial overlaps, projected beyond a slop", initial_overlaps,
         dict(rows=18, cols=18, steps=500, recovery=0.05, slop=1e-4),
         dict(rows=5, cols=5, steps=200, recovery=0.05, slop=1e-4), 60.0),
    Case("pentagons jammed, projected beyond a slop", pentagon_jam,
         dict(n=150, steps=800, recovery=0.05, slop=1e-4),
         dict(n=16, steps=200, recovery=0.05, slop=1e-4), 120.0),
    Case("steady piston, projected beyond a slop", steady_piston,
         dict(n=200, steps=3000, recovery=0.05, slop=1e-4),
         dict(n=30, steps=300, recovery=0.05, slop=1e-4), 120.0),
)  # fmt: skip
