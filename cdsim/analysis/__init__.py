r"""Run -> the study's curves: stress, strain, fabric and force anisotropies.

Contract
--------
The analysis reads *tables only* (it never imports the engine): a run object
with ``run.steps`` (DataFrame, one row per record: ``step``, ``time``,
``stage``, optionally ``stage_kind``, ``iterations``, ``residual``,
``n_contacts``), ``run.contacts(k)``, ``run.bodies(k)``, ``run.walls(k)``
(DataFrames of record ``k``, columns as in ``docs/contract.md``) and ``run.config``
(the parsed config: ``density``, ``stages``, ``name``). :func:`cdsim.read_run`
returns such an object; :class:`TableRun` builds one from in-memory tables
(tests, scripts). Everything is vectorised with numpy: the only Python loops
run over records, rattler-removal passes and histogram bins, never over contacts.

Public API: :func:`analyze_record` (one record -> dict), :func:`curves`
(run -> DataFrame, one row per record), :func:`select_records`,
:func:`polar_table`, :func:`force_pdf_table`, :func:`summary_table`,
:func:`analyze_run` (run -> CSV tables in a directory), :func:`analyze_file`,
:func:`merge_contacts`, :func:`grain_areas`, :func:`diagnostics`,
:func:`contact_sum_anisotropies`, :func:`grouped_anisotropies`, :class:`TableRun`.

Conventions and definitions
---------------------------
*Compression positive* for stresses and for the strains e1, e2; the volumetric
strain follows ``docs/protocol.md`` (dilation positive).

Contacts. A table row is a contact *point*: normal n = (nx, ny) from i to j,
tangent t = (-ny, nx), force on j by i  f = fn n + ft t, branch vector l from
i's centre to j's (to the contact point for a wall, j = -1 - w). An edge-edge
contact is two rows sharing ``contact``; :func:`merge_contacts` turns them into
one contact whose force is the resultant F = sum (fn n + ft t), whose normal is
the (normalised) common normal, with fn = F.n, ft = F.t. A contact is
*force-carrying* when its (merged) fn > 0. Fabric, force statistics,
coordination and counts by kind use force-carrying merged contacts; fabric and
force anisotropies use grain-grain contacts only (j >= 0).

Box and strains. From the walls (by ``name`` left/right/bottom/top, or else by
the direction of their normal): l = x_right - x_left, h = y_top - y_bottom,
V = l h (a scene without four walls falls back to the grains' bounding box,
x +- d/2, and has no wall stress). Reference record 0 (:func:`reference_record`):
the state the first stage of kind ``biaxial`` starts from, i.e. the record just
before its first record (the last step of every stage is recorded, so this is
the end of the isotropic compaction; the strains then agree with the engine's
stopping rule ``until: {eq: ...}``); the first biaxial record if the run starts
with it, the first record if there is no biaxial stage::

    e1 = -ln(h / h0)        (vertical, compression positive)
    e2 = -ln(l / l0)        (lateral, compression positive)
    eq = e1 - e2            (shear strain)
    ep = ln(V / V0) = ln(1 + dV/V0) = -(e1 + e2)   (dilation positive)

Records before the reference (isotropic compaction) are measured against the
same reference, so their strains are usually negative (the box was larger).

Solid fraction phi = sum of grain areas / V; a disk of diameter d has area
pi d^2 / 4, a regular n-gon of circumscribed diameter d (n/2)(d/2)^2 sin(2 pi/n).

Stress (internal, from contacts): sigma_ab = (1/V) sum_rows f_a l_b over every
contact row, walls included (rows with zero force contribute nothing; the sum
is linear, so edge-edge rows need no merging). It is symmetrised,
s_xy = (sigma_xy + sigma_yx)/2, and its principal values s1 >= s2 give
p = (s1 + s2)/2, q = (s1 - s2)/2, q/p; theta_sigma is the major direction.
Wall stress: F_w = (fx, fy).(nx, ny) is the normal force of wall w on the
grains (positive when pushing), sxx_walls = (F_left + F_right)/(2 h),
syy_walls = (F_bottom + F_top)/(2 l), p_walls = (sxx + syy)/2,
q_walls = |syy - sxx|/2, q_over_p_walls = |syy - sxx|/(syy + sxx). In
equilibrium both stresses are equal (the virial theorem on the box).

Fabric: F_ab = (1/Nc) sum_c n_a n_b (trace 1), a = 2 (F1 - F2), theta_a its
major direction in [0, pi). Normals with density P(theta) = (1 + a0 cos 2(theta
- theta_a))/pi give F = I/2 + (a0/4) [[cos 2theta_a, sin 2theta_a],
[sin 2theta_a, -cos 2theta_a]], so a = a0 exactly.

Force anisotropies (docs/protocol.md): with the contact direction theta = atan2(ny, nx)
mod pi and the mean forces <fn>(theta), <ft>(theta) of the contacts of
direction theta (pi-periodic; swapping i and j flips n and t and leaves fn, ft
unchanged),

    H(n)_ab = int_0^pi <fn>(theta) n_a n_b dtheta,
    H(t)_ab = int_0^pi <ft>(theta) n_a t_b dtheta.

They are evaluated on ``nbins`` bins of [0, pi) (default 36, width 5 degrees):
<fn>(theta) is the mean of the bin's contacts (an empty bin takes the periodic
linear interpolation of its neighbours' means) and the integral is the midpoint
rule on the bin centres, its deviatoric part divided by sin(dtheta)/dtheta to
undo the bin averaging (:func:`directional_tensor`), so the fitted forms below
are integrated exactly and uniform forces give exactly a_n = a_t = 0 whatever
P(theta). The fits <fn>(theta) = <f> (1 + a_n cos 2(theta - theta_n)) give

    H(n) = (pi <f> / 2) (I + (a_n / 2) R(theta_n)),
    R(x) = [[cos 2x, sin 2x], [sin 2x, -cos 2x]],

so a_n = 2 (H(n)1 - H(n)2)/(H(n)1 + H(n)2) = 4 r_n / tr H(n) is exact
(r = sqrt(((T_xx - T_yy)/2)^2 + T_xy^2) the deviatoric radius of a tensor).

**Sign of a_t.** We use the convention of Radjai, Azema et al.:
<ft>(theta) = -<f> a_t sin 2(theta - theta_t) (the study writes the fit without
the minus sign; this only fixes which way a_t is counted). Then H(t) is
symmetric and traceless, H(t) = (pi <f> a_t / 4) R(theta_t), and
2 (H(t)1 - H(t)2)/(H(n)1 + H(n)2) = |a_t|. We compute r_t and the major
direction theta_t of the symmetric part of H(t) and set

    a_t = sign(cos 2(theta_t - theta_n)) * 4 r_t / tr H(n),

i.e. a_t > 0 when the tangential forces' major direction is that of the normal
forces (friction mobilised so that it adds to the deviatoric stress, the case
of a sheared packing: under vertical compression ft > 0 at theta = 45 degrees,
ft = f t being the force on the upper-right grain j), a_t < 0 when they are at
right angles. With coaxial tensors this is what makes, to first order,
q/p = (a + a_n + a_t)/2 (``prediction``). The branch-length anisotropy a_l
(``al``) uses <l>(theta), the mean branch length |l| by normal direction, as
a_n uses <fn>; ``prediction4`` = (a + a_l + a_n + a_t)/2.

**The cross term** (``prediction_cross``). With the three fitted forms,
coaxial, and a constant branch length l, the stress is exact to all orders in
the anisotropies: sigma_ab = n_c l int_0^pi P(theta) (fn n_a n_b + ft t_a n_b)
dtheta with P = (1 + a cos 2 theta)/pi, n = (cos, sin), t = (-sin, cos).
The trace is n_c l <f> (1/pi) int (1 + a cos 2theta)(1 + a_n cos 2theta) =
n_c l <f> (1 + a a_n / 2); the deviator sigma_11 - sigma_22 takes cos 2theta
from n n and, from t n, t_1 n_1 - t_2 n_2 = -sin 2theta times
ft = -<f> a_t sin 2theta, so (1/pi) int (1 + a cos 2theta)[(1 + a_n cos 2theta)
cos 2theta + a_t sin^2 2theta] = (a + a_n + a_t)/2 (the cubic terms average to
zero). Hence q/p = (a + a_n + a_t) / (2 + a a_n): the first-order
``prediction`` drops the a a_n of the mean stress, which matters when both
are large (pentagons: a 0.43, a_n 0.54 in the residual state, an 11 % larger
p than first order).

Coordination: z = 2 Nc / N with Nc the force-carrying grain-grain contacts
(edge-edge counted once) and N the grains. Rattlers are removed *iteratively*:
a grain with fewer than 2 force-carrying contacts (wall contacts included) is
removed with its contacts, and again until none is left; z_nr = 2 Nc' / N'
over the remaining grains. ``share_edge_edge`` and ``share_vertex_edge`` are the
shares of each kind among force-carrying polygon-polygon contacts.

Diagnostics (issue 16): per-kind anisotropies and convention variants.
:func:`diagnostics` adds, for the question "does a convention decide the
pentagons' fabric anisotropy?", the following; each is computed on the
record's contacts exactly like a, an, at above unless said otherwise.

*By contact kind* (suffix ``_ve`` vertex-edge, ``_ee`` edge-edge): a_k,
theta_a_k, an_k, theta_n_k, at_k, theta_t_k are the reference anisotropies
(fabric, bin-mean H(n), H(t)) of the force-carrying grain-grain merged
contacts of kind k alone; an_sum_k, theta_n_sum_k, at_sum_k, theta_t_sum_k
the contact-sum ones (below).
Shares: c_k = ``share_<kind>`` (of the contacts, as before) and w_k =
``fn_share_<kind>`` = sum_k fn / sum fn (of the normal force), both over the
polygon-polygon contacts. For a packing of polygons only, the grain-grain
contacts are exactly the two families, and with the anisotropy vector
z = a e^{2 i theta} of a tensor (modulus an anisotropy, argument twice its
major direction; coaxial families: add the signed moduli, an anisotropy at
right angles counting negative) *what sums exactly* is:

- the fabric tensors with the contact shares: F = c_ve F_ve + c_ee F_ee, so
  a e^{2i theta_a} = c_ve a_ve e^{2i theta_a_ve} + c_ee a_ee e^{2i theta_a_ee};
- the contact-sum force tensors with the contact shares, Fn = sum c_k Fn_k,
  Ft = sum c_k Ft_k (Fn = <fn n n>, Ft = <ft sym(n t)>); normalised by their
  traces <fn>, the normal-force shares: the combined (a + a_n) vectors and
  the at_sum vectors add with w_k, z_fn = sum w_k z_fn,k, z_t = sum w_k z_t,k,
  hence (coaxial) at_sum = sum w_k at_sum_k and an_sum = sum w_k an_sum_k +
  sum (w_k - c_k) a_k: a family carrying more than its share of the force
  passes its fabric into the total's force anisotropy;
- the bin-mean tensors H(n), H(t) do *not* add with fixed weights in
  general: the total's bin mean combines the kinds' bin means with each bin's
  own shares N_k(theta)/N(theta). Only when these equal c_k in every bin (the
  families share their direction histogram) is H = sum c_k H_k, so the an
  and at vectors add with the weights c_k tr H_k / tr H. The per-kind an_k,
  at_k are each family's own force anisotropies (forces per contact of that
  kind, by direction), not parts of the total.

*Conventions* (total, all grain-grain contacts; ``a_<v>``, ``an_<v>``,
``at_<v>``, bin-mean unless said): ``_pts`` contact points instead of merged
pairs (every force-carrying row, fn > fmin, with its own normal and forces:
an edge-edge pair counts twice); ``_pts_listed`` every listed row;
``_listed`` every listed merged pair, fn <= fmin too (the narrow phase's
neighbours within the alert distance); ``_nr`` rattlers removed (the
contacts between grains that survive the removal of z_nr; the reference
keeps them). Contact-sum force tensors (``an_sum``, ``at_sum``,
:func:`contact_sum_anisotropies`): no direction bins,

    a + an_sum = |z_fn|,  z_fn = 4 d(Fn)/tr Fn,   an_sum = |z_fn - z_a|,
    at_sum = +-|z_t|,     z_t = 4 d(Ft)/tr Fn,

with d(T) = (T_xx - T_yy)/2 + i T_xy, z_a = 4 d(F), theta_n_sum, theta_t_sum
their directions and at_sum > 0 when theta_t_sum is along Fn's major
direction. With the fitted forms an_sum = (a + a_n)/(1 + a a_n/2) - a, at_sum
= a_t/(1 + a a_n/2): below the bin-mean values when a and a_n are large
(a = a_n = 0.5: an_sum = 0.389), and ``prediction_sum`` = (a + an_sum +
at_sum)/2 is q/p exactly for a constant branch length. Branch-vector frame
(``_bv``): the direction is that of the branch vector, u = l/|l|,
theta_l = atan2(l_y, l_x) mod pi, and the force components are taken along
and across it, f_l = f.u, f_lt = f.u_perp with u_perp = (-u_y, u_x): a_bv from
<u u>, an_bv, at_bv, al_bv from the bin means <f_l>(theta_l), <f_lt>(theta_l),
<|l|>(theta_l) exactly as a, an, at, al from n, fn, ft, |l| (theta_a_bv,
theta_n_bv their directions). Then sigma = (1/V) sum |l| (f_l u u + f_lt u_perp u)
has the contact-frame form with n -> u, so q/p = (a_bv + al_bv + an_bv +
at_bv)/2 to first order holds for polygons, whose l is not along n; for disks
u = n and the _bv values are the reference ones.

*Compaction state.* ``q_over_p`` is from the full internal stress tensor
(principal values, s_xy included); ``q_over_p_axes`` = |s_yy - s_xx| /
(s_xx + s_yy) of the same tensor without s_xy is what frictionless walls can
measure (``q_over_p_walls`` equals it in equilibrium): a locked-in s_xy shows
as q_over_p > q_over_p_axes. ``summary.csv`` (:func:`summary_table`) gives
every curves.csv column at the end of the isotropic compaction
(``isotropic_end``), the peak, the residual record, the last record and the
mean over the residual state (``residual_mean``: biaxial records with eq >=
``RESIDUAL_EQ_MIN`` = 0.25; directions averaged as doubled angles).

Inertia number (GDR MiDi form, as docs/protocol.md says): I = |de1/dt| <d> sqrt(rho/p)
with <d> the number-mean grain diameter, rho the config's density, p the
internal mean stress and de1/dt = -(dh/dt)/h the finite-difference derivative
of e1 in time (``numpy.gradient``, within each contiguous block of records of
one stage); NaN where undefined (a one-record block, p <= 0, no density).
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

NBINS = 36
"""Default number of direction bins over [0, pi) (5 degrees each)."""

KIND_NAMES = ("disk-disk", "disk-wall", "vertex-edge", "edge-edge", "polygon-wall", "polygon-disk")
WALL_NAMES = ("left", "right", "bottom", "top")
RESIDUAL_EQ = 0.3
"""Shear strain of the 'residual' record (docs/protocol.md: around eq = 0.3)."""
RESIDUAL_EQ_MIN = 0.25
"""The residual state of summary.csv's ``residual_mean``: biaxial records with eq >= 0.25."""

