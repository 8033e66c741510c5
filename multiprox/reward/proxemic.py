"""Proxemic intrusion cost C_t (paper eqs. 1-4) and its batched numba kernel.

Definitions (SPEC section 4)
----------------------------
For a detected human j at p_j (robot frame: robot at the origin, heading +x)::

    phi_j(x, y) = sum_k A_k exp(-(d_j(x, y) - mu_k)^2 / (2 sigma_k^2))       (eq. 1)
    M(x, y)     = 1 - exp(-sum_{j detected} phi_j(x, y))                       (eq. 2)
    kappa(x, y) = exp(-(x^2 + y^2) / (2 sigma_r^2)),  sigma_r = R / 1.5       (eq. 3)
    C           = sum_{cells in Omega} K * M,   K = kappa / sum_Omega kappa   (eq. 4)

Grid: cell centres x_i = (i - N) * res, i = 0..2N, N = round(R / res), the same for y
(101 x 101 cells for R = 5 m, res = 0.1 m); row index k is y, column index i is x.

Omega (border inclusion, inclusive with a tiny tolerance so that rounding never flips a
cell): a cell centre (x, y) is inside when ``x^2 + y^2 <= R^2 (1 + 1e-9)`` and
``|atan2(y, x)| <= fov_angle / 2 + 1e-9``.  The origin cell (atan2(0, 0) = 0) is always in,
and for ``fov_angle >= 2 pi`` the angular test is void (the full disk, including the cell at
(-R, 0)).  K is zero outside Omega and sums to 1 over it.

Anisotropic ablation: with heading u_j = v_j / |v_j| and the offset (x', y') of the cell
from the human in the human's heading frame, d = sqrt((x'/f)^2 + y'^2) when x' > 0 (in
front), f = 1 + front_gain * |v_j|, and d = sqrt(x'^2 + y'^2) behind; isotropic when
|v_j| < aniso_speed_threshold.

How the kernel is fast and still exact to 1e-6
----------------------------------------------
``proxemic_cost_reference`` evaluates all of the above with float64 numpy on the full grid.
``proxemic_cost`` is a numba kernel that gives the same number to well under 1e-6:

* Product form: ``1 - M = prod_j G(d_j)`` with ``G(d) = exp(-phi(d))``, so no exp per cell
  and one table look-up per (cell, human) pair.  Each G is in (0, 1], so per-pair errors add:
  ``|dM| <= sum_j |dG_j|`` and, since K sums to 1, ``|dC| <= H * eps_pair``.
* Only the Omega cells are visited (compact runs per row, precomputed once per params and
  cached together with the normalised kernel and the tables).
* Separability: d^2 = a_i + b_k with ``a_i = (x_i - px)^2`` (a 1D array per human) and
  ``b_k = (y_k - py)^2`` (a scalar per row); the far field is tabulated directly in s = d^2,
  which avoids a square root per pair.
* Tables (linear interpolation, built from the params, values and slopes interleaved):
  far field ``f(s) = G(sqrt(s))`` on s >= s0 = d0^2 (d0 = 0.5 m, s0 a power of two); every
  octave [2^e, 2^(e+1)) of s holds 2^p equal intervals, so the table index and the
  interpolation weight are integer shifts/masks of the float64 bits of s (computed in
  vectorised sweeps, no log, no sqrt, no division); p is the smallest with
  ``2^e / 2^p <= sqrt(8 eps / max|f''|)`` on every octave (p = 12 for the defaults, 44k
  nodes, 0.7 MB).  Near field (d < d0, where f(s) has the sqrt(s) cusp of the mixture at the
  human) tabulated in d with ``h = sqrt(8 eps / max|G''|)``; those cells are a contiguous
  stretch of each row and are the only ones that take a square root.  The second
  derivatives are evaluated analytically on a dense sampling of every octave (x1.2 safety),
  and the interpolation error of the finished table is then *measured* at 7 points inside
  every interval; both numbers are kept in ``proxemic_tables(params)``.  eps = 4e-9 per pair.
* Provable cut-off: G = 1 is used where d >= d_cut with
  ``d_cut = max_k mu_k + sigma_k sqrt(2 ln(n_zones A_k / eps_cut))``, eps_cut = 2e-9; beyond
  max mu_k every zone term decreases, so ``1 - G <= phi <= eps_cut`` there.  Whole rows and
  the ends of rows beyond d_cut are skipped.
* float64 everywhere, no fastmath.  Worst-case bound: ``|C_kernel - C_reference| <=
  H * (eps_interp + eps_cut) + rounding`` = 9e-8 for 15 humans (the measured difference is
  ~1e-10, errors of linear interpolation of a smooth table largely cancel in the weighted sum).

The anisotropic kernel uses the same tables (G is a function of s = d^2 in the stretched
metric) with a per-cell branch for the near field; it is not tuned for speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit, prange

__all__ = [
    "DEFAULT_ZONES",
    "ProxemicParams",
    "ProxemicZone",
    "proxemic_cost",
    "proxemic_cost_reference",
    "proxemic_error_bound",
    "proxemic_field",
    "proxemic_maps",
    "proxemic_tables",
]

EPS_INTERP = 4e-9  # per (cell, human) table interpolation target
EPS_CUT = 2e-9  # per (cell, human) cut-off bound
NEAR_RADIUS = 0.5  # d0: below it G is tabulated in d, above it in s = d^2
_OMEGA_TOL = 1e-9
_MAX_TABLE = 4_000_000


@dataclass(frozen=True)
class ProxemicZone:
    """One Gaussian ring of the mixture: amplitude * exp(-(d - mu)^2 / (2 sigma^2))."""

    name: str
    mu: float
    sigma: float
    amplitude: float


DEFAULT_ZONES: tuple[ProxemicZone, ...] = (
    ProxemicZone("intimate", 0.00, 0.20, 0.50),
    ProxemicZone("personal", 0.45, 0.30, 0.30),
    ProxemicZone("social", 1.00, 0.50, 0.15),
    ProxemicZone("public", 2.60, 0.90, 0.05),
)


@dataclass(frozen=True)
class ProxemicParams:
    """Parameters of R_p; the defaults are the paper's (Table "Proxemic Zone Parameters").

    fov_angle is the full aperture in radians, centred on the robot's +x axis.
    kernel_sigma None means fov_range / 1.5.  lam is the reward weight lambda of eq. 5.
    Anisotropic ablation: front stretch f = 1 + aniso_front_gain * |v| for humans moving
    faster than aniso_speed_threshold (m/s).
    """

    zones: tuple[ProxemicZone, ...] = DEFAULT_ZONES
    fov_range: float = 5.0
    fov_angle: float = 2.0 * math.pi
    resolution: float = 0.1
    kernel_sigma: float | None = None
    lam: float = 15.0
    aniso_speed_threshold: float = 0.05
    aniso_front_gain: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "zones", tuple(self.zones))
        for z in self.zones:
            if not isinstance(z, ProxemicZone):
                raise TypeError(f"zones must be ProxemicZone instances, got {type(z).__name__}")
            if not (z.sigma > 0 and math.isfinite(z.sigma)):
                raise ValueError(f"zone {z.name!r}: sigma must be > 0, got {z.sigma}")
            if not (z.amplitude >= 0 and math.isfinite(z.amplitude)):
                raise ValueError(f"zone {z.name!r}: amplitude must be >= 0, got {z.amplitude}")
            if not (z.mu >= 0 and math.isfinite(z.mu)):
                raise ValueError(f"zone {z.name!r}: mu must be >= 0, got {z.mu}")
        if not (self.fov_range > 0 and math.isfinite(self.fov_range)):
            raise ValueError(f"fov_range must be > 0, got {self.fov_range}")
        if not (0 < self.fov_angle <= 2 * math.pi + 1e-12):
            raise ValueError(f"fov_angle must be in (0, 2 pi], got {self.fov_angle}")
        if not (self.resolution > 0 and self.resolution <= self.fov_range):
            raise ValueError(f"resolution must be in (0, fov_range], got {self.resolution}")
        if self.kernel_sigma is not None and not self.kernel_sigma > 0:
            raise ValueError(f"kernel_sigma must be > 0 or None, got {self.kernel_sigma}")
        if not math.isfinite(self.lam):
            raise ValueError(f"lam must be finite, got {self.lam}")
        if not self.aniso_speed_threshold >= 0:
            raise ValueError("aniso_speed_threshold must be >= 0")
        if not self.aniso_front_gain >= 0:
            raise ValueError("aniso_front_gain must be >= 0")

    @property
    def sigma_r(self) -> float:
        return self.fov_range / 1.5 if self.kernel_sigma is None else float(self.kernel_sigma)

    @property
    def half_cells(self) -> int:
        return round(self.fov_range / self.resolution)

    @property
    def grid_side(self) -> int:
        return 2 * self.half_cells + 1

    def zone_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mu = np.array([z.mu for z in self.zones], dtype=np.float64)
        sg = np.array([z.sigma for z in self.zones], dtype=np.float64)
        amp = np.array([z.amplitude for z in self.zones], dtype=np.float64)
        return mu, sg, amp


# --------------------------------------------------------------------------- geometry
def _grid(params: ProxemicParams) -> np.ndarray:
    n = params.half_cells
    return (np.arange(2 * n + 1, dtype=np.float64) - n) * params.resolution


def _omega_mask(params: ProxemicParams) -> np.ndarray:
    xs = _grid(params)
    X, Y = np.meshgrid(xs, xs)  # Y varies along rows (axis 0)
    R = params.fov_range
    inside = X * X + Y * Y <= R * R * (1.0 + _OMEGA_TOL)
    if params.fov_angle < 2 * math.pi:
        inside &= np.abs(np.arctan2(Y, X)) <= 0.5 * params.fov_angle + _OMEGA_TOL
    return inside


def _kernel_map(params: ProxemicParams, omega: np.ndarray) -> np.ndarray:
    xs = _grid(params)
    X, Y = np.meshgrid(xs, xs)
    kap = np.exp(-(X * X + Y * Y) / (2.0 * params.sigma_r**2))
    kap = np.where(omega, kap, 0.0)
    return kap / kap.sum()


# --------------------------------------------------------------------------- field
def proxemic_field(d: np.ndarray, params: ProxemicParams = ProxemicParams()) -> np.ndarray:
    """phi(d), eq. 1, for an array of distances (float64 numpy)."""
    mu, sg, amp = params.zone_arrays()
    d = np.asarray(d, dtype=np.float64)[..., None]
    return (amp * np.exp(-((d - mu) ** 2) / (2.0 * sg**2))).sum(-1)


def _phi_derivs(d: np.ndarray, params: ProxemicParams):
    mu, sg, amp = params.zone_arrays()
    d = np.asarray(d, dtype=np.float64)[..., None]
    e = amp * np.exp(-((d - mu) ** 2) / (2.0 * sg**2))
    p0 = e.sum(-1)
    p1 = (-e * (d - mu) / sg**2).sum(-1)
    p2 = (e * ((d - mu) ** 2 / sg**4 - 1.0 / sg**2)).sum(-1)
    return p0, p1, p2


def _G(d, params):
    return np.exp(-proxemic_field(d, params))


def _G_second_derivs(d, params):
    """G, G', G'' of G(d) = exp(-phi(d))."""
    p0, p1, p2 = _phi_derivs(d, params)
    g = np.exp(-p0)
    return g, -g * p1, g * (p1 * p1 - p2)


