"""Proxemic intrusion cost C_t (paper eqs. 1-4) and its batched numba kernel.

Definitions (the paper's eqs. 1-4)
----------------------------------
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
  cached together with the normalised kernel and the table).
* One table in s = d^2 for every distance, no square root anywhere: ``f(s) = G(sqrt(s))``
  is tabulated per octave ``[2^e, 2^(e+1))`` of s with 2^p equal intervals, from
  ``s_min = 2^-60`` (d = 1e-9 m) up to the cut-off.  The table index is a shift of the
  float64 bits of s (and the position ``w`` inside the interval a mask).  Every octave has
  the same relative resolution, so the sqrt cusp of the mixture at the human (d -> 0) is
  resolved as well as the far field.  Each interval holds the quadratic through f at its
  three Chebyshev points
  (``c0 + c1 w + c2 w^2``): p = 6 (64 intervals per octave; 14 kB for the octaves a 5 m
  FOV visits, so the table stays in L1) reaches 1.4e-8, where linear interpolation needed
  44k nodes (0.7 MB, an L2 miss per pair).  p is the smallest with the analytic bound
  ``max|d3f/ds3| h^3 / 192 <= eps_interp`` on every octave (the third derivative from the
  closed-form derivatives of the mixture, sampled densely, x1.2 safety); the error of the
  finished table is also *measured* at 9 points inside every interval.  Both are kept in
  ``proxemic_tables(params)``.  eps_interp = 2e-8 per pair.
* Provable cut-off: G = 1 is used where d >= d_cut with
  ``d_cut = max_k mu_k + sigma_k sqrt(2 ln(n_zones A_k / eps_cut))``, eps_cut = 1e-8; beyond
  max mu_k every zone term decreases, so ``1 - G <= phi <= eps_cut`` there.  d_cut^2 is
  moved up to the next table node, whose interval is the constant 1; s is clamped to it,
  so cells beyond the cut-off give exactly 1 whether their row is skipped or swept.
* Humans are processed up to five at a time per row: vectorised sweeps write the bits of s
  for each (``s = (x_i - hx)^2 + ((y_k - hy)^2 + s_min)``, clamped to the cut-off), then
  one loop does the look-ups per cell and one multiply into P, which divides the load/store
  traffic on P by up to five.  The last pass of a row holds the remaining one to four humans
  and has a loop of its own size: no look-ups of padding (at 3 detected humans, padding to
  five made 1.7x the needed look-ups).  The kernel's copy of the table is three coefficient
  arrays indexed by ``bits >> shift`` directly (rows below the first octave are never
  touched), each quadratic re-expressed in s itself (``c0 + c1 s + c2 s^2``; the terms are
  O(1), so this costs ~1e-16), so a look-up is: s and its bits, a shift, and three loads
  feeding two fused multiply-adds.  The weighted sum over the cells runs in 8 interleaved
  partial sums.
* float64 everywhere (fused multiply-add allowed, no other fast-math).  Worst-case bound:
  ``|C_kernel - C_reference| <= H * (eps_interp + eps_cut) + rounding`` = 4.0e-7 for 15
  humans (the measured difference is ~1e-10: interpolation errors largely cancel in the
  weighted sum).

The anisotropic kernel is the same kernel with another sweep: s is the squared distance in
the human's stretched metric (G is a function of that s), computed per cell from the rotated
offsets; its per-row cut-off uses the stretched reach ``f^2 d_cut^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from numba import njit, prange

from multiprox.config import Config, ProxemicConfig, SensingConfig, check_costmap
from multiprox.contract import DEFAULT_ZONES as _PAPER_ZONES
from multiprox.jit import run, serial_and_parallel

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

#: The ``reward.proxemic`` fields that are ProxemicParams fields of the same name.
_CONFIG_FIELDS = ("resolution", "kernel_sigma", "lam", "aniso_speed_threshold", "aniso_front_gain")

EPS_INTERP = 2e-8  # per (cell, human) table interpolation target
EPS_CUT = 1e-8  # per (cell, human) cut-off bound
S_MIN_EXP = -60  # s < 2^-60 m^2 (d < 1e-9 m) is evaluated at s = 2^-60
GROUP = 5  # humans per pass over a row (the sweep and look-up loops are written for five)
_OMEGA_TOL = 1e-9
_MAX_OCTAVE_BITS = 14


@dataclass(frozen=True)
class ProxemicZone:
    """One Gaussian ring of the mixture: amplitude * exp(-(d - mu)^2 / (2 sigma^2))."""

    name: str
    mu: float
    sigma: float
    amplitude: float


DEFAULT_ZONES: tuple[ProxemicZone, ...] = tuple(
    ProxemicZone(name, *z) for name, z in _PAPER_ZONES.items()
)  # the paper's (multiprox.contract)


_CONFIG, _SENSING = ProxemicConfig(), SensingConfig()  # the config's defaults


@dataclass(frozen=True)
class ProxemicParams:
    """Parameters of R_p, in the kernel's units (zones as :class:`ProxemicZone`, ``fov_angle``
    the full aperture in radians centred on the robot's +x axis).

    The defaults and the checks are the config's (``reward.proxemic.*`` and ``env.sensing.*``,
    :class:`multiprox.config.ProxemicConfig`; the paper's Table "Proxemic Zone Parameters"): a
    bad value is a one-line :class:`~multiprox.config.ConfigError` (a ``ValueError``) naming the
    config key. :meth:`from_config` builds them from a config. kernel_sigma None means
    fov_range / 1.5; lam is the reward weight lambda of eq. 5. Anisotropic ablation: front
    stretch f = 1 + aniso_front_gain * |v| for humans moving faster than
    aniso_speed_threshold (m/s).
    """

    zones: tuple[ProxemicZone, ...] = DEFAULT_ZONES
    fov_range: float = _SENSING.fov_range
    fov_angle: float = math.radians(_SENSING.fov_angle)
    resolution: float = _CONFIG.resolution
    kernel_sigma: float | None = _CONFIG.kernel_sigma
    lam: float = _CONFIG.lam
    aniso_speed_threshold: float = _CONFIG.aniso_speed_threshold
    aniso_front_gain: float = _CONFIG.aniso_front_gain

    def __post_init__(self) -> None:
        object.__setattr__(self, "zones", tuple(self.zones))
        for z in self.zones:
            if not isinstance(z, ProxemicZone):
                raise TypeError(f"zones must be ProxemicZone instances, got {type(z).__name__}")
        ProxemicConfig.parse(
            {
                "zones": {z.name: [z.mu, z.sigma, z.amplitude] for z in self.zones},
                **{k: getattr(self, k) for k in _CONFIG_FIELDS},
            }
        )
        SensingConfig.parse({"fov_range": self.fov_range})
        # the aperture in radians (the config's is in degrees, (0, 360])
        if not (0 < self.fov_angle <= 2 * math.pi + 1e-12):
            raise ValueError(f"fov_angle must be in (0, 2 pi], got {self.fov_angle}")
        check_costmap(self.resolution, self.fov_range, "resolution")

    @classmethod
    def from_config(cls, cfg: Config) -> "ProxemicParams":
        """R_p's parameters of ``cfg``: every ``reward.proxemic`` field but ``difference`` (the
        term's option) and the sensing range and aperture."""
        p, sc = cfg.reward.proxemic, cfg.env.sensing
        zones = tuple(
            ProxemicZone(name, float(z[0]), float(z[1]), float(z[2])) for name, z in p.zones.items()
        )
        return cls(
            zones=zones,
            fov_range=sc.fov_range,
            fov_angle=math.radians(sc.fov_angle),
            **{k: getattr(p, k) for k in _CONFIG_FIELDS},
        )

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
    """phi and its first three derivatives in d (closed form)."""
    mu, sg, amp = params.zone_arrays()
    d = np.asarray(d, dtype=np.float64)[..., None]
    u = (d - mu) / sg
    e = amp * np.exp(-0.5 * u * u)
    p0 = e.sum(-1)
    p1 = (-e * u / sg).sum(-1)
    p2 = (e * (u * u - 1.0) / sg**2).sum(-1)
    p3 = (-e * (u**3 - 3.0 * u) / sg**3).sum(-1)
    return p0, p1, p2, p3