CONTRACT_COLUMNS = (
    "step",
    "time",
    "stage",
    "e1",
    "e2",
    "eq",
    "ep",
    "phi",
    "p",
    "q",
    "q_over_p",
    "q_over_p_walls",
    "a",
    "an",
    "at",
    "prediction",
    "z",
    "n_contacts",
    "inertia_number",
    "iterations",
)
"""The columns docs/contract.md requires in curves.csv, in this order (first)."""

_KIND_COUNT_COLUMNS = tuple("n_" + k.replace("-", "_") for k in KIND_NAMES)

# ---------------------------------------------------------------------------
# In-memory run
# ---------------------------------------------------------------------------


class TableRun:
    """A run held in memory, with the interface of :func:`cdsim.read_run`'s object.

    ``steps``: DataFrame, one row per record; ``contacts``, ``bodies``,
    ``walls``: lists of DataFrames (one per record, or a single DataFrame used
    for every record); ``config``: dict (``density``, ``stages``, ``name``).
    """

    def __init__(
        self,
        steps: pd.DataFrame,
        contacts: Sequence[pd.DataFrame] | pd.DataFrame,
        bodies: Sequence[pd.DataFrame] | pd.DataFrame,
        walls: Sequence[pd.DataFrame] | pd.DataFrame,
        config: dict | None = None,
    ) -> None:
        self.steps = steps.reset_index(drop=True)
        n = len(self.steps)
        self._tables = {}
        for name, tab in (("contacts", contacts), ("bodies", bodies), ("walls", walls)):
            tabs = [tab] * n if isinstance(tab, pd.DataFrame) else list(tab)
            if len(tabs) != n:
                raise ValueError(f"{name}: {len(tabs)} tables for {n} records")
            self._tables[name] = tabs
        self.config = dict(config or {})

    def contacts(self, k: int) -> pd.DataFrame:
        """Contact table of record k."""
        return self._tables["contacts"][k]

    def bodies(self, k: int) -> pd.DataFrame:
        """Body table of record k."""
        return self._tables["bodies"][k]

    def walls(self, k: int) -> pd.DataFrame:
        """Wall table of record k."""
        return self._tables["walls"][k]


# ---------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------


def _strings(values: Any) -> np.ndarray:
    """Column -> numpy array of str (decodes bytes, maps integer kind codes)."""
    arr = np.asarray(values)
    if arr.size == 0:
        return arr.astype(str)
    if arr.dtype.kind in "iu":
        return np.asarray(KIND_NAMES, dtype=object)[arr].astype(str)
    if arr.dtype.kind == "S":
        return np.char.decode(arr, "utf-8").astype(str)
    if arr.dtype == object and isinstance(arr.flat[0], bytes):
        return np.array([v.decode("utf-8") for v in arr], dtype=str)
    return arr.astype(str)


def _col(df: pd.DataFrame, name: str, default: float = 0.0) -> np.ndarray:
    """Column as float array, or a constant array when absent."""
    if name in df.columns:
        return df[name].to_numpy(dtype=float)
    return np.full(len(df), default, dtype=float)


def principal(txx: float, tyy: float, txy: float) -> tuple[float, float, float]:
    """Principal values and major direction of the symmetric 2x2 tensor [[txx, txy], [txy, tyy]].

    t1,2 = (txx + tyy)/2 +- r with r = sqrt(((txx - tyy)/2)^2 + txy^2);
    theta = atan2(2 txy, txx - tyy)/2 mod pi, the direction of t1. Returns (t1, t2, theta).
    """
    m = 0.5 * (txx + tyy)
    r = math.hypot(0.5 * (txx - tyy), txy)
    theta = (0.5 * math.atan2(2.0 * txy, txx - tyy)) % math.pi
    return m + r, m - r, theta


def grain_areas(bodies: pd.DataFrame) -> np.ndarray:
    """Areas (N,) of the grains: pi d^2/4 for a disk, (n/2)(d/2)^2 sin(2 pi/n) for an n-gon.

    A body is a polygon when ``sides`` >= 3 (or, without ``sides``, when ``shape`` is
    "polygon"); ``diameter`` is the circumscribed diameter.
    """
    d = _col(bodies, "diameter")
    r = 0.5 * d
    n = _body_sides(bodies)
    poly = n >= 3
    area = math.pi * r * r
    nn = np.where(poly, n, 3.0)
    area = np.where(poly, 0.5 * nn * r * r * np.sin(2.0 * math.pi / nn), area)
    return area


def _body_sides(bodies: pd.DataFrame) -> np.ndarray:
    """Number of sides (N,) of each body, 0 for disks."""
    if "sides" in bodies.columns:
        return bodies["sides"].to_numpy(dtype=float)
    if "shape" in bodies.columns:
        shape = _strings(bodies["shape"].to_numpy())
        if np.any(shape == "polygon"):
            raise ValueError("bodies: polygons without a 'sides' column")
    return np.zeros(len(bodies))


# ---------------------------------------------------------------------------
# Walls, box
# ---------------------------------------------------------------------------