# --------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class _Tables:
    xs: np.ndarray
    run_k: np.ndarray
    run_i0: np.ndarray
    run_i1: np.ndarray
    run_off: np.ndarray
    kern: np.ndarray  # normalised K on the Omega cells, in run order
    TT: np.ndarray  # (n, 2): node value G and slope G[m+1] - G[m], interleaved
    near_inv: float
    near_n: int
    far_base: int  # table index = (bits(s) >> far_shift) - far_base
    far_shift: int
    far_frac: float  # w = (bits(s) & (2^far_shift - 1)) * far_frac
    octave_bits: int  # p: 2^p intervals per octave of s
    s0: float
    s_cut: float
    d_cut: float
    interp_bound: float  # analytic h^2/8 max|f''| bound (x1.2 safety on the sampled max)
    interp_measured: float  # max error measured at 7 points inside every interval
    cut_bound: float


def _cut_distance(params: ProxemicParams) -> float:
    mu, sg, amp = params.zone_arrays()
    nz = max(len(amp), 1)
    d = NEAR_RADIUS * 1.01
    for m, s, a in zip(mu, sg, amp):
        if a > 0:
            d = max(d, m + s * math.sqrt(2.0 * max(math.log(a * nz / EPS_CUT), 0.0)))
    return d


@lru_cache(maxsize=64)
def proxemic_tables(params: ProxemicParams = ProxemicParams()) -> _Tables:
    """Everything that depends only on the params (cached): Omega runs, K, look-up tables."""
    xs = _grid(params)
    omega = _omega_mask(params)
    kmap = _kernel_map(params, omega)
    run_k, run_i0, run_i1, run_off, kern = [], [], [], [], []
    off = 0
    for k in range(omega.shape[0]):
        row = omega[k]
        if not row.any():
            continue
        idx = np.flatnonzero(row)
        starts = np.r_[0, np.flatnonzero(np.diff(idx) > 1) + 1]
        ends = np.r_[starts[1:], len(idx)]
        for a, b in zip(starts, ends):
            i0, i1 = int(idx[a]), int(idx[b - 1])
            run_k.append(k)
            run_i0.append(i0)
            run_i1.append(i1)
            run_off.append(off)
            kern.append(kmap[k, i0 : i1 + 1])
            off += i1 - i0 + 1

    d0 = NEAR_RADIUS
    s0 = 2.0 ** math.floor(math.log2(d0 * d0))  # a power of two (0.25 for d0 = 0.5)
    d0 = math.sqrt(s0)
    d_cut = _cut_distance(params)
    s_cut = d_cut * d_cut
    t0_parts, t1_parts = [], []
    interp_bound = 0.0
    measured = 0.0

    def _add(nodes_x, nodes_v, exact_fn):
        nonlocal measured
        v = np.asarray(nodes_v, dtype=np.float64)
        t1 = np.r_[np.diff(v), 0.0]
        # measured error at 7 interior points of every interval
        for frac in (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875):
            xm = nodes_x[:-1] + frac * np.diff(nodes_x)
            approx = v[:-1] + frac * t1[:-1]
            measured = max(measured, float(np.max(np.abs(approx - exact_fn(xm)))))
        t0_parts.append(v)
        t1_parts.append(t1)

    # near table in d on [0, d0]
    dd = np.linspace(0.0, d0, 200_001)
    g2max = float(np.max(np.abs(_G_second_derivs(dd, params)[2]))) * 1.2
    h = math.sqrt(8.0 * EPS_INTERP / max(g2max, 1e-300))
    n_near = max(math.ceil(d0 / h), 1)
    interp_bound = max(interp_bound, (d0 / n_near) ** 2 / 8.0 * g2max)
    nodes = np.linspace(0.0, d0, n_near + 1)
    _add(nodes, _G(nodes, params), lambda x: _G(x, params))
    offset = n_near + 1

    # far table in s, indexed by the top bits of the float64 representation of s: octave
    # [2^e, 2^(e+1)) (e from log2(s0) up) holds 2^p equal intervals, p chosen so that
    # h_e = 2^e / 2^p <= sqrt(8 eps / max|f''|) on every octave.  The index and the
    # interpolation weight are then integer shifts/masks of bits(s) (vectorisable).
    e0 = math.floor(math.log2(s0))
    e1 = math.floor(math.log2(s_cut))
    need = 1
    f2max_oct = []
    for e in range(e0, e1 + 1):
        a, b = 2.0**e, 2.0 ** (e + 1)
        ss = np.linspace(max(a, s0), b, 20_001)
        dsq = np.sqrt(ss)
        _g, g1, g2 = _G_second_derivs(dsq, params)
        f2max = float(np.max(np.abs((g2 * dsq - g1) / (4.0 * dsq**3)))) * 1.2
        f2max_oct.append(f2max)
        h = math.sqrt(8.0 * EPS_INTERP / max(f2max, 1e-300))
        need = max(need, math.ceil((b - a) / h))
    pbits = max(math.ceil(math.log2(need)), 0)
    if pbits > 24 or (e1 - e0 + 1) << pbits > _MAX_TABLE:
        raise ValueError("proxemic look-up table too large for these zone parameters")
    nodes = []
    for e, f2max in zip(range(e0, e1 + 1), f2max_oct):
        nodes.append(2.0**e * (1.0 + np.arange(2**pbits) / 2.0**pbits))
        interp_bound = max(interp_bound, (2.0**e / 2**pbits) ** 2 / 8.0 * f2max)
    nodes.append(np.array([2.0 ** (e1 + 1)]))
    nodes = np.concatenate(nodes)
    _add(nodes, _G(np.sqrt(nodes), params), lambda x: _G(np.sqrt(x), params))
    far_shift = 52 - pbits
    far_base = ((e0 + 1023) << pbits) - offset
    TT = np.ascontiguousarray(np.stack([np.concatenate(t0_parts), np.concatenate(t1_parts)], 1))
    return _Tables(
        xs=xs,
        run_k=np.asarray(run_k, np.int64),
        run_i0=np.asarray(run_i0, np.int64),
        run_i1=np.asarray(run_i1, np.int64),
        run_off=np.asarray(run_off, np.int64),
        kern=np.ascontiguousarray(np.concatenate(kern)) if kern else np.zeros(0),
        TT=TT,
        near_inv=n_near / d0,
        near_n=n_near,
        far_base=far_base,
        far_shift=far_shift,
        far_frac=2.0**-far_shift,
        octave_bits=pbits,
        s0=s0,
        s_cut=s_cut,
        d_cut=d_cut,
        interp_bound=interp_bound,
        interp_measured=measured,
        cut_bound=EPS_CUT,
    )