def _G(d, params):
    return np.exp(-proxemic_field(d, params))


def _f_third_deriv(s: np.ndarray, params: ProxemicParams) -> np.ndarray:
    """d^3/ds^3 of f(s) = G(sqrt(s)), G = exp(-phi), for s > 0."""
    d = np.sqrt(s)
    p0, p1, p2, p3 = _phi_derivs(d, params)
    g = np.exp(-p0)
    g1 = -p1 * g
    g2 = (p1 * p1 - p2) * g
    g3 = (-(p1**3) + 3.0 * p1 * p2 - p3) * g
    return (g3 - 3.0 * g2 / d + 3.0 * g1 / (d * d)) / (8.0 * d**3)


# --------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class _Tables:
    xs: np.ndarray
    run_k: np.ndarray
    run_i0: np.ndarray
    run_i1: np.ndarray
    run_off: np.ndarray
    kern: np.ndarray  # normalised K on the Omega cells, in run order
    T: np.ndarray  # (n_intervals + 1) * 4: c0, c1, c2, 0 per interval; the last is f = 1
    TK: np.ndarray  # the kernel's copy (3, rows): c0 + c1 s + c2 s^2 at column bits(s) >> shift
    octave_bits: int  # p: 2^p intervals per octave of s
    shift: int  # interval index = (bits(s) >> shift) - base
    base: int
    frac: float  # w = (bits(s) & (2^shift - 1)) * frac, in [0, 1)
    s_min: float
    s_cut: float  # d_cut^2, a table node: its interval is the constant 1, s is clamped to it
    d_cut: float
    interp_bound: float  # analytic max|d3f/ds3| h^3 / 192 (x1.2 safety on the sampled max)
    interp_measured: float  # max error measured at 9 points inside every interval
    cut_bound: float