def wall_rows(walls: pd.DataFrame) -> dict[str, int]:
    """Row position of the left, right, bottom and top walls (those found).

    By ``name`` when the names are left/right/bottom/top, otherwise by normal
    (pointing towards the grains): left nx > 0.7, right nx < -0.7, bottom
    ny > 0.7, top ny < -0.7 (the first such wall).
    """
    out: dict[str, int] = {}
    if walls is None or len(walls) == 0:
        return out
    if "name" in walls.columns:
        names = _strings(walls["name"].to_numpy())
        for w in WALL_NAMES:
            hit = np.flatnonzero(names == w)
            if hit.size:
                out[w] = int(hit[0])
    if len(out) == 4:
        return out
    nx, ny = _col(walls, "nx"), _col(walls, "ny")
    tests = {"left": nx > 0.7, "right": nx < -0.7, "bottom": ny > 0.7, "top": ny < -0.7}
    for w, mask in tests.items():
        hit = np.flatnonzero(mask)
        if w not in out and hit.size:
            out[w] = int(hit[0])
    return out


def box(walls: pd.DataFrame, bodies: pd.DataFrame | None = None) -> dict[str, float]:
    """Box and wall stress of one record.

    Returns x_left, x_right, y_bottom, y_top, l = x_right - x_left,
    h = y_top - y_bottom, V = l h, the walls' normal forces F_<wall> =
    (fx, fy).(nx, ny) (force by the wall on the grains, positive pushing),
    sxx_walls = (F_left + F_right)/(2h), syy_walls = (F_bottom + F_top)/(2l),
    p_walls, q_walls = |syy - sxx|/2, q_over_p_walls = |syy - sxx|/(syy + sxx).
    Without four walls the box is the grains' bounding box (x +- d/2) and the
    wall stress is NaN.
    """
    rows = wall_rows(walls)
    out = {k: math.nan for k in ("x_left", "x_right", "y_bottom", "y_top")}
    forces = {f"F_{w}": math.nan for w in WALL_NAMES}
    if rows:
        x, y = _col(walls, "x"), _col(walls, "y")
        fx, fy = _col(walls, "fx", math.nan), _col(walls, "fy", math.nan)
        nx, ny = _col(walls, "nx"), _col(walls, "ny")
        for w, r in rows.items():
            if w in ("left", "right"):
                out[f"x_{w}"] = float(x[r])
            else:
                out[f"y_{w}"] = float(y[r])
            forces[f"F_{w}"] = float(fx[r] * nx[r] + fy[r] * ny[r])
    if len(rows) < 4 and bodies is not None and len(bodies):
        bx, by, r = _col(bodies, "x"), _col(bodies, "y"), 0.5 * _col(bodies, "diameter")
        fallback = {
            "x_left": np.min(bx - r),
            "x_right": np.max(bx + r),
            "y_bottom": np.min(by - r),
            "y_top": np.max(by + r),
        }
        for k, v in fallback.items():
            if math.isnan(out[k]):
                out[k] = float(v)
    l = out["x_right"] - out["x_left"]
    h = out["y_top"] - out["y_bottom"]
    sxx = (forces["F_left"] + forces["F_right"]) / (2.0 * h) if h > 0 else math.nan
    syy = (forces["F_bottom"] + forces["F_top"]) / (2.0 * l) if l > 0 else math.nan
    pw = 0.5 * (sxx + syy)
    qw = 0.5 * abs(syy - sxx)
    out.update(l=l, h=h, V=l * h, **forces)
    out.update(
        sxx_walls=sxx,
        syy_walls=syy,
        p_walls=pw,
        q_walls=qw,
        q_over_p_walls=qw / pw if pw > 0 else math.nan,
    )
    return out


# ---------------------------------------------------------------------------
# Contacts
# ---------------------------------------------------------------------------


def merge_contacts(contacts: pd.DataFrame) -> pd.DataFrame:
    """One row per contact: all the points of a polygon pair merged into one.

    Input: a contact table (rows = contact points). Two convex polygons touch
    once, so every polygon-polygon row (edge-edge or vertex-edge) of a pair is
    merged into one contact, grouped by the unordered pair (i, j): the two
    points of an edge-edge contact, and the extra vertex-edge points the
    narrow phase gives every vertex within the alert distance (a corner lodged
    in a corner). The merged kind is edge-edge (a double contact) if any of
    its rows is, or if two or more of its points carry force (two faces
    pressed along a length, tilted beyond the narrow phase's 1e-3 rad
    parallel tolerance), else vertex-edge (a simple contact). Output columns:
    i, j, kind, x, y (mean point), nx, ny
    (normalised sum of the rows' normals, the common normal), fn, ft
    (projections of the resultant F = sum (fn n + ft t) on the merged n and t),
    lx, ly (first row's: the pair shares it), gap (min), points (rows merged).
    Other rows pass through unchanged. Order: other rows, then merged contacts.
    """
    out = _merged_arrays(contacts)
    return pd.DataFrame({c: out[c] for c in _MERGED_COLUMNS})


_MERGED_COLUMNS = ("i", "j", "kind", "x", "y", "nx", "ny", "fn", "ft", "lx", "ly", "gap", "points")


def _merged_arrays(contacts: pd.DataFrame) -> dict[str, np.ndarray]:
    """:func:`merge_contacts` as a dict of column arrays (no DataFrame built).

    Also ``row_multi`` (one per input row): the row is one of two or more points
    merged into one contact.
    """
    n = len(contacts)
    kind = _strings(contacts["kind"].to_numpy()) if n else np.zeros(0, dtype=str)
    cols = {
        "i": contacts["i"].to_numpy(dtype=np.int64) if n else np.zeros(0, np.int64),
        "j": contacts["j"].to_numpy(dtype=np.int64) if n else np.zeros(0, np.int64),
    }
    for c in ("x", "y", "nx", "ny", "fn", "ft", "lx", "ly"):
        cols[c] = _col(contacts, c)
    cols["gap"] = _col(contacts, "gap", math.nan)
    is_ee = kind == "edge-edge"
    ee = is_ee | (kind == "vertex-edge")
    single = ~ee
    out = {c: v[single] for c, v in cols.items()}
    out["kind"] = kind[single]
    out["points"] = np.ones(int(single.sum()), np.int64)
    row_multi = np.zeros(n, dtype=bool)  # per row: one of several points of a merged pair
    if ee.any():
        i, j = cols["i"][ee], cols["j"][ee]
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        key = lo * (int(hi.max()) + 2) + hi
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        m = first.size
        inv = inv.ravel()

        def add(v: np.ndarray) -> np.ndarray:
            return np.bincount(inv, weights=v, minlength=m)

        nx, ny, fn, ft = (cols[c][ee] for c in ("nx", "ny", "fn", "ft"))
        fx = add(fn * nx - ft * ny)
        fy = add(fn * ny + ft * nx)
        sx, sy = add(nx), add(ny)
        norm = np.hypot(sx, sy)
        norm[norm == 0] = 1.0
        mnx, mny = sx / norm, sy / norm
        cnt = np.bincount(inv, minlength=m)
        gap = np.full(m, np.inf)
        np.minimum.at(gap, inv, cols["gap"][ee])
        merged = {
            "i": cols["i"][ee][first],
            "j": cols["j"][ee][first],
            "x": add(cols["x"][ee]) / cnt,
            "y": add(cols["y"][ee]) / cnt,
            "nx": mnx,
            "ny": mny,
            "fn": fx * mnx + fy * mny,
            "ft": -fx * mny + fy * mnx,
            "lx": cols["lx"][ee][first],
            "ly": cols["ly"][ee][first],
            "gap": gap,
            "kind": np.where(
                (add(is_ee[ee].astype(float)) > 0) | (add((fn > 0).astype(float)) >= 2),
                "edge-edge",
                "vertex-edge",
            ),
            "points": cnt.astype(np.int64),
        }
        out = {c: np.concatenate([out[c], merged[c]]) for c in out}
        row_multi[ee] = cnt[inv] >= 2
    out["row_multi"] = row_multi
    return out