def proxemic_error_bound(params: ProxemicParams = ProxemicParams(), n_humans: int = 15) -> float:
    """Worst-case |proxemic_cost - proxemic_cost_reference| (excluding float64 rounding)."""
    t = proxemic_tables(params)
    return n_humans * (max(t.interp_bound, t.interp_measured) + t.cut_bound)


# --------------------------------------------------------------------------- kernels
@njit(cache=True, parallel=True)
def _cost_iso(px, py, mask, xs, run_k, run_i0, run_i1, run_off, kern, TT,
              near_inv, near_n, far_base, far_shift, far_frac, s0, s_cut):  # fmt: skip
    B, H = px.shape
    n = xs.shape[0]
    N = (n - 1) // 2
    res = xs[1] - xs[0] if n > 1 else 1.0
    inv_res = 1.0 / res
    nrun = run_k.shape[0]
    ncell = kern.shape[0]
    out = np.zeros(B)
    fmask = (np.int64(1) << far_shift) - 1
    near_max = near_n * 1.0
    for b in prange(B):
        P = np.ones(ncell)
        ax = np.empty(n)
        sb = np.empty(n)
        sbits = sb.view(np.int64)
        mb = np.empty(n, np.int64)
        wb = np.empty(n)
        anyh = False
        for j in range(H):
            if not mask[b, j]:
                continue
            hx = px[b, j]
            hy = py[b, j]
            if not (math.isfinite(hx) and math.isfinite(hy)):
                continue
            anyh = True
            for i in range(n):
                dx = xs[i] - hx
                ax[i] = dx * dx
            for r in range(nrun):
                dy = xs[run_k[r]] - hy
                by = dy * dy
                if by >= s_cut:
                    continue
                rc = math.sqrt(s_cut - by)
                ia = max(run_i0[r], math.ceil((hx - rc) * inv_res) + N)
                ib = min(run_i1[r], math.floor((hx + rc) * inv_res) + N)
                if ia > ib:
                    continue
                # zero-based loops over slices: numba then drops the negative-index
                # wraparound checks and LLVM vectorises the sweeps
                L = ib - ia + 1
                axv = ax[ia : ib + 1]
                # far mapping: index and weight from the float64 bits of s
                for q in range(L):
                    sb[q] = min(max(axv[q] + by, s0), s_cut)
                for q in range(L):
                    bits = sbits[q]
                    mb[q] = (bits >> far_shift) - far_base
                    wb[q] = (bits & fmask) * far_frac
                # near cells (d < d0): table in d
                if by < s0:
                    rn = math.sqrt(s0 - by)
                    ic = max(ia, math.ceil((hx - rn) * inv_res) + N) - ia
                    ie = min(ib, math.floor((hx + rn) * inv_res) + N) - ia
                    for q in range(max(ic, 0), ie + 1):
                        s = axv[q] + by
                        if s < s0:
                            t = min(math.sqrt(s) * near_inv, near_max)
                            m = np.int64(t)
                            mb[q] = m
                            wb[q] = t - m
                o = run_off[r] + ia - run_i0[r]
                Pv = P[o : o + L]
                for q in range(L):
                    m = mb[q]
                    Pv[q] *= TT[m, 0] + wb[q] * TT[m, 1]
        if anyh:
            acc = 0.0
            for c in range(ncell):
                acc += kern[c] * (1.0 - P[c])
            out[b] = acc
    return out