def _cut_distance(params: ProxemicParams) -> float:
    mu, sg, amp = params.zone_arrays()
    nz = max(len(amp), 1)
    d = 0.0
    for m, s, a in zip(mu, sg, amp):
        if a > 0:
            d = max(d, m + s * math.sqrt(2.0 * max(math.log(a * nz / EPS_CUT), 0.0)))
    return max(d, params.resolution)


_CHEB3 = 0.5 - 0.5 * np.cos((2 * np.arange(3) + 1) * np.pi / 6)  # Chebyshev points on [0, 1]
_VANDER3_INV = np.linalg.inv(np.vander(_CHEB3, 3, increasing=True))


@lru_cache(maxsize=64)
def proxemic_tables(params: ProxemicParams = ProxemicParams()) -> _Tables:
    """Everything that depends only on the params (cached): Omega runs, K, look-up table."""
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

    d_cut = _cut_distance(params)
    e_min = S_MIN_EXP
    e_top = math.floor(math.log2(d_cut * d_cut))  # the octave holding d_cut^2
    octaves = range(e_min, e_top + 1)
    # analytic bound per octave: max|d3f/ds3| over the octave (dense sampling, x1.2)
    f3max = []
    for e in octaves:
        ss = np.linspace(2.0**e, 2.0 ** (e + 1), 4001)
        f3max.append(float(np.max(np.abs(_f_third_deriv(ss, params)))) * 1.2)
    pbits = 0
    while pbits <= _MAX_OCTAVE_BITS:
        bound = max((2.0**e / 2**pbits) ** 3 / 192.0 * m for e, m in zip(octaves, f3max))
        if bound <= EPS_INTERP:
            break
        pbits += 1
    else:
        raise ValueError("proxemic look-up table too large for these zone parameters")
    nint = 2**pbits
    # the cut-off moves up to the next table node s_cut >= d_cut^2; the interval starting
    # there is the constant 1 and s is clamped to s_cut, so cells at or beyond the cut-off
    # give G = 1 exactly whether their row is skipped or swept (keeps exact grid symmetries)
    k_cut = math.ceil((d_cut * d_cut / 2.0**e_top - 1.0) * nint)
    s_cut = 2.0**e_top * (1.0 + k_cut / nint)
    coef, starts, widths, measured = [], [], [], 0.0
    wt = (np.arange(9) + 0.5) / 9.0
    for e in octaves:
        h = 2.0**e / nint
        m_e = nint if e < e_top else k_cut
        lo = 2.0**e + h * np.arange(m_e)
        starts.append(lo)
        widths.append(np.full(m_e, h))
        vals = _G(np.sqrt(lo[:, None] + h * _CHEB3[None, :]), params)
        c = vals @ _VANDER3_INV.T  # (m_e, 3): c0 + c1 w + c2 w^2
        if m_e:
            approx = c[:, :1] + wt * (c[:, 1:2] + wt * c[:, 2:3])
            exact = _G(np.sqrt(lo[:, None] + h * wt[None, :]), params)
            measured = max(measured, float(np.max(np.abs(approx - exact))))
        coef.append(np.concatenate([c, np.zeros((m_e, 1))], 1))
    coef.append(np.array([[1.0, 0.0, 0.0, 0.0]]))  # s >= s_cut: G = 1 exactly
    coef = np.concatenate(coef)
    shift = 52 - pbits
    base = (e_min + 1023) << pbits
    # kernel table: indexed by bits(s) >> shift directly (rows below `base` are never read
    # and stay untouched zero pages), each quadratic re-expressed in s itself, so the kernel
    # needs no w: c0 + c1 s + c2 s^2 = q0 + q1 w + q2 w^2 with w = (s - a) / h.  The three
    # terms are O(1) at most (|f'| s and |f''| s^2 are), so evaluating in s costs ~1e-16.
    a = np.concatenate(starts + [np.zeros(1)]).astype(np.longdouble)
    hh = np.concatenate(widths + [np.ones(1)]).astype(np.longdouble)
    q = coef[:, :3].astype(np.longdouble)
    TK = np.zeros((3, base + coef.shape[0]))
    TK[0, base:] = (q[:, 0] - q[:, 1] * a / hh + q[:, 2] * (a / hh) ** 2).astype(np.float64)
    TK[1, base:] = (q[:, 1] / hh - 2.0 * q[:, 2] * a / hh**2).astype(np.float64)
    TK[2, base:] = (q[:, 2] / hh**2).astype(np.float64)
    return _Tables(
        xs=xs,
        run_k=np.asarray(run_k, np.int64),
        run_i0=np.asarray(run_i0, np.int64),
        run_i1=np.asarray(run_i1, np.int64),
        run_off=np.asarray(run_off, np.int64),
        kern=np.ascontiguousarray(np.concatenate(kern)) if kern else np.zeros(0),
        T=np.ascontiguousarray(coef.ravel()),
        TK=TK,
        octave_bits=pbits,
        shift=shift,
        base=base,
        frac=2.0**-shift,
        s_min=2.0**e_min,
        s_cut=s_cut,
        d_cut=math.sqrt(s_cut),
        interp_bound=bound,
        interp_measured=measured,
        cut_bound=EPS_CUT,
    )