def contact_angles(nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """Direction theta = atan2(ny, nx) mod pi in [0, pi) of normals (N,) -> (N,)."""
    theta = np.mod(np.arctan2(ny, nx), math.pi)
    theta[theta >= math.pi] = 0.0
    return theta


def _bins(theta: np.ndarray, nbins: int) -> np.ndarray:
    """Bin index (N,) of directions in [0, pi) on nbins equal bins."""
    k = np.floor(theta * (nbins / math.pi)).astype(np.int64)
    return np.clip(k, 0, nbins - 1)


def bin_means(theta: np.ndarray, values: np.ndarray, nbins: int = NBINS) -> np.ndarray:
    """Mean (nbins,) of values (N,) over the contacts of each direction bin of [0, pi).

    Empty bins are filled by periodic linear interpolation between the occupied
    bins' means (``numpy.interp`` with period pi); all NaN for no contact.
    """
    if theta.size == 0:
        return np.full(nbins, math.nan)
    k = _bins(theta, nbins)
    count = np.bincount(k, minlength=nbins)
    occ = count > 0
    means = np.full(nbins, math.nan)
    means[occ] = np.bincount(k, weights=values, minlength=nbins)[occ] / count[occ]
    if not occ.all():
        centres = (np.arange(nbins) + 0.5) * (math.pi / nbins)
        means[~occ] = np.interp(centres[~occ], centres[occ], means[occ], period=math.pi)
    return means


def directional_tensor(
    theta: np.ndarray, values: np.ndarray, tensor: str, nbins: int = NBINS
) -> tuple[float, float, float]:
    """int_0^pi <v>(theta) T(theta) dtheta on nbins bins, as (T_xx, T_yy, T_xy_sym).

    theta (N,) directions in [0, pi), values (N,) per contact; T = n n
    (``tensor="nn"``) or the symmetric part of n t (``"nt"``: [[-n_x n_y,
    (n_x^2 - n_y^2)/2], [., n_x n_y]]), n = (cos, sin), t = (-sin, cos).

    <v>(theta) is the bin mean m_k (:func:`bin_means`) and the integral the
    midpoint rule on the bin centres theta_k, dtheta = pi/nbins:

        T = dtheta sum_k m_k [T0 + T2(theta_k) / s],   s = sin(dtheta)/dtheta,

    with T0 = I/2 (``nn``) or 0 (``nt``) the isotropic part of T(theta) and T2 its
    second harmonic (T has no other). The midpoint rule is exact for these trig
    polynomials; averaging <v> over a bin multiplies its second harmonic by s
    (0.99873 for 36 bins), which the 1/s undoes, so a fitted form
    <v> = v0 (1 + b cos 2(theta - theta0)) gives its exact integral and a
    constant <v> an exactly isotropic (``nn``) or zero (``nt``) tensor.
    NaN for no contact.
    """
    if tensor not in ("nn", "nt"):
        raise ValueError("tensor must be 'nn' or 'nt'")
    if theta.size == 0:
        return math.nan, math.nan, math.nan
    dth = math.pi / nbins
    m = bin_means(theta, values, nbins)
    centres = (np.arange(nbins) + 0.5) * dth
    c2, s2 = np.cos(2.0 * centres), np.sin(2.0 * centres)
    corr = dth / math.sin(dth)  # 1/s
    if tensor == "nn":  # n n = I/2 + (1/2) [[cos 2t, sin 2t], [sin 2t, -cos 2t]]
        iso = 0.5 * dth * np.sum(m)
        dxx = 0.5 * dth * corr * np.sum(m * c2)
        dxy = 0.5 * dth * corr * np.sum(m * s2)
    else:  # sym(n t) = (1/2) [[-sin 2t, cos 2t], [cos 2t, sin 2t]]
        iso = 0.0
        dxx = -0.5 * dth * corr * np.sum(m * s2)
        dxy = 0.5 * dth * corr * np.sum(m * c2)
    return float(iso + dxx), float(iso - dxx), float(dxy)


def anisotropies(
    nx: np.ndarray,
    ny: np.ndarray,
    fn: np.ndarray,
    ft: np.ndarray,
    length: np.ndarray | None = None,
    nbins: int = NBINS,
) -> dict[str, float]:
    """Fabric and force (and branch-length) anisotropies of grain-grain contacts (N,).

    Fabric F = (1/N) sum n n: a = 2 (F1 - F2), theta_a. H(n) and H(t) by
    :func:`directional_tensor` with v = fn and v = ft: an = 4 r_n / tr H(n),
    theta_n; at = sign(cos 2(theta_t - theta_n)) 4 r_t / tr H(n), theta_t the
    major direction of sym H(t) (module docstring: <ft> = -<f> a_t sin 2(theta -
    theta_t)); al = 4 r_l / tr L with L built like H(n) from v = |l|
    (``length``), theta_l. Also f_mean = mean fn, ft_mean_abs = mean |ft|,
    and the fabric components F_xx, F_yy, F_xy.
    """
    nan = math.nan
    out = dict.fromkeys(
        ("a", "theta_a", "F_xx", "F_yy", "F_xy", "an", "theta_n", "at", "theta_t", "al"), nan
    )
    out.update(theta_l=nan, f_mean=nan, ft_mean_abs=nan)
    if nx.size == 0:
        return out
    fxx, fyy, fxy = float(np.mean(nx * nx)), float(np.mean(ny * ny)), float(np.mean(nx * ny))
    f1, f2, th = principal(fxx, fyy, fxy)
    out.update(a=2.0 * (f1 - f2), theta_a=th, F_xx=fxx, F_yy=fyy, F_xy=fxy)
    out.update(f_mean=float(np.mean(fn)), ft_mean_abs=float(np.mean(np.abs(ft))))
    theta = contact_angles(nx, ny)
    hn = directional_tensor(theta, fn, "nn", nbins)
    ht = directional_tensor(theta, ft, "nt", nbins)
    trn = hn[0] + hn[1]
    if trn > 0:
        n1, n2, thn = principal(*hn)
        t1, t2, tht = principal(*ht)
        sign = 1.0 if math.cos(2.0 * (tht - thn)) >= 0.0 else -1.0
        out.update(an=2.0 * (n1 - n2) / trn, theta_n=thn)
        out.update(at=sign * 2.0 * (t1 - t2) / trn, theta_t=tht)
    if length is not None:
        hl = directional_tensor(theta, length, "nn", nbins)
        trl = hl[0] + hl[1]
        if trl > 0:
            l1, l2, thl = principal(*hl)
            out.update(al=2.0 * (l1 - l2) / trl, theta_l=thl)
    return out


def _class_sums(
    nx: np.ndarray,
    ny: np.ndarray,
    fn: np.ndarray,
    ft: np.ndarray,
    length: np.ndarray,
    cls: np.ndarray,
    ncls: int,
    nbins: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Sums per class of contacts, everything the anisotropies need (they are linear).

    Returns mom (8, C): count, sum nx^2, ny^2, nx ny, fn, fn cos 2theta,
    fn sin 2theta, ft sin 2theta, ft cos 2theta; and bins (4, C, nbins): count,
    sum fn, ft, length per direction bin of [0, pi).
    """
    xx, yy, xy = nx * nx, ny * ny, nx * ny
    c2 = xx - yy
    s2 = 2.0 * xy

    def s(v: np.ndarray) -> np.ndarray:
        return np.bincount(cls, weights=v, minlength=ncls)

    mom = np.stack(
        [
            np.bincount(cls, minlength=ncls).astype(float),
            s(xx),
            s(yy),
            s(xy),
            s(fn),
            s(fn * c2),
            s(fn * s2),
            s(ft * s2),
            s(ft * c2),
        ]
    )
    # direction bins as _bins(contact_angles(nx, ny)), with cheaper operations
    theta = np.arctan2(ny, nx)
    theta = np.where(theta < 0.0, theta + math.pi, theta)
    theta[theta >= math.pi] = 0.0
    k = (theta * (nbins / math.pi)).astype(np.int64)
    np.minimum(k, nbins - 1, out=k)
    key = cls * nbins + k
    size = ncls * nbins

    def b(v: np.ndarray | None) -> np.ndarray:
        return np.bincount(key, weights=v, minlength=size).reshape(ncls, nbins)

    bins = np.stack([b(None).astype(float), b(fn), b(ft), b(length)])
    return mom, bins


def _anisotropies_from_sums(mom: np.ndarray, bins: np.ndarray) -> dict[str, np.ndarray]:
    """The keys of :func:`grouped_anisotropies` from class sums (:func:`_class_sums`), (P,)."""
    nan = math.nan
    nbins = bins.shape[2]
    cnt = mom[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(cnt > 0, 1.0 / cnt, nan)
        fxx, fyy, fxy = mom[1] * inv, mom[2] * inv, mom[3] * inv
        fmean = mom[4] * inv
        out = {
            "a": 2.0 * np.hypot(fxx - fyy, 2.0 * fxy),
            "theta_a": (0.5 * np.arctan2(2.0 * fxy, fxx - fyy)) % math.pi,
            "F_xx": fxx,
            "F_yy": fyy,
            "F_xy": fxy,
            "f_mean": fmean,
        }
        # contact-sum tensors (complex anisotropy vectors, contact_sum_anisotropies)
        za = 2.0 * ((fxx - fyy) + 2j * fxy)
        tr = np.where(fmean > 0, fmean, nan)
        zfn = 2.0 * (mom[5] + 1j * mom[6]) * inv / tr
        zt = 2.0 * (-mom[7] + 1j * mom[8]) * inv / tr
        zn = zfn - za
        tht_s = (0.5 * np.angle(zt)) % math.pi
        thfn = (0.5 * np.angle(zfn)) % math.pi
        sign_s = np.where(np.cos(2.0 * (tht_s - thfn)) >= 0.0, 1.0, -1.0)
        ok = np.isfinite(zn)
        out["an_sum"] = np.where(ok, np.abs(zn), nan)
        out["theta_n_sum"] = np.where(ok, (0.5 * np.angle(zn)) % math.pi, nan)
        out["at_sum"] = np.where(ok, sign_s * np.abs(zt), nan)
        out["theta_t_sum"] = np.where(ok, tht_s, nan)

        # bin-mean directional tensors (directional_tensor)
        bc = bins[0]
        dth = math.pi / nbins
        centres = (np.arange(nbins) + 0.5) * dth
        cc, sc = np.cos(2.0 * centres), np.sin(2.0 * centres)
        corr = dth / math.sin(dth)
        gaps = np.flatnonzero((bc == 0).any(axis=1) & (cnt > 0))

        def means(v: np.ndarray) -> np.ndarray:
            m = v / bc
            for gi in gaps:
                occ = bc[gi] > 0
                m[gi, ~occ] = np.interp(centres[~occ], centres[occ], m[gi, occ], period=math.pi)
            return m

        mfn, mft, ml = means(bins[1]), means(bins[2]), means(bins[3])
        trn = dth * np.sum(mfn, axis=1)  # tr H(n) = 2 iso
        dxx = 0.5 * dth * corr * (mfn @ cc)
        dxy = 0.5 * dth * corr * (mfn @ sc)
        txx = -0.5 * dth * corr * (mft @ sc)
        txy = 0.5 * dth * corr * (mft @ cc)
        pos = trn > 0
        thn = (0.5 * np.arctan2(dxy, dxx)) % math.pi
        tht = (0.5 * np.arctan2(txy, txx)) % math.pi
        sign = np.where(np.cos(2.0 * (tht - thn)) >= 0.0, 1.0, -1.0)
        out["an"] = np.where(pos, 4.0 * np.hypot(dxx, dxy) / trn, nan)
        out["theta_n"] = np.where(pos, thn, nan)
        out["at"] = np.where(pos, sign * 4.0 * np.hypot(txx, txy) / trn, nan)
        out["theta_t"] = np.where(pos, tht, nan)
        trl = dth * np.sum(ml, axis=1)
        lxx = 0.5 * dth * corr * (ml @ cc)
        lxy = 0.5 * dth * corr * (ml @ sc)
        posl = trl > 0
        out["al"] = np.where(posl, 4.0 * np.hypot(lxx, lxy) / trl, nan)
        out["theta_l"] = np.where(posl, (0.5 * np.arctan2(lxy, lxx)) % math.pi, nan)
    empty = ~(cnt > 0)
    for v in out.values():
        v[empty] = nan
    return out


def grouped_anisotropies(
    nx: np.ndarray,
    ny: np.ndarray,
    fn: np.ndarray,
    ft: np.ndarray,
    length: np.ndarray,
    group: np.ndarray,
    ngroups: int,
    nbins: int = NBINS,
) -> dict[str, np.ndarray]:
    """:func:`anisotropies` and :func:`contact_sum_anisotropies` of several populations at once.

    Contacts (N,) with ``group`` (N,) in [0, ngroups). Every quantity is a ratio
    of sums over a population's contacts (moments for the fabric and the
    contact-sum tensors, per-bin counts and sums for the bin means), so the sums
    are taken per group by ``bincount`` in one pass (:func:`_class_sums`) and
    the anisotropies follow by the formulas of the two functions (same bins,
    interpolation of empty bins, 1/s correction). Returns arrays (ngroups,)
    under the keys of :func:`anisotropies` (a, theta_a, F_xx, F_yy, F_xy, an,
    theta_n, at, theta_t, al, theta_l, f_mean) and of
    :func:`contact_sum_anisotropies` (an_sum, theta_n_sum, at_sum,
    theta_t_sum); NaN for an empty group.
    """
    group = np.asarray(group, dtype=np.int64)
    return _anisotropies_from_sums(*_class_sums(nx, ny, fn, ft, length, group, int(ngroups), nbins))


def contact_sum_anisotropies(
    nx: np.ndarray, ny: np.ndarray, fn: np.ndarray, ft: np.ndarray
) -> dict[str, float]:
    """Force anisotropies from contact-sum (force-weighted) tensors, contacts (N,).

    Fn = (1/N) sum fn n n and Ft = (1/N) sum ft sym(n t) (sums over the contacts,
    no direction bins), F = (1/N) sum n n. With d(T) = (T_xx - T_yy)/2 + i T_xy
    the deviator of a symmetric 2x2 tensor as a complex number (|d| = r, arg d
    = 2 theta_major; per contact d(n n) = (cos 2theta + i sin 2theta)/2,
    d(sym(n t)) = (-sin 2theta + i cos 2theta)/2), the anisotropy vectors
    z_a = 4 d(F) (modulus a), z_fn = 4 d(Fn) / tr Fn (modulus the combined
    a + a_n), z_t = 4 d(Ft) / tr Fn give

        an_sum = |z_fn - z_a|,  theta_n_sum = arg(z_fn - z_a)/2,
        at_sum = sign(cos 2(theta_t_sum - theta_fn)) |z_t|,  theta_t_sum = arg(z_t)/2,

    theta_fn = arg(z_fn)/2 (the sign's reference is the major direction of Fn,
    defined even when a_n vanishes). Coaxial, this is the usual a_n = 2 (Fn1 -
    Fn2)/(Fn1 + Fn2) - a and a_t = 2 (G1 - G2)/tr Fn - (a + a_n), G = Fn + Ft.
    With the fitted forms of the module docstring (P, <fn>, <ft> coaxial)
    an_sum = (a + a_n)/(1 + a a_n/2) - a and at_sum = a_t/(1 + a a_n/2), lower
    than the bin-mean a_n, a_t when a and a_n are large, and a + an_sum + at_sum
    = |z_fn + z_t| = 2 q/p exactly for a constant branch length. NaN without
    contacts or without a positive <fn>.
    """
    res = grouped_anisotropies(nx, ny, fn, ft, np.zeros_like(nx), np.zeros(nx.size, np.int64), 1)
    return {k: float(res[k][0]) for k in ("an_sum", "theta_n_sum", "at_sum", "theta_t_sum")}


KIND_SUFFIXES = {"vertex-edge": "ve", "edge-edge": "ee"}
"""Contact kinds with their own anisotropies, and the suffix of their columns."""

VARIANT_SUFFIXES = ("pts", "pts_listed", "listed", "nr", "bv")
"""Suffixes of the convention variants of a, an, at (see :func:`diagnostics`)."""

_PER_KIND_KEYS = (
    "a",
    "theta_a",
    "an",
    "theta_n",
    "at",
    "theta_t",
    "an_sum",
    "theta_n_sum",
    "at_sum",
    "theta_t_sum",
)


def diagnostics(
    rows: dict[str, np.ndarray],
    merged: dict[str, np.ndarray],
    carry: np.ndarray,
    kept: np.ndarray | None,
    nbins: int = NBINS,
    fmin: float = 0.0,
) -> dict[str, float]:
    """Per-kind anisotropies and the convention variants of a, an, at (issue 16).

    ``rows``: the record's contact rows (points) as arrays j, nx, ny, fn, ft,
    row_multi (M,); ``merged``: :func:`_merged_arrays` of them, arrays j, kind,
    nx, ny, fn, ft, lx, ly, points (K,); ``carry`` (K,): merged fn > fmin; ``kept``: the rattler
    removal's mask over the force-carrying grain-grain merged contacts, in
    their order (None: the ``_nr`` keys are NaN). Keys (module docstring,
    "Diagnostics"):

    - per kind, k = ve (vertex-edge), ee (edge-edge), over the force-carrying
      grain-grain merged contacts of that kind, the reference convention
      (:func:`anisotropies`): a_k, theta_a_k, an_k, theta_n_k, at_k, theta_t_k,
      and the contact-sum ones (:func:`contact_sum_anisotropies`) an_sum_k,
      theta_n_sum_k, at_sum_k, theta_t_sum_k; fn_share_vertex_edge,
      fn_share_edge_edge: each kind's share of the sum of fn over the
      polygon-polygon contacts;
    - the total in other conventions: ``_pts`` contact points (rows) instead
      of merged pairs (force-carrying rows, fn > fmin); ``_pts_listed`` every
      listed row; ``_listed`` every listed merged pair (fn <= fmin too); ``_nr``
      rattlers removed (contacts between grains that survive
      :func:`_remove_rattlers`); ``_sum`` contact-sum force tensors (an_sum,
      theta_n_sum, at_sum, theta_t_sum, prediction_sum = (a + an_sum +
      at_sum)/2); ``_bv`` the branch-vector frame (a_bv, an_bv, at_bv, al_bv,
      theta_a_bv, theta_n_bv).

    Vectorised: each contact falls in one class (merged pair: kind x idle,
    loaded or loaded and kept x one or several points; a point of a pair of
    several: idle or loaded; branch frame), the sums are taken per class in one
    pass (:func:`_class_sums`) and a population's sums are the sums of its
    classes (a one-point pair stands for its point in ``_pts``).
    """
    nan = math.nan
    gg = merged["j"] >= 0
    A = {c: merged[c][gg] for c in ("nx", "ny", "fn", "ft", "kind", "points")}
    ca = carry[gg]
    kcode = np.full(ca.size, 2, np.int64)  # 0 vertex-edge, 1 edge-edge, 2 other
    for code, kind in enumerate(KIND_SUFFIXES):
        kcode[A["kind"] == kind] = code
    state = ca.astype(np.int64)  # 0 idle, 1 loaded, 2 loaded and kept
    have_nr = kept is not None and kept.size == int(ca.sum())
    if have_nr:
        state[np.flatnonzero(ca)[kept]] = 2
    multi = (A["points"] >= 2).astype(np.int64)
    cls_a = 3 * kcode + state + 9 * multi  # 18 classes
    # the points of merged pairs of several points; a one-point pair is its own row
    rr = (rows["j"] >= 0) & rows["row_multi"]
    R = {c: rows[c][rr] for c in ("nx", "ny", "fn", "ft")}
    cls_r = 18 + (R["fn"] > fmin).astype(np.int64)  # 18 idle point, 19 loaded point
    # branch-vector frame of the loaded merged pairs: u = l/|l|, f.u, f.u_perp
    B = {c: merged[c][gg][ca] for c in ("nx", "ny", "fn", "ft", "lx", "ly")}
    length = np.hypot(B["lx"], B["ly"])
    ok = length > 0
    ln = length[ok]
    ux, uy = B["lx"][ok] / ln, B["ly"][ok] / ln
    nx, ny, fn, ft = (B[c][ok] for c in ("nx", "ny", "fn", "ft"))
    fx, fy = fn * nx - ft * ny, fn * ny + ft * nx
    ncls = 21
    mom, bins = _class_sums(
        np.concatenate([A["nx"], R["nx"], ux]),
        np.concatenate([A["ny"], R["ny"], uy]),
        np.concatenate([A["fn"], R["fn"], fx * ux + fy * uy]),
        np.concatenate([A["ft"], R["ft"], fy * ux - fx * uy]),
        np.concatenate([np.zeros(ca.size + cls_r.size), ln]),
        np.concatenate([cls_a, cls_r, np.full(ln.size, 20, np.int64)]),
        ncls,
        nbins,
    )

    def classes(kinds=(0, 1, 2), states=(0, 1, 2), multis=(0, 1)) -> list[int]:
        return [3 * k + s + 9 * m for k in kinds for s in states for m in multis]

    members = {
        "total": classes(states=(1, 2)),
        "ve": classes(kinds=(0,), states=(1, 2)),
        "ee": classes(kinds=(1,), states=(1, 2)),
        "pts": classes(states=(1, 2), multis=(0,)) + [19],
        "pts_listed": classes(multis=(0,)) + [18, 19],
        "listed": classes(),
        "nr": classes(states=(2,)) if have_nr else [],
        "bv": [20],
    }
    names = list(members)
    M = np.zeros((len(names), ncls))
    for p, cl in enumerate(members.values()):
        M[p, cl] = 1.0
    res = _anisotropies_from_sums(mom @ M.T, np.einsum("qcb,pc->qpb", bins, M))
    at = {p: {k: float(v[q]) for k, v in res.items()} for q, p in enumerate(names)}

    out: dict[str, float] = {}
    for suf in KIND_SUFFIXES.values():
        for k in _PER_KIND_KEYS:
            out[f"{k}_{suf}"] = at[suf][k]
    fsum = {kind: float(mom[4] @ M[names.index(suf)]) for kind, suf in KIND_SUFFIXES.items()}
    tot = sum(fsum.values())
    for kind in KIND_SUFFIXES:
        out["fn_share_" + kind.replace("-", "_")] = fsum[kind] / tot if tot > 0 else nan
    for suf in VARIANT_SUFFIXES:
        for k in ("a", "an", "at"):
            out[f"{k}_{suf}"] = at[suf][k]
    t = at["total"]
    for k in ("an_sum", "theta_n_sum", "at_sum", "theta_t_sum"):
        out[k] = t[k]
    out["prediction_sum"] = 0.5 * (t["a"] + t["an_sum"] + t["at_sum"])
    out.update(al_bv=at["bv"]["al"], theta_a_bv=at["bv"]["theta_a"], theta_n_bv=at["bv"]["theta_n"])
    return out


def _remove_rattlers(
    i: np.ndarray, j: np.ndarray, iw: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Iterative rattler removal.

    i, j (M,) grain-grain force-carrying contacts, iw (W,) grains of
    force-carrying wall contacts, n grains. Returns (alive (n,) bool, kept (M,)
    bool): grains with >= 2 contacts among kept ones after repeated removal.
    """
    alive = np.ones(n, dtype=bool)
    while True:
        kept = alive[i] & alive[j]
        deg = np.bincount(i[kept], minlength=n) + np.bincount(j[kept], minlength=n)
        deg += np.bincount(iw[alive[iw]], minlength=n)
        new = alive & (deg >= 2)
        if np.array_equal(new, alive):
            return alive, kept
        alive = new


def analyze_record(
    contacts: pd.DataFrame,
    bodies: pd.DataFrame,
    walls: pd.DataFrame,
    nbins: int = NBINS,
    fmin: float = 0.0,
) -> dict[str, float]:
    """Everything measured on one record, as a flat dict of floats.

    Inputs: the record's contact (rows = points), body and wall tables. A contact
    is force-carrying when its merged fn > ``fmin``. Keys: box and wall stress
    (see :func:`box`), phi, mean_diameter, n_grains; internal stress sxx, syy,
    sxy (symmetrised), s1, s2, p, q, q_over_p, theta_sigma; fabric and
    anisotropies (see :func:`anisotropies`), prediction = (a + an + at)/2,
    prediction4 = (a + al + an + at)/2, prediction_cross = (a + an + at)/(2 + a an);
    z = 2 Nc/N, z_nr, n_rattlers,
    n_contacts = Nc, n_wall_contacts, n_<kind> (force-carrying merged contacts
    of each kind), share_edge_edge, share_vertex_edge (among polygon-polygon
    contacts, NaN without them); q_over_p_axes; the keys of :func:`diagnostics`.
    Definitions: module docstring.
    """
    nan = math.nan
    out: dict[str, float] = {}
    bx = box(walls, bodies)
    out.update(bx)
    n = len(bodies)
    area = grain_areas(bodies)
    V = bx["V"]
    out["phi"] = float(area.sum() / V) if V > 0 else nan
    d = _col(bodies, "diameter")
    out["mean_diameter"] = float(d.mean()) if n else nan
    out["n_grains"] = n

    # internal stress: every row, f = fn n + ft t, sigma_ab = (1/V) sum f_a l_b
    nx, ny = _col(contacts, "nx"), _col(contacts, "ny")
    fn, ft = _col(contacts, "fn"), _col(contacts, "ft")
    lx, ly = _col(contacts, "lx"), _col(contacts, "ly")
    fx, fy = fn * nx - ft * ny, fn * ny + ft * nx
    if V > 0:
        sxx = float(np.sum(fx * lx) / V)
        syy = float(np.sum(fy * ly) / V)
        sxy = float(0.5 * (np.sum(fx * ly) + np.sum(fy * lx)) / V)
        s1, s2, ths = principal(sxx, syy, sxy)
    else:
        sxx = syy = sxy = s1 = s2 = ths = nan
    p, q = 0.5 * (s1 + s2), 0.5 * (s1 - s2)
    out.update(sxx=sxx, syy=syy, sxy=sxy, s1=s1, s2=s2, p=p, q=q, theta_sigma=ths)
    out["q_over_p"] = q / p if p > 0 else nan

    # merged, force-carrying contacts
    mc = _merged_arrays(contacts)
    carry = mc["fn"] > fmin
    kinds = mc["kind"][carry]
    i = mc["i"][carry]
    j = mc["j"][carry]
    gg = j >= 0
    for kname, col in zip(KIND_NAMES, _KIND_COUNT_COLUMNS):
        out[col] = int(np.count_nonzero(kinds == kname))
    n_ve, n_ee = out["n_vertex_edge"], out["n_edge_edge"]
    out["share_edge_edge"] = n_ee / (n_ve + n_ee) if n_ve + n_ee else nan
    out["share_vertex_edge"] = n_ve / (n_ve + n_ee) if n_ve + n_ee else nan
    nc = int(gg.sum())
    out["n_contacts"] = nc
    out["n_wall_contacts"] = int((~gg).sum())
    out["z"] = 2.0 * nc / n if n else nan
    kept = None
    if n:
        alive, kept = _remove_rattlers(i[gg], j[gg], i[~gg], n)
        n_alive = int(alive.sum())
        out["z_nr"] = 2.0 * int(kept.sum()) / n_alive if n_alive else nan
        out["n_rattlers"] = n - n_alive
    else:
        out["z_nr"], out["n_rattlers"] = nan, 0

    sel = np.flatnonzero(carry)[gg]
    g = {c: mc[c][sel] for c in ("nx", "ny", "fn", "ft", "lx", "ly")}
    an = anisotropies(g["nx"], g["ny"], g["fn"], g["ft"], np.hypot(g["lx"], g["ly"]), nbins=nbins)
    out.update(an)
    out["prediction"] = 0.5 * (an["a"] + an["an"] + an["at"])
    out["prediction4"] = 0.5 * (an["a"] + an["al"] + an["an"] + an["at"])
    out["prediction_cross"] = (an["a"] + an["an"] + an["at"]) / (2.0 + an["a"] * an["an"])
    out["q_over_p_axes"] = abs(syy - sxx) / (sxx + syy) if sxx + syy > 0 else nan
    jr = contacts["j"].to_numpy(dtype=np.int64) if len(contacts) else np.zeros(0, np.int64)
    rows = dict(j=jr, nx=nx, ny=ny, fn=fn, ft=ft, row_multi=mc["row_multi"])
    out.update(diagnostics(rows, mc, carry, kept, nbins, fmin))
    return out


def grain_contacts(contacts: pd.DataFrame, fmin: float = 0.0) -> pd.DataFrame:
    """Force-carrying (fn > fmin) grain-grain contacts of a table, edge-edge merged."""
    mc = merge_contacts(contacts)
    keep = (mc["fn"].to_numpy() > fmin) & (mc["j"].to_numpy() >= 0)
    return mc[keep].reset_index(drop=True)


# ---------------------------------------------------------------------------
# Whole run
# ---------------------------------------------------------------------------


def stage_kinds(run: Any) -> np.ndarray:
    """Stage kind of each record (R,): ``steps.stage_kind`` or else the config's stages.

    "" where unknown.
    """
    steps = run.steps
    if "stage_kind" in steps.columns:
        return _strings(steps["stage_kind"].to_numpy())
    stages = (getattr(run, "config", None) or {}).get("stages") or []
    kinds = {str(s.get("name")): str(s.get("kind", "")) for s in stages if isinstance(s, dict)}
    names = _strings(steps["stage"].to_numpy()) if "stage" in steps.columns else []
    return np.array([kinds.get(s, "") for s in names], dtype=str)


def reference_record(kinds: np.ndarray) -> int:
    """Strain reference: the record before the first of kind "biaxial" (the state the
    biaxial stage starts from), the first biaxial record if it is record 0, else 0.

    kinds (R,): stage kind of each record (:func:`stage_kinds`).
    """
    hit = np.flatnonzero(np.asarray(kinds) == "biaxial")
    return max(int(hit[0]) - 1, 0) if hit.size else 0


def inertia_number(
    time: np.ndarray,
    e1: np.ndarray,
    p: np.ndarray,
    mean_diameter: np.ndarray,
    density: float,
    blocks: np.ndarray | None = None,
) -> np.ndarray:
    """I = |de1/dt| <d> sqrt(rho / p) per record (R,) (GDR MiDi form).

    de1/dt by ``numpy.gradient`` of e1 over time within each contiguous block of
    equal ``blocks`` labels (the stage); NaN for a one-record block, equal
    times, p <= 0 or a missing density.
    """
    time = np.asarray(time, float)
    e1 = np.asarray(e1, float)
    n = time.size
    rate = np.full(n, math.nan)
    if blocks is None:
        blocks = np.zeros(n)
    blocks = np.asarray(blocks)
    starts = np.flatnonzero(np.r_[True, blocks[1:] != blocks[:-1]]) if n else np.zeros(0, int)
    ends = np.r_[starts[1:], n]
    with np.errstate(divide="ignore", invalid="ignore"):
        for s, e in zip(starts, ends):
            if e - s >= 2:
                rate[s:e] = np.gradient(e1[s:e], time[s:e])
        rho = float(density) if density is not None else math.nan
        p = np.asarray(p, float)
        val = np.abs(rate) * np.asarray(mean_diameter, float) * np.sqrt(rho / p)
    val[~np.isfinite(val) | ~(p > 0)] = math.nan
    return val


def curves(
    run: Any,
    nbins: int = NBINS,
    fmin: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
) -> pd.DataFrame:
    """One row per record (R rows) of the study's curves.

    Columns: the contract's (``CONTRACT_COLUMNS``, first, in order), then
    stage_kind, residual, and every key of :func:`analyze_record`. Strains are
    relative to :func:`reference_record`; ``inertia_number`` by
    :func:`inertia_number`; ``iterations`` and ``residual`` copied from
    ``run.steps`` (NaN if absent). ``progress(k, R)`` is called after each record.
    """
    steps = run.steps.reset_index(drop=True)
    nrec = len(steps)
    rows = []
    for k in range(nrec):
        rows.append(analyze_record(run.contacts(k), run.bodies(k), run.walls(k), nbins, fmin))
        if progress is not None:
            progress(k, nrec)
    rec = pd.DataFrame(rows)
    df = pd.DataFrame(
        {
            "step": steps["step"].to_numpy() if "step" in steps else np.arange(nrec),
            "time": _col(steps, "time", math.nan),
            "stage": _strings(steps["stage"].to_numpy()) if "stage" in steps else "",
        }
    )
    kinds = stage_kinds(run) if nrec else np.zeros(0, dtype=str)
    df["stage_kind"] = kinds
    if nrec == 0:
        return pd.DataFrame(columns=list(CONTRACT_COLUMNS) + ["stage_kind"])
    r0 = reference_record(kinds)
    with np.errstate(divide="ignore", invalid="ignore"):
        h, l, V = rec["h"].to_numpy(), rec["l"].to_numpy(), rec["V"].to_numpy()
        df["e1"] = -np.log(h / h[r0])
        df["e2"] = -np.log(l / l[r0])
        df["eq"] = df["e1"] - df["e2"]
        df["ep"] = np.log(V / V[r0])
    for c in ("phi", "p", "q", "q_over_p", "q_over_p_walls", "a", "an", "at", "prediction"):
        df[c] = rec[c].to_numpy()
    df["z"] = rec["z"].to_numpy()
    df["n_contacts"] = rec["n_contacts"].to_numpy()
    density = (getattr(run, "config", None) or {}).get("density")
    df["inertia_number"] = inertia_number(
        df["time"].to_numpy(),
        df["e1"].to_numpy(),
        df["p"].to_numpy(),
        rec["mean_diameter"].to_numpy(),
        density if density is not None else math.nan,
        blocks=df["stage"].to_numpy(),
    )
    df["iterations"] = _col(steps, "iterations", math.nan)
    df["residual"] = _col(steps, "residual", math.nan)
    extra = [c for c in rec.columns if c not in df.columns]
    df = pd.concat([df, rec[extra]], axis=1)
    first = list(CONTRACT_COLUMNS) + ["stage_kind", "residual"]
    return df[first + [c for c in df.columns if c not in first]]


def select_records(cv: pd.DataFrame, eq_residual: float = RESIDUAL_EQ) -> dict[str, int]:
    """The records the tables and figures show, label -> row of ``cv`` (curves()).

    ``isotropic_end``: last record of kind isotropic; ``peak``: max q/p among
    biaxial records; ``residual``: biaxial record with eq closest to
    ``eq_residual`` (the last record without a biaxial stage); ``last``: the last
    record. Labels whose record does not exist are left out.
    """
    out: dict[str, int] = {}
    n = len(cv)
    if n == 0:
        return out
    kinds = cv["stage_kind"].to_numpy().astype(str) if "stage_kind" in cv else np.full(n, "")
    iso = np.flatnonzero(kinds == "isotropic")
    if iso.size:
        out["isotropic_end"] = int(iso[-1])
    bi = np.flatnonzero(kinds == "biaxial")
    qp = cv["q_over_p"].to_numpy(dtype=float)
    if bi.size and np.isfinite(qp[bi]).any():
        out["peak"] = int(bi[np.nanargmax(qp[bi])])
    eq = cv["eq"].to_numpy(dtype=float)
    if bi.size and np.isfinite(eq[bi]).any():
        out["residual"] = int(bi[np.nanargmin(np.abs(eq[bi] - eq_residual))])
    else:
        out["residual"] = n - 1
    out["last"] = n - 1
    return out


def summary_table(cv: pd.DataFrame, eq_min: float = RESIDUAL_EQ_MIN) -> pd.DataFrame:
    """Every column of ``cv`` (:func:`curves`) at the chosen records, plus the residual mean.

    One row per label of :func:`select_records` (isotropic_end: the end of the
    compaction; peak, residual, last), then ``residual_mean``: the mean over the
    biaxial records with eq >= ``eq_min`` (left out when there is none). Leading
    columns: label, record (row of curves.csv; NaN for the mean), n_records
    (1, or the records averaged). In the mean, columns named ``theta_*`` are
    directions, averaged as doubled angles (arg of the mean of e^{2i theta}, /2,
    in [0, pi)); text columns keep their value when it is common to the records,
    else "".
    """
    rows = []
    for label, k in select_records(cv).items():
        row = {"label": label, "record": k, "n_records": 1}
        row.update(cv.iloc[k].to_dict())
        rows.append(row)
    kinds = cv["stage_kind"].astype(str).to_numpy() if "stage_kind" in cv else np.full(len(cv), "")
    eq = cv["eq"].to_numpy(dtype=float) if len(cv) else np.zeros(0)
    res = cv[(kinds == "biaxial") & (eq >= eq_min)]
    if len(res):
        row = {"label": "residual_mean", "record": math.nan, "n_records": len(res)}
        for c in cv.columns:
            col = res[c]
            if not pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col):
                vals = col.astype(str).unique()
                row[c] = vals[0] if len(vals) == 1 else ""
            elif c.startswith("theta_"):
                v = col.to_numpy(dtype=float)
                v = v[np.isfinite(v)]
                z = np.mean(np.exp(2j * v)) if v.size else complex(math.nan, math.nan)
                row[c] = (0.5 * math.atan2(z.imag, z.real)) % math.pi
            else:
                row[c] = float(col.astype(float).mean())
        rows.append(row)
    cols = ["label", "record", "n_records"] + list(cv.columns)
    return pd.DataFrame(rows, columns=cols)