@njit(cache=True, parallel=True)
def _cost_aniso(px, py, vx, vy, mask, xs, run_k, run_i0, run_i1, run_off, kern, TT,
                near_inv, near_n, far_base, far_shift, far_frac, s0, s_cut, thr, gain):  # fmt: skip
    B, H = px.shape
    n = xs.shape[0]
    N = (n - 1) // 2
    res = xs[1] - xs[0] if n > 1 else 1.0
    inv_res = 1.0 / res
    nrun = run_k.shape[0]
    ncell = kern.shape[0]
    out = np.zeros(B)
    near_max = near_n * 1.0
    fmask = (np.int64(1) << far_shift) - 1
    for b in prange(B):
        P = np.ones(ncell)
        one = np.empty(1)
        onebits = one.view(np.int64)
        anyh = False
        for j in range(H):
            if not mask[b, j]:
                continue
            hx = px[b, j]
            hy = py[b, j]
            if not (math.isfinite(hx) and math.isfinite(hy)):
                continue
            anyh = True
            ux = vx[b, j]
            uy = vy[b, j]
            sp = math.sqrt(ux * ux + uy * uy)
            if sp >= thr and sp > 0.0:
                ux /= sp
                uy /= sp
                inv_f = 1.0 / (1.0 + gain * sp)
                reach = (1.0 + gain * sp) ** 2 * s_cut
            else:
                ux = 1.0
                uy = 0.0
                inv_f = 1.0
                reach = s_cut
            for r in range(nrun):
                dy = xs[run_k[r]] - hy
                if dy * dy >= reach:
                    continue
                rc = math.sqrt(reach - dy * dy)
                ia = max(run_i0[r], math.ceil((hx - rc) * inv_res) + N)
                ib = min(run_i1[r], math.floor((hx + rc) * inv_res) + N)
                base = run_off[r] - run_i0[r]
                for i in range(ia, ib + 1):
                    dx = xs[i] - hx
                    xp = ux * dx + uy * dy
                    yp = -uy * dx + ux * dy
                    if xp > 0.0:
                        xp *= inv_f
                    s = xp * xp + yp * yp
                    if s < s0:
                        t = min(math.sqrt(s) * near_inv, near_max)
                        m = np.int64(t)
                        w = t - m
                    else:
                        one[0] = min(s, s_cut)
                        bits = onebits[0]
                        m = (bits >> far_shift) - far_base
                        w = (bits & fmask) * far_frac
                    P[base + i] *= TT[m, 0] + w * TT[m, 1]
        if anyh:
            acc = 0.0
            for c in range(ncell):
                acc += kern[c] * (1.0 - P[c])
            out[b] = acc
    return out