def proxemic_error_bound(params: ProxemicParams = ProxemicParams(), n_humans: int = 15) -> float:
    """Worst-case |proxemic_cost - proxemic_cost_reference| (excluding float64 rounding)."""
    t = proxemic_tables(params)
    return n_humans * (max(t.interp_bound, t.interp_measured) + t.cut_bound)


# --------------------------------------------------------------------------- kernel
@njit(inline="always", fastmath={"contract"})
def _look(T0, T1, T2, bits, s, ushift):
    """G(sqrt(s)) from s and its bits: the interval is bits >> shift."""
    a = bits >> ushift
    return T0[a] + s * (T1[a] + s * T2[a])


@njit(inline="always", fastmath={"contract"})
def _look2(T0, T1, T2, SB, SF, i, j, ushift):
    """The product of the look-ups at SB/SF positions i and j."""
    return _look(T0, T1, T2, SB[i], SF[i], ushift) * _look(T0, T1, T2, SB[j], SF[j], ushift)


@njit(inline="always")
def _sbits(s, s_min, s_cut):
    """The float64 bits of s clamped to the table's range."""
    return np.float64(min(max(s, s_min), s_cut)).view(np.uint64)


@njit(inline="always")
def _cbits(s, s_cut):
    """The float64 bits of s (already >= s_min) clamped to the cut-off."""
    return np.float64(min(s, s_cut)).view(np.uint64)