def polar_table(contacts: pd.DataFrame, nbins: int = NBINS, fmin: float = 0.0) -> pd.DataFrame:
    """Direction histograms of force-carrying grain-grain contacts, nbins rows.

    Bins of [0, pi) of width pi/nbins: theta_lo, theta_hi, theta_mid (rad),
    count, p_theta = count / (Nc dtheta) (so int_0^pi P = 1), fn_mean,
    ft_mean (mean forces in the bin, NaN when empty), fn_over_f = fn_mean / <fn>
    (<fn> over all contacts), l_mean (mean branch length).
    """
    g = grain_contacts(contacts, fmin)
    dth = math.pi / nbins
    lo = np.arange(nbins) * dth
    theta = contact_angles(g["nx"].to_numpy(), g["ny"].to_numpy())
    k = _bins(theta, nbins)
    count = np.bincount(k, minlength=nbins)
    nc = int(count.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        fn_mean = np.bincount(k, weights=g["fn"].to_numpy(), minlength=nbins) / count
        ft_mean = np.bincount(k, weights=g["ft"].to_numpy(), minlength=nbins) / count
        length = np.hypot(g["lx"].to_numpy(), g["ly"].to_numpy())
        l_mean = np.bincount(k, weights=length, minlength=nbins) / count
        p_theta = count / (nc * dth) if nc else np.full(nbins, math.nan)
        f_all = float(g["fn"].mean()) if nc else math.nan
    return pd.DataFrame(
        {
            "theta_lo": lo,
            "theta_hi": lo + dth,
            "theta_mid": lo + 0.5 * dth,
            "p_theta": p_theta,
            "fn_mean": fn_mean,
            "ft_mean": ft_mean,
            "fn_over_f": fn_mean / f_all if nc else np.full(nbins, math.nan),
            "l_mean": l_mean,
            "count": count,
        }
    )


PDF_LINEAR_WIDTH = 0.1
"""Width of the linear bins of fn/<fn> (bins [0, 0.1), [0.1, 0.2), ... up to the max)."""
PDF_LOG_PER_DECADE = 10
"""Log bins of fn/<fn>: 10 per decade from 1e-3 up to the decade above the max."""


def force_pdf_table(contacts: pd.DataFrame, fmin: float = 0.0) -> pd.DataFrame:
    """PDF of x = fn/<fn> over force-carrying grain-grain contacts.

    Two binnings, column ``binning``: "linear" (width PDF_LINEAR_WIDTH from 0 to
    the first multiple above max x) and "log" (PDF_LOG_PER_DECADE bins per decade
    from 1e-3; x < 1e-3 is left out of this binning but still counted in the
    normalisation). pdf = count / (n_total * width), so int pdf dx = 1 on the
    linear bins. Columns: binning, x_lo, x_hi, x_mid (arithmetic, geometric for
    log), pdf, count, n_total.
    """
    g = grain_contacts(contacts, fmin)
    fn = g["fn"].to_numpy()
    cols = ["binning", "x_lo", "x_hi", "x_mid", "pdf", "count", "n_total"]
    if fn.size == 0:
        return pd.DataFrame(columns=cols)
    x = fn / fn.mean()
    nt = x.size
    top = PDF_LINEAR_WIDTH * (math.floor(x.max() / PDF_LINEAR_WIDTH) + 1)
    edges_lin = np.linspace(0.0, top, int(round(top / PDF_LINEAR_WIDTH)) + 1)
    dec_hi = math.ceil(math.log10(x.max())) if x.max() > 1e-3 else -2
    ndec = dec_hi + 3
    edges_log = np.logspace(-3, dec_hi, ndec * PDF_LOG_PER_DECADE + 1)
    parts = []
    for name, edges in (("linear", edges_lin), ("log", edges_log)):
        cnt, _ = np.histogram(x, bins=edges)
        width = np.diff(edges)
        mid = (
            0.5 * (edges[:-1] + edges[1:]) if name == "linear" else np.sqrt(edges[:-1] * edges[1:])
        )
        parts.append(
            pd.DataFrame(
                {
                    "binning": name,
                    "x_lo": edges[:-1],
                    "x_hi": edges[1:],
                    "x_mid": mid,
                    "pdf": cnt / (nt * width),
                    "count": cnt,
                    "n_total": nt,
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


# ---------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------

COLUMNS_DOC = """\
# Columns of the analysis tables

Written by `cdsim analyze` (`cdsim.analysis.analyze_run`). Units SI; a stress is a force per
unit length (N/m, 2D bodies of unit thickness). Compression positive for stresses and for e1,
e2; ep dilation positive. Angles in radians in [0, pi). Full definitions and equations: the
docstring of `cdsim/analysis/`.

## curves.csv (one row per record)

| column | meaning |
|---|---|
| step, time, stage | record's step number, simulated time (s), stage name |
| e1 | -ln(h/h0), vertical strain (h box height; 0 = the record the biaxial stage starts \
from, i.e. the end of the isotropic compaction; negative during the compaction) |
| e2 | -ln(l/l0), lateral strain (l box width) |
| eq | e1 - e2, shear strain |
| ep | ln(V/V0) = ln(1 + dV/V0), volumetric strain, dilation positive |
| phi | solid fraction: grain areas / (l h) |
| p, q | (s1 + s2)/2, (s1 - s2)/2 of the internal stress (1/V) sum f_a l_b, all contact rows |
| q_over_p | q/p of the internal stress |
| q_over_p_walls | \\|syy_walls - sxx_walls\\| / (syy_walls + sxx_walls) from the wall forces |
| a | fabric anisotropy 2 (F1 - F2), F = <n n> over force-carrying grain-grain contacts |
| an | normal force anisotropy 2 (H(n)1 - H(n)2)/(H(n)1 + H(n)2) |
| at | tangential force anisotropy 2 (H(t)1 - H(t)2)/(H(n)1 + H(n)2), signed: > 0 when \
theta_t is along theta_n (fit <ft> = -<f> at sin 2(theta - theta_t)) |
| prediction | (a + an + at)/2, the stress-force-fabric estimate of q/p |
| z | 2 Nc/N, Nc force-carrying grain-grain contacts (edge-edge once), N grains |
| n_contacts | Nc |
| inertia_number | \\|de1/dt\\| <d> sqrt(rho/p) (GDR MiDi form), de1/dt by finite differences \
within a stage, <d> number-mean diameter, rho config density |
| iterations | NLGS iterations of the record's step (from run.steps) |
| stage_kind | free, isotropic or biaxial |
| residual | NLGS residual of the step (from run.steps) |
| x_left, x_right, y_bottom, y_top | wall positions (m) |
| l, h, V | box width, height, area (m, m, m^2) |
| F_left, F_right, F_bottom, F_top | normal force of each wall on the grains (N): \
(fx, fy).(nx, ny) |
| sxx_walls, syy_walls | (F_left + F_right)/(2h), (F_bottom + F_top)/(2l) |
| p_walls, q_walls | (sxx_walls + syy_walls)/2, \\|syy_walls - sxx_walls\\|/2 |
| mean_diameter | number-mean grain diameter (m) |
| n_grains | N |
| sxx, syy, sxy | internal stress components (sxy symmetrised) |
| s1, s2 | principal values s1 >= s2 |
| theta_sigma | major principal direction of the stress |
| n_disk_disk, n_disk_wall, n_vertex_edge, n_edge_edge, n_polygon_wall, n_polygon_disk | \
force-carrying contacts of each kind (edge-edge once) |
| share_edge_edge, share_vertex_edge | shares among force-carrying polygon-polygon contacts |
| n_wall_contacts | force-carrying grain-wall contacts |
| z_nr | 2 Nc'/N' without rattlers (grains with < 2 force-carrying contacts, walls \
included, removed iteratively) |
| n_rattlers | N - N' |
| theta_a | major direction of the fabric tensor |
| F_xx, F_yy, F_xy | fabric tensor components |
| theta_n, theta_t | major directions of H(n) and of the symmetric part of H(t) |
| al, theta_l | branch-length anisotropy from <l>(theta) (like an from <fn>), its direction |
| f_mean | mean normal force <fn> of force-carrying grain-grain contacts (N) |
| ft_mean_abs | mean \\|ft\\| of the same contacts (N) |
| prediction4 | (a + al + an + at)/2 |
| prediction_cross | (a + an + at)/(2 + a an): the fitted forms, not truncated (docstring) |
| q_over_p_axes | \\|syy - sxx\\|/(sxx + syy) of the internal stress, without sxy: what \
frictionless walls can measure (q_over_p_walls in equilibrium); q_over_p > q_over_p_axes is \
a locked-in sxy |
| a_ve, theta_a_ve, an_ve, theta_n_ve, at_ve, theta_t_ve | a, an, at and their directions of the \
force-carrying vertex-edge contacts alone (reference convention) |
| a_ee, theta_a_ee, an_ee, theta_n_ee, at_ee, theta_t_ee | the same for the edge-edge contacts |
| an_sum_ve, theta_n_sum_ve, at_sum_ve, theta_t_sum_ve | an_sum, at_sum (contact-sum tensors) and \
their directions for the vertex-edge contacts |
| an_sum_ee, theta_n_sum_ee, at_sum_ee, theta_t_sum_ee | the same for the edge-edge contacts |
| fn_share_vertex_edge, fn_share_edge_edge | each kind's share of the normal force: sum fn of the \
kind / sum fn of the polygon-polygon contacts (share_* are the shares of the contacts) |
| a_pts, an_pts, at_pts | a, an, at over contact points (every force-carrying row, an edge-edge \
pair twice) instead of merged pairs |
| a_pts_listed, an_pts_listed, at_pts_listed | the same over every listed row, fn = 0 included |
| a_listed, an_listed, at_listed | over every listed merged pair, not only force-carrying ones |
| a_nr, an_nr, at_nr | rattlers removed: contacts between the grains z_nr keeps |
| an_sum, at_sum | force anisotropies from contact-sum tensors <fn n n>, <ft n t> (no bins): \
an_sum = \\|z(<fn n n>/<fn>) - z(<n n>)\\|, at_sum = +-\\|z(<ft n t>/<fn>)\\| (docstring) |
| theta_n_sum, theta_t_sum | their major directions |
| prediction_sum | (a + an_sum + at_sum)/2 (q/p exactly for a constant branch length) |
| a_bv, an_bv, at_bv, al_bv | branch-vector frame: fabric of u = l/\\|l\\|, anisotropies of the \
bin means of f.u, f.u_perp and \\|l\\| by branch direction (equal to a, an, at, al for disks) |
| theta_a_bv, theta_n_bv | major directions of the branch fabric and of the f.u tensor |

H(n), H(t) are integrals over [0, pi) of the bin-mean forces times n n and n t, on 36 bins
(5 degrees) by default; see the module docstring.

Per kind: ve = vertex-edge, ee = edge-edge (force-carrying grain-grain merged contacts). The
fabric tensors add with the contact shares (F = share_vertex_edge F_ve + share_edge_edge F_ee),
the contact-sum force tensors too, hence their a + an_sum and at_sum add with the normal-force
shares fn_share_*; the bin-mean an, at of the kinds are each kind's own and do not add with
fixed weights (module docstring, "Diagnostics").

## summary.csv (the curves at chosen records, and the residual mean)

| column | meaning |
|---|---|
| label | isotropic_end (end of the compaction), peak, residual, last (as in polar.csv), and \
residual_mean: the mean over the biaxial records with eq >= 0.25 |
| record | row of curves.csv (empty for residual_mean) |
| n_records | records averaged (1 for a single record) |
| every curves.csv column | its value at that record, or its mean (theta_* as doubled angles) |

## polar.csv (direction histograms at chosen records)

Records: `isotropic_end` (last record of the isotropic stage), `peak` (max q/p in the biaxial
stage), `residual` (biaxial record with eq closest to 0.3; the last record without a biaxial
stage), `last` (last record). A record may appear under several labels.

| column | meaning |
|---|---|
| record | row of curves.csv (record index k) |
| label | isotropic_end, peak, residual or last |
| step, eq | the record's step and shear strain |
| theta_lo, theta_hi, theta_mid | bin edges and centre (rad), 36 bins of width pi/36 over [0, pi) |
| p_theta | P(theta) = count/(Nc dtheta), pi-periodic density (integral over [0, pi) = 1) |
| fn_mean, ft_mean | mean normal and tangential force of the bin's contacts (N), NaN if empty |
| fn_over_f | fn_mean / <fn> |
| l_mean | mean branch length of the bin's contacts (m) |
| count | contacts in the bin (force-carrying grain-grain, edge-edge once) |

## force_pdf.csv (PDF of fn/<fn> at the same records)

| column | meaning |
|---|---|
| record, label, step, eq | as in polar.csv |
| binning | `linear` (width 0.1 from 0 to above the max) or `log` (10 bins per decade from 1e-3) |
| x_lo, x_hi, x_mid | bin edges and centre of x = fn/<fn> (geometric centre for log bins) |
| pdf | count / (n_total width) |
| count | contacts in the bin |
| n_total | force-carrying grain-grain contacts of the record |
"""


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Call write(tmp) on a temporary file beside ``path`` then os.replace it into place.

    The file gets the mode a plain ``open()`` would give it (0o666 less the umask;
    mkstemp's own is 0o600): tests/test_outputs.py.
    """
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        umask = os.umask(0o022)  # read it: os.umask sets and returns the old value
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _csv(df: pd.DataFrame) -> Callable[[str], None]:
    return lambda tmp: df.to_csv(tmp, index=False, float_format="%.10g")


def analyze_run(
    run: Any,
    outdir: str | os.PathLike,
    nbins: int = NBINS,
    fmin: float = 0.0,
    cv: pd.DataFrame | None = None,
) -> dict[str, Path]:
    """Write the analysis tables of a run into ``outdir`` (created if needed).

    Files: ``curves.csv`` (:func:`curves`), ``polar.csv`` (:func:`polar_table` at
    the records of :func:`select_records`), ``force_pdf.csv``
    (:func:`force_pdf_table` at the same records), ``summary.csv``
    (:func:`summary_table`: the curves at those records and the residual mean),
    ``columns.md`` (every column documented). Everything is computed first, then
    each file is written to a temporary file and renamed into place, so no
    half-written table remains. ``cv``: already computed curves, to avoid
    recomputing them. Returns {"curves", "polar", "force_pdf", "summary",
    "columns"} -> path. Records that hold non-finite values (a run that blew up)
    are refused first (:class:`cdsim.io.RunFileError`, nothing written).
    """
    from cdsim.io import RunFileError, first_non_finite

    bad = first_non_finite(run)
    if bad is not None:
        raise RunFileError(f"{getattr(run, 'path', 'the run')}: {bad}: not analysed")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    if cv is None:
        cv = curves(run, nbins=nbins, fmin=fmin)
    chosen = select_records(cv)
    polar_parts, pdf_parts = [], []
    cache: dict[int, pd.DataFrame] = {}
    for label, k in chosen.items():
        if k not in cache:
            cache[k] = run.contacts(k)
        head = {"record": k, "label": label, "step": cv["step"].iloc[k], "eq": cv["eq"].iloc[k]}
        for parts, tab in (
            (polar_parts, polar_table(cache[k], nbins, fmin)),
            (pdf_parts, force_pdf_table(cache[k], fmin)),
        ):
            for c, v in reversed(head.items()):
                tab.insert(0, c, v)
            parts.append(tab)
    polar = pd.concat(polar_parts, ignore_index=True) if polar_parts else pd.DataFrame()
    pdf = pd.concat(pdf_parts, ignore_index=True) if pdf_parts else pd.DataFrame()
    summary = summary_table(cv)
    paths = {
        "curves": out / "curves.csv",
        "polar": out / "polar.csv",
        "force_pdf": out / "force_pdf.csv",
        "summary": out / "summary.csv",
        "columns": out / "columns.md",
    }
    atomic_write(paths["curves"], _csv(cv))
    atomic_write(paths["polar"], _csv(polar))
    atomic_write(paths["force_pdf"], _csv(pdf))
    atomic_write(paths["summary"], _csv(summary))
    atomic_write(paths["columns"], lambda tmp: Path(tmp).write_text(COLUMNS_DOC))
    return paths


def default_outdir(path: str | os.PathLike) -> Path:
    """``<run stem>-analysis/`` beside the run file (``cdsim analyze``'s default)."""
    p = Path(path)
    return p.with_name(p.stem + "-analysis")


def analyze_file(
    path: str | os.PathLike, outdir: str | os.PathLike | None = None, nbins: int = NBINS
) -> dict[str, Path]:
    """Read a run file with :func:`cdsim.read_run` and :func:`analyze_run` it.

    ``outdir`` defaults to :func:`default_outdir`.
    """
    from cdsim import read_run

    run = read_run(path)
    return analyze_run(run, default_outdir(path) if outdir is None else outdir, nbins=nbins)