# --------------------------------------------------------------------------- public API
def _check_inputs(human_xy, mask, human_vel, anisotropic):
    xy = np.asarray(human_xy, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[-1] != 2:
        raise ValueError(f"human_xy must have shape (B, H, 2), got {xy.shape}")
    m = np.asarray(mask, dtype=bool)
    if m.shape != xy.shape[:2]:
        raise ValueError(f"mask must have shape {xy.shape[:2]}, got {m.shape}")
    vel = None
    if anisotropic:
        if human_vel is None:
            raise ValueError("anisotropic=True needs human_vel (B, H, 2)")
        vel = np.asarray(human_vel, dtype=np.float64)
        if vel.shape != xy.shape:
            raise ValueError(f"human_vel must have shape {xy.shape}, got {vel.shape}")
    return xy, m, vel


def proxemic_cost(human_xy, mask, params: ProxemicParams = ProxemicParams(), human_vel=None,
                  anisotropic: bool = False) -> np.ndarray:  # fmt: skip
    """C_t per robot row, float64 (B,), with the batched numba kernel.

    human_xy: (B, H, 2) human positions in the robot frame; mask: (B, H) bool (detected);
    human_vel: (B, H, 2) in the robot frame, needed when anisotropic.  H may be 0.
    Agrees with :func:`proxemic_cost_reference` to ``proxemic_error_bound`` (< 1e-7 for 15
    humans with the default params).
    """
    xy, m, vel = _check_inputs(human_xy, mask, human_vel, anisotropic)
    B, H = m.shape
    if B == 0 or H == 0 or not m.any():
        return np.zeros(B)
    t = proxemic_tables(params)
    px = np.ascontiguousarray(xy[..., 0])
    py = np.ascontiguousarray(xy[..., 1])
    common = (t.xs, t.run_k, t.run_i0, t.run_i1, t.run_off, t.kern, t.TT,
              t.near_inv, t.near_n, t.far_base, t.far_shift, t.far_frac, t.s0, t.s_cut)  # fmt: skip
    if anisotropic:
        vx = np.ascontiguousarray(vel[..., 0])
        vy = np.ascontiguousarray(vel[..., 1])
        return _cost_aniso(px, py, vx, vy, m, *common, float(params.aniso_speed_threshold),
                           float(params.aniso_front_gain))  # fmt: skip
    return _cost_iso(px, py, m, *common)


def _distance_grid(X, Y, hx, hy, vx, vy, params, anisotropic):
    dx = X - hx
    dy = Y - hy
    if anisotropic:
        sp = math.hypot(vx, vy)
        if sp >= params.aniso_speed_threshold and sp > 0.0:
            ux, uy = vx / sp, vy / sp
            f = 1.0 + params.aniso_front_gain * sp
            xp = ux * dx + uy * dy
            yp = -uy * dx + ux * dy
            xp = np.where(xp > 0.0, xp / f, xp)
            return np.sqrt(xp * xp + yp * yp)
    return np.sqrt(dx * dx + dy * dy)


def proxemic_maps(human_xy, mask, params: ProxemicParams = ProxemicParams(), human_vel=None,
                  anisotropic: bool = False) -> dict:  # fmt: skip
    """Full-grid maps for one robot (float64 numpy), for pictures and as the reference.

    human_xy: (H, 2), mask: (H,).  Returns a dict with ``x`` and ``y`` (1D cell-centre
    coordinates), ``X``/``Y`` (2D, rows are y), ``S`` (sum of fields), ``M`` (eq. 2), ``K``
    (normalised kernel, zero outside Omega), ``omega`` (bool), ``C`` (float, eq. 4) and the
    FOV settings ``fov_range``/``fov_angle``.
    """
    xy = np.asarray(human_xy, dtype=np.float64).reshape(-1, 2)
    m = np.asarray(mask, dtype=bool).reshape(-1)
    if m.shape[0] != xy.shape[0]:
        raise ValueError("mask must have shape (H,)")
    vel = None
    if anisotropic:
        if human_vel is None:
            raise ValueError("anisotropic=True needs human_vel (H, 2)")
        vel = np.asarray(human_vel, dtype=np.float64).reshape(-1, 2)
    xs = _grid(params)
    X, Y = np.meshgrid(xs, xs)
    omega = _omega_mask(params)
    K = _kernel_map(params, omega)
    S = np.zeros_like(X)
    for j in np.flatnonzero(m):
        hx, hy = xy[j]
        if not (np.isfinite(hx) and np.isfinite(hy)):
            continue
        vx, vy = (vel[j] if vel is not None else (0.0, 0.0))
        d = _distance_grid(X, Y, hx, hy, vx, vy, params, anisotropic)
        S += proxemic_field(d, params)
    M = 1.0 - np.exp(-S)
    return {
        "x": xs, "y": xs, "X": X, "Y": Y, "S": S, "M": M, "K": K, "omega": omega,
        "C": float(np.sum(K * M)),
        "fov_range": params.fov_range, "fov_angle": params.fov_angle,
    }  # fmt: skip


def proxemic_cost_reference(human_xy, mask, params: ProxemicParams = ProxemicParams(),
                            human_vel=None, anisotropic: bool = False) -> np.ndarray:  # fmt: skip
    """Straightforward float64 numpy evaluation of C on the full grid (the reference)."""
    xy, m, vel = _check_inputs(human_xy, mask, human_vel, anisotropic)
    B, H = m.shape
    out = np.zeros(B)
    for b in range(B):
        if H == 0 or not m[b].any():
            continue
        out[b] = proxemic_maps(xy[b], m[b], params, None if vel is None else vel[b],
                               anisotropic)["C"]  # fmt: skip
    return out