@njit(inline="always", fastmath={"contract"})
def _row_cost(b, aniso, px, py, vx, vy, mask, thr, gain, xs, run_k, run_i0, run_i1, run_off,
              kern, T0, T1, T2, shift, s_min, s_cut):  # fmt: skip
    """C of robot row ``b``.  Inlined into the kernels below with ``aniso`` a constant, so
    the isotropic kernel carries no trace of the anisotropic sweep (which cost it 15%).
    Indices are unsigned so numba emits no negative-index wraparound (which would stop LLVM
    from vectorising the sweeps)."""
    H = px.shape[1]
    n = xs.shape[0]
    N = (n - 1) // 2
    res = xs[1] - xs[0] if n > 1 else 1.0
    inv_res = 1.0 / res
    nrun = run_k.shape[0]
    ncell = kern.shape[0]
    ushift = np.uint64(shift)
    n8 = (n + 7) // 8 * 8  # row stride of SB (a multiple of 8 doubles: 64 bytes)
    un = np.uint64(n8)
    un2 = un + un
    un3 = un2 + un
    un4 = un3 + un
    # detected humans with finite coordinates (and their heading frame if anisotropic)
    hx = np.empty(H)
    hy = np.empty(H)
    reach = np.full(H, s_cut)
    Ha = H if aniso else 0  # the heading frames exist in the anisotropic kernel only
    cu = np.ones(Ha)
    su = np.zeros(Ha)
    inv_f = np.ones(Ha)
    stretched = np.zeros(Ha, np.bool_)
    nd = 0
    for j in range(H):
        if not (mask[b, j] and math.isfinite(px[b, j]) and math.isfinite(py[b, j])):
            continue
        hx[nd] = px[b, j]
        hy[nd] = py[b, j]
        if aniso:
            ux = vx[b, j]
            uy = vy[b, j]
            sp = math.sqrt(ux * ux + uy * uy)
            if sp >= thr and sp > 0.0:
                cu[nd] = ux / sp
                su[nd] = uy / sp
                f = 1.0 + gain * sp
                inv_f[nd] = 1.0 / f
                reach[nd] = f * f * s_cut
                stretched[nd] = True
        nd += 1
    if nd == 0:
        return 0.0
    P = np.ones(ncell)
    AX = np.empty(nd * n)  # (x_i - hx_j)^2, for the isotropic sweeps
    for j in range(nd):
        for i in range(n):
            dx = xs[i] - hx[j]
            AX[j * n + i] = dx * dx
    col0 = np.empty(nd, np.int64)
    col1 = np.empty(nd, np.int64)
    for j in range(nd):
        rc = math.sqrt(reach[j])
        col0[j] = math.ceil((hx[j] - rc) * inv_res) + N
        col1[j] = math.floor((hx[j] + rc) * inv_res) + N
    # bits of s for the five humans of a pass; rows 64-byte aligned (stride n8), so
    # the sweep's 512-bit stores do not straddle cache lines
    sb_buf = np.empty(GROUP * n8 + 8, np.uint64)
    sb_off = ((64 - sb_buf.ctypes.data % 64) % 64) // 8
    SB = sb_buf[sb_off : sb_off + GROUP * n8]
    SF = SB.view(np.float64)  # the same s as floats
    act = np.empty(nd, np.int64)
    for r in range(nrun):
        y = xs[run_k[r]]
        i0 = run_i0[r]
        i1 = run_i1[r]
        na = 0
        lo = i1 + 1
        hi = i0 - 1
        for j in range(nd):
            dy = y - hy[j]
            if dy * dy >= reach[j]:
                continue
            # columns of the human's cut-off box (no per-row sqrt: cells of the
            # box beyond the cut-off are clamped to s_cut and give exactly 1)
            ia = max(i0, col0[j])
            ib = min(i1, col1[j])
            if ia > ib:
                continue
            lo = min(lo, ia)
            hi = max(hi, ib)
            act[na] = j
            na += 1
        if na == 0:
            continue
        L = hi - lo + 1
        ulo = np.uint64(lo)
        uo = np.uint64(run_off[r] + lo - i0)
        for g0 in range(0, na, GROUP):
            ng = min(GROUP, na - g0)  # humans in this pass: no padded look-ups
            # the isotropic sweeps, one row of SB per human of the pass
            for g in range(ng):
                j = act[g0 + g]
                dy = y - hy[j]
                ua = np.uint64(j * n) + ulo
                by = dy * dy + s_min  # s >= s_min without a max
                ug = np.uint64(g) * un
                for q in range(L):
                    uq = np.uint64(q)
                    SB[ug + uq] = _cbits(AX[ua + uq] + by, s_cut)
            if aniso:  # moving humans: overwrite their rows with the stretched metric
                for g in range(ng):
                    j = act[g0 + g]
                    if not stretched[j]:
                        continue
                    ug = np.uint64(g) * un
                    dy = y - hy[j]
                    ca = cu[j]
                    sa = su[j]
                    fi = inv_f[j]
                    x0 = hx[j]
                    for q in range(L):
                        uq = np.uint64(q)
                        dx = xs[ulo + uq] - x0
                        xp = ca * dx + sa * dy
                        yp = ca * dy - sa * dx
                        xp = xp * fi if xp > 0.0 else xp
                        SB[ug + uq] = _sbits(xp * xp + yp * yp, s_min, s_cut)
            # ng look-ups per cell, one multiply into P (one loop per pass size, so
            # that each vectorises; the products are those of five look-ups with G = 1
            # for the missing ones, exactly)
            if ng == 5:
                for q in range(L):
                    uq = np.uint64(q)
                    g01 = _look2(T0, T1, T2, SB, SF, uq, un + uq, ushift)
                    g23 = _look2(T0, T1, T2, SB, SF, un2 + uq, un3 + uq, ushift)
                    P[uo + uq] *= g01 * g23 * _look(T0, T1, T2, SB[un4 + uq], SF[un4 + uq], ushift)
            elif ng == 4:
                for q in range(L):
                    uq = np.uint64(q)
                    g01 = _look2(T0, T1, T2, SB, SF, uq, un + uq, ushift)
                    P[uo + uq] *= g01 * _look2(T0, T1, T2, SB, SF, un2 + uq, un3 + uq, ushift)
            elif ng == 3:
                for q in range(L):
                    uq = np.uint64(q)
                    g01 = _look2(T0, T1, T2, SB, SF, uq, un + uq, ushift)
                    P[uo + uq] *= g01 * _look(T0, T1, T2, SB[un2 + uq], SF[un2 + uq], ushift)
            elif ng == 2:
                for q in range(L):
                    uq = np.uint64(q)
                    P[uo + uq] *= _look2(T0, T1, T2, SB, SF, uq, un + uq, ushift)
            else:
                for q in range(L):
                    uq = np.uint64(q)
                    P[uo + uq] *= _look(T0, T1, T2, SB[uq], SF[uq], ushift)
    # C = sum K (1 - P), in 8 interleaved partial sums (a single running sum is a
    # chain of dependent additions, 10 us per robot-step)
    acc = np.zeros(8)
    nfull = ncell - ncell % 8
    for c0 in range(0, nfull, 8):
        for u in range(8):
            acc[u] += kern[c0 + u] * (1.0 - P[c0 + u])
    tot = 0.0
    for c in range(nfull, ncell):
        tot += kern[c] * (1.0 - P[c])
    for u in range(8):
        tot += acc[u]
    return tot


# Two functions, the isotropic and the anisotropic metric, each compiled serial and parallel
# (multiprox.jit.serial_and_parallel): four top-level kernels, each with a cache index of its own,
# so processes that compile and load them side by side never mix the isotropic and anisotropic
# machine code (tests/test_numba_cache.py). The serial ones serve a few rows (one world's robots):
# a parallel launch costs more than a row there, and on a loaded machine it can stall for a
# scheduler time slice (measured with one numba thread, one row: 400 us against 45). All four run
# the same inlined row code, so the serial and parallel results are the same bits. The metric is a
# constant written in each loop body: handed through a shared inlined helper it reaches the
# parallel kernel's outlined loop as a run-time argument (measured 6-9 % more CPU time).
_PARALLEL_MIN_ROWS = 4


def _cost_iso(px, py, vx, vy, mask, thr, gain, xs, run_k, run_i0, run_i1, run_off, kern, T0, T1, T2,
              shift, s_min, s_cut):  # fmt: skip
    """C per robot row, isotropic metric."""
    out = np.zeros(px.shape[0])
    for b in prange(px.shape[0]):
        out[b] = _row_cost(b, False, px, py, vx, vy, mask, thr, gain, xs, run_k, run_i0, run_i1,
                           run_off, kern, T0, T1, T2, shift, s_min, s_cut)  # fmt: skip
    return out


def _cost_aniso(px, py, vx, vy, mask, thr, gain, xs, run_k, run_i0, run_i1, run_off, kern, T0, T1,
                T2, shift, s_min, s_cut):  # fmt: skip
    """C per robot row, anisotropic metric (moving humans' fields stretched ahead of them)."""
    out = np.zeros(px.shape[0])
    for b in prange(px.shape[0]):
        out[b] = _row_cost(b, True, px, py, vx, vy, mask, thr, gain, xs, run_k, run_i0, run_i1,
                           run_off, kern, T0, T1, T2, shift, s_min, s_cut)  # fmt: skip
    return out


_cost_iso, _cost_iso_parallel = serial_and_parallel(_cost_iso, fastmath={"contract"})
_cost_aniso, _cost_aniso_parallel = serial_and_parallel(_cost_aniso, fastmath={"contract"})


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
    Agrees with :func:`proxemic_cost_reference` to ``proxemic_error_bound`` (4.0e-7 for 15
    humans with the default params; measured ~1e-10).
    """
    xy, m, vel = _check_inputs(human_xy, mask, human_vel, anisotropic)
    B, H = m.shape
    if B == 0 or H == 0 or not m.any():
        return np.zeros(B)
    t = proxemic_tables(params)
    px = np.ascontiguousarray(xy[..., 0])
    py = np.ascontiguousarray(xy[..., 1])
    if anisotropic:
        vx = np.ascontiguousarray(vel[..., 0])
        vy = np.ascontiguousarray(vel[..., 1])
    else:
        vx = vy = np.zeros((0, 0))
    if B < _PARALLEL_MIN_ROWS or numba.get_num_threads() == 1:
        cost_kernel = _cost_aniso if anisotropic else _cost_iso
    else:
        cost_kernel = _cost_aniso_parallel if anisotropic else _cost_iso_parallel
    return run(cost_kernel, px, py, vx, vy, m, float(params.aniso_speed_threshold),
                  float(params.aniso_front_gain), t.xs, t.run_k, t.run_i0, t.run_i1,
                  t.run_off, t.kern, t.TK[0], t.TK[1], t.TK[2], t.shift, t.s_min,
                  t.s_cut)  # fmt: skip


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
        vx, vy = vel[j] if vel is not None else (0.0, 0.0)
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
