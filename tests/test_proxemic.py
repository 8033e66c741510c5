"""Proxemic cost: numba kernel vs float64 numpy reference, hand-computed cases, invariants."""

import math

import numpy as np
import pytest

from multiprox.reward.proxemic import (
    ProxemicParams,
    ProxemicZone,
    proxemic_cost,
    proxemic_cost_reference,
    proxemic_error_bound,
    proxemic_field,
    proxemic_maps,
    proxemic_tables,
)

TOL = 1e-6
DEFAULT = ProxemicParams()


def _crowd(rng, B, H, r_max=5.0, p_mask=0.8):
    r = r_max * np.sqrt(rng.uniform(0, 1, (B, H)))
    th = rng.uniform(-np.pi, np.pi, (B, H))
    xy = np.stack([r * np.cos(th), r * np.sin(th)], -1)
    return xy, rng.uniform(0, 1, (B, H)) < p_mask


def _check(xy, mask, params=DEFAULT, vel=None, aniso=False):
    c = proxemic_cost(xy, mask, params, human_vel=vel, anisotropic=aniso)
    ref = proxemic_cost_reference(xy, mask, params, human_vel=vel, anisotropic=aniso)
    assert c.shape == (xy.shape[0],) and c.dtype == np.float64
    np.testing.assert_allclose(c, ref, rtol=0, atol=TOL)
    return c, ref


def test_defaults_are_the_papers():
    p = ProxemicParams()
    assert [(z.name, z.mu, z.sigma, z.amplitude) for z in p.zones] == [
        ("intimate", 0.0, 0.2, 0.5), ("personal", 0.45, 0.3, 0.3),
        ("social", 1.0, 0.5, 0.15), ("public", 2.6, 0.9, 0.05),
    ]  # fmt: skip
    assert p.fov_range == 5.0 and p.fov_angle == pytest.approx(2 * math.pi)
    assert p.resolution == 0.1 and p.sigma_r == pytest.approx(5.0 / 1.5) and p.lam == 15.0
    assert p.grid_side == 101
    m = proxemic_maps(np.zeros((0, 2)), np.zeros(0, bool))
    assert m["M"].shape == (101, 101) and m["K"].sum() == pytest.approx(1.0, abs=1e-12)
    assert m["x"][50] == 0.0 and m["x"][0] == pytest.approx(-5.0)


def test_random_crowds_match_reference():
    rng = np.random.default_rng(0)
    xy, mask = _crowd(rng, 24, 15)
    xy[:4] *= 1.4  # some humans beyond the range (still "detected" on purpose)
    c, _ = _check(xy, mask)
    assert np.all((c >= 0) & (c < 1))


@pytest.mark.parametrize("aniso", [False, True])
def test_every_detected_count_matches_reference(aniso):
    # a row's last pass holds 1-4 humans and has its own loop: every count 1..11 (each pass
    # size, after zero, one and two full passes) against the reference
    rng = np.random.default_rng(7)
    for H in range(1, 12):
        xy, _ = _crowd(rng, 3, H, r_max=4.0)
        vel = rng.normal(0, 0.8, xy.shape) if aniso else None
        _check(xy, np.ones((3, H), bool), vel=vel, aniso=aniso)


def test_kernel_error_is_far_below_the_bound():
    rng = np.random.default_rng(1)
    xy, _ = _crowd(rng, 8, 15)
    mask = np.ones((8, 15), bool)
    c = proxemic_cost(xy, mask)
    ref = proxemic_cost_reference(xy, mask)
    bound = proxemic_error_bound(DEFAULT, 15)
    assert bound < 0.5 * TOL  # the budget: 15 humans x (2e-8 interpolation + 1e-8 cut-off)
    assert np.abs(c - ref).max() <= 1e-3 * bound  # measured ~1e-10: errors cancel
    t = proxemic_tables(DEFAULT)
    assert t.interp_measured <= t.interp_bound <= 2e-8
    assert t.octave_bits == 6 and t.T.size == 4 * (t.T.size // 4)


def test_table_matches_G_in_every_octave():
    """Evaluate the table the way the kernel does (bits of s) on random s, against G."""
    t = proxemic_tables(DEFAULT)
    rng = np.random.default_rng(7)
    s = np.concatenate([10.0 ** rng.uniform(-18, np.log10(t.s_cut), 20000),
                        [t.s_min, 0.25, 1.0, 2.0, 4.0, t.s_cut * 0.999]])  # fmt: skip
    bits = np.clip(s, t.s_min, t.s_cut).view(np.uint64)
    idx = ((bits >> np.uint64(t.shift)) - np.uint64(t.base)).astype(np.int64) * 4
    w = (bits & np.uint64((1 << t.shift) - 1)).astype(np.float64) * t.frac
    approx = t.T[idx] + w * (t.T[idx + 1] + w * t.T[idx + 2])
    exact = np.exp(-proxemic_field(np.sqrt(s)))
    assert np.abs(approx - exact).max() <= t.interp_bound
    # the kernel's copy (columns indexed by bits >> shift, quadratics in s itself) gives the
    # same values up to rounding
    col = (bits >> np.uint64(t.shift)).astype(np.int64)
    sc = bits.view(np.float64)
    approx_k = t.TK[0, col] + sc * (t.TK[1, col] + sc * t.TK[2, col])
    np.testing.assert_allclose(approx_k, approx, rtol=0, atol=2e-15)
    # at and beyond the cut-off the table is exactly 1, and the true G is within eps_cut of 1
    b = np.array([t.s_cut]).view(np.uint64)
    i = int(((b >> np.uint64(t.shift)) - np.uint64(t.base))[0]) * 4
    assert t.T[i : i + 3].tolist() == [1.0, 0.0, 0.0]
    assert 1.0 - np.exp(-proxemic_field(t.d_cut)) <= t.cut_bound


def test_human_exactly_on_a_cell_centre_and_far_outside():
    # s = 0 at the cell under the human (clamped to s_min), and humans beyond d_cut of
    # every cell contribute nothing
    xy = np.array([[[0.0, 0.0], [1.2, -0.7]], [[30.0, 0.0], [0.0, -40.0]]])
    mask = np.ones((2, 2), bool)
    c, ref = _check(xy, mask)
    assert c[1] == 0.0


def test_empty_crowds():
    assert proxemic_cost(np.zeros((3, 0, 2)), np.zeros((3, 0), bool)).tolist() == [0, 0, 0]
    assert proxemic_cost_reference(np.zeros((3, 0, 2)), np.zeros((3, 0), bool)).tolist() == [0] * 3
    xy = np.ones((2, 4, 2))
    assert proxemic_cost(xy, np.zeros((2, 4), bool)).tolist() == [0.0, 0.0]
    assert proxemic_cost(np.zeros((0, 3, 2)), np.zeros((0, 3), bool)).shape == (0,)
    # masked-out humans are ignored even when their coordinates are garbage
    xy = np.array([[[np.nan, np.nan], [1.0, 0.5]]])
    mask = np.array([[False, True]])
    np.testing.assert_allclose(proxemic_cost(xy, mask), proxemic_cost(xy[:, 1:], mask[:, 1:]))
    # rows with and without humans in one batch
    xy = np.array([[[1.0, 0.0]], [[1.0, 0.0]]])
    c = proxemic_cost(xy, np.array([[True], [False]]))
    assert c[0] > 0 and c[1] == 0.0


@pytest.mark.parametrize("angle_deg", [60, 90, 180, 270, 360])
def test_humans_on_the_fov_border(angle_deg):
    p = ProxemicParams(fov_angle=math.radians(angle_deg))
    a = p.fov_angle / 2
    R = p.fov_range
    pts = [(R, 0.0), (R * math.cos(a), R * math.sin(a)), (R * math.cos(a), -R * math.sin(a)),
           (2.0 * math.cos(a), 2.0 * math.sin(a)), (0.0, 0.0), (-R, 0.0), (0.0, R)]  # fmt: skip
    xy = np.array(pts)[None]
    _check(xy, np.ones((1, len(pts)), bool), p)


def test_omega_border_inclusion():
    p = ProxemicParams()
    om = proxemic_maps(np.zeros((0, 2)), np.zeros(0, bool), p)["omega"]
    n = p.half_cells
    assert om[n, 2 * n] and om[n, 0] and om[2 * n, n] and om[0, n]  # (+-R, 0), (0, +-R)
    assert not om[0, 0]
    p90 = ProxemicParams(fov_angle=math.pi / 2)
    om = proxemic_maps(np.zeros((0, 2)), np.zeros(0, bool), p90)["omega"]
    # cells exactly on the +-45 deg rays are inside, the robot's own cell is inside
    assert om[n + 10, n + 10] and om[n - 10, n + 10] and om[n, n]
    assert not om[n + 11, n + 10] and not om[n, n - 1]


@pytest.mark.parametrize(
    "kw",
    [
        {"fov_angle": math.radians(60)},
        {"fov_angle": math.radians(90)},
        {"fov_angle": math.radians(200)},
        {"resolution": 0.05},
        {"resolution": 0.2},
        {"fov_range": 2.0},
        {"fov_range": 3.5, "resolution": 0.2, "fov_angle": math.radians(120)},
        {"kernel_sigma": 1.0},
    ],
)
def test_other_fovs_and_resolutions(kw):
    p = ProxemicParams(**kw)
    rng = np.random.default_rng(2)
    xy, mask = _crowd(rng, 6, 12, r_max=p.fov_range * 1.2)
    _check(xy, mask, p)


def test_custom_zones():
    p = ProxemicParams(zones=(ProxemicZone("a", 0.3, 0.15, 1.0), ProxemicZone("b", 1.5, 0.6, 0.2)))
    rng = np.random.default_rng(3)
    xy, mask = _crowd(rng, 4, 10)
    _check(xy, mask, p)


def test_anisotropic_matches_reference():
    rng = np.random.default_rng(4)
    xy, mask = _crowd(rng, 10, 15)
    vel = rng.normal(0, 0.8, xy.shape)
    vel[:, :3] *= 0.01  # below the speed threshold: isotropic
    _check(xy, mask, DEFAULT, vel, True)
    _check(xy, mask, ProxemicParams(fov_angle=math.radians(90)), vel, True)


def test_anisotropic_geometry():
    # a human moving along +x: the field reaches further ahead (stretched by f = 1 + |v|)
    p = DEFAULT
    vel = np.array([[1.0, 0.0]])
    m = proxemic_maps(np.array([[0.0, 0.0]]), np.array([True]), p, vel, anisotropic=True)
    n = p.half_cells
    ahead, behind = m["M"][n, n + 8], m["M"][n, n - 8]  # 0.8 m ahead / behind
    # ahead: d = 0.8 / 2 = 0.4 ; behind: d = 0.8 ; sideways unchanged
    phi = proxemic_field(np.array([0.4, 0.8]), p)
    assert ahead == pytest.approx(1 - math.exp(-phi[0]), abs=1e-12)
    assert behind == pytest.approx(1 - math.exp(-phi[1]), abs=1e-12)
    iso = proxemic_maps(np.array([[0.0, 0.0]]), np.array([True]), p)
    assert m["M"][n + 8, n] == pytest.approx(iso["M"][n + 8, n], abs=1e-15)
    # slow humans are isotropic
    slow = proxemic_cost(np.zeros((1, 1, 2)), np.ones((1, 1), bool), p,
                         human_vel=np.full((1, 1, 2), 0.02), anisotropic=True)  # fmt: skip
    assert slow[0] == pytest.approx(proxemic_cost(np.zeros((1, 1, 2)), np.ones((1, 1), bool))[0],
                                    abs=1e-15)  # fmt: skip
    with pytest.raises(ValueError):
        proxemic_cost(np.zeros((1, 1, 2)), np.ones((1, 1), bool), anisotropic=True)


def _independent_cost(px, py, R, res, zones, sigma_r):
    """Pure-python loops over integer cell offsets with math.exp (full disk)."""
    n = round(R / res)
    num = den = 0.0
    for k in range(-n, n + 1):
        for i in range(-n, n + 1):
            x, y = i * res, k * res
            if x * x + y * y > R * R * (1 + 1e-9):
                continue
            d = math.hypot(x - px, y - py)
            phi = sum(a * math.exp(-((d - mu) ** 2) / (2 * s * s)) for mu, s, a in zones)
            kap = math.exp(-(x * x + y * y) / (2 * sigma_r**2))
            num += kap * (1 - math.exp(-phi))
            den += kap
    return num / den


def test_one_human_at_the_origin_by_hand():
    zones = [(0.0, 0.2, 0.5), (0.45, 0.3, 0.3), (1.0, 0.5, 0.15), (2.6, 0.9, 0.05)]
    phi0 = sum(a * math.exp(-(mu**2) / (2 * s * s)) for mu, s, a in zones)
    assert phi0 == pytest.approx(0.5 + 0.3 * math.exp(-1.125) + 0.15 * math.exp(-2)
                                 + 0.05 * math.exp(-6.76 / 1.62), rel=1e-14)  # fmt: skip
    M0 = 1 - math.exp(-phi0)
    m = proxemic_maps(np.zeros((1, 2)), np.ones(1, bool))
    n = DEFAULT.half_cells
    assert m["M"][n, n] == pytest.approx(M0, abs=1e-15)
    assert M0 == pytest.approx(0.4612, abs=1e-4)
    c = proxemic_cost(np.zeros((1, 1, 2)), np.ones((1, 1), bool))[0]
    assert 0 < c < M0  # a weighted mean of M, whose maximum is at the human
    # independent evaluation on a smaller grid (R = 2 m, 0.2 m cells) and on the default one
    p = ProxemicParams(fov_range=2.0, resolution=0.2)
    ind = _independent_cost(0.0, 0.0, 2.0, 0.2, zones, 2.0 / 1.5)
    assert proxemic_cost(np.zeros((1, 1, 2)), np.ones((1, 1), bool), p)[0] == pytest.approx(ind, abs=1e-7)
    ind = _independent_cost(0.0, 0.0, 5.0, 0.1, zones, 5.0 / 1.5)
    assert c == pytest.approx(ind, abs=1e-7)
    ind = _independent_cost(1.3, -0.7, 5.0, 0.1, zones, 5.0 / 1.5)
    c = proxemic_cost(np.array([[[1.3, -0.7]]]), np.ones((1, 1), bool))[0]
    assert c == pytest.approx(ind, abs=1e-7)


def test_far_human_costs_nothing():
    xy = np.array([[[50.0, 0.0]], [[0.0, -12.0]]])
    mask = np.ones((2, 1), bool)
    c = proxemic_cost(xy, mask)
    ref = proxemic_cost_reference(xy, mask)
    # C <= max_Omega M <= phi(d_min): d_min = 45 m and 7 m
    bound = proxemic_field(np.array([45.0, 7.0]))
    assert np.all(c >= 0) and np.all(ref >= 0)
    assert np.all(ref <= bound) and np.all(c <= bound + 2e-9)
    assert c[0] == 0.0


def test_bounds_zero_to_one_dense_crowd():
    rng = np.random.default_rng(5)
    xy = rng.normal(0, 0.3, (2, 60, 2))  # 60 humans piled on the robot
    c, _ref = _check(xy, np.ones((2, 60), bool))
    assert np.all((c > 0.5) & (c < 1))


def test_rotation_by_90_degrees_is_exact():
    rng = np.random.default_rng(6)
    xy, mask = _crowd(rng, 4, 15)
    rots = [xy, np.stack([-xy[..., 1], xy[..., 0]], -1), -xy, np.stack([xy[..., 1], -xy[..., 0]], -1)]
    cs = [proxemic_cost(r, mask) for r in rots]
    for c in cs[1:]:
        np.testing.assert_allclose(c, cs[0], rtol=0, atol=1e-13)


def test_rotation_symmetry_full_fov():
    # Arbitrary rotations change C only through the grid discretisation: the field moves
    # relative to the fixed staircase border of Omega (a ~h/R fraction of the area) and the
    # cell sampling.  Measured spread is 1.7e-4 relative at 0.1 m (1.0e-4 at 0.05 m, shrinking
    # with the cell size); 1e-3 gives a 6x margin.
    rng = np.random.default_rng(7)
    xy = rng.uniform(-3.5, 3.5, (6, 2))
    ang = rng.uniform(0, 2 * np.pi, 12)
    c, s = np.cos(ang), np.sin(ang)
    rot = np.stack([c[:, None] * xy[:, 0] - s[:, None] * xy[:, 1],
                    s[:, None] * xy[:, 0] + c[:, None] * xy[:, 1]], -1)  # fmt: skip
    cs = proxemic_cost(rot, np.ones(rot.shape[:2], bool))
    assert (cs.max() - cs.min()) / cs.mean() < 1e-3


def test_maps_and_reference_agree():
    rng = np.random.default_rng(8)
    xy, mask = _crowd(rng, 1, 9)
    m = proxemic_maps(xy[0], mask[0])
    assert m["C"] == pytest.approx(proxemic_cost_reference(xy, mask)[0], abs=1e-15)
    assert np.all(m["K"][~m["omega"]] == 0) and np.all(m["K"][m["omega"]] > 0)
    assert np.all((m["M"] >= 0) & (m["M"] < 1))


def test_params_validation():
    with pytest.raises(ValueError):
        ProxemicParams(fov_range=0)
    with pytest.raises(ValueError):
        ProxemicParams(fov_angle=7.0)
    with pytest.raises(ValueError):
        ProxemicParams(zones=(ProxemicZone("x", 0.0, 0.0, 1.0),))
    with pytest.raises(ValueError):
        proxemic_cost(np.zeros((2, 3)), np.ones((2, 3), bool))
    with pytest.raises(ValueError):
        proxemic_cost(np.zeros((2, 3, 2)), np.ones((2, 4), bool))
    hash(ProxemicParams())  # frozen, usable as a cache key


def test_random_params_match_reference_within_the_bound():
    """Random zone tables, ranges, apertures, resolutions and stretch gains."""
    rng = np.random.default_rng(42)
    for _ in range(6):
        zones = tuple(
            ProxemicZone(f"z{k}", float(rng.uniform(0, 2.5)), float(rng.uniform(0.1, 1.2)),
                         float(rng.uniform(0.01, 0.8)))
            for k in range(int(rng.integers(1, 5)))
        )  # fmt: skip
        p = ProxemicParams(zones=zones, fov_range=float(rng.uniform(1.5, 6)),
                           fov_angle=float(rng.uniform(0.5, 2 * math.pi)),
                           resolution=float(rng.choice([0.05, 0.1, 0.2])),
                           aniso_front_gain=float(rng.uniform(0, 2)))  # fmt: skip
        H = int(rng.integers(1, 23))
        xy, mask = _crowd(rng, 3, H, r_max=1.2 * p.fov_range, p_mask=0.85)
        vel = rng.normal(0, 1, xy.shape)
        for aniso in (False, True):
            c = proxemic_cost(xy, mask, p, human_vel=vel, anisotropic=aniso)
            ref = proxemic_cost_reference(xy, mask, p, human_vel=vel, anisotropic=aniso)
            assert np.abs(c - ref).max() <= min(proxemic_error_bound(p, H), TOL)


def test_params_are_built_from_the_config_with_every_field_settable():
    """Every ProxemicParams field has a config key (reward.proxemic.*, env.sensing.*): a config
    that sets each to a non-default value gives params that differ from the defaults in every
    field; the defaults are the config's, and a bad value is the config's one-line error."""
    from dataclasses import fields

    from multiprox.config import ConfigError, load_config

    assert ProxemicParams.from_config(load_config()) == ProxemicParams()
    cfg = load_config(
        None,
        {
            "reward.proxemic.zones": {"near": [0.1, 0.5, 2.0]},
            "env.sensing.fov_range": 4.0,
            "env.sensing.fov_angle": 180.0,
            "reward.proxemic.resolution": 0.2,
            "reward.proxemic.kernel_sigma": 2.0,
            "reward.proxemic.lam": 3.0,
            "reward.proxemic.aniso_speed_threshold": 0.1,
            "reward.proxemic.aniso_front_gain": 0.5,
        },
    )
    p = ProxemicParams.from_config(cfg)
    assert [f.name for f in fields(p) if getattr(p, f.name) == getattr(DEFAULT, f.name)] == []
    assert p.zones == (ProxemicZone("near", 0.1, 0.5, 2.0),) and p.fov_angle == pytest.approx(math.pi)
    assert (p.aniso_front_gain, p.lam, p.kernel_sigma) == (0.5, 3.0, 2.0)
    with pytest.raises(ConfigError, match=r"^reward\.proxemic\.aniso_front_gain must be >= 0, got -1\.0$"):
        load_config(None, {"reward.proxemic.aniso_front_gain": -1})
    with pytest.raises(ConfigError, match=r"^aniso_front_gain must be >= 0, got -1\.0$"):
        ProxemicParams(aniso_front_gain=-1.0)
    with pytest.raises(ConfigError, match=r"^lam must be >= 0"):
        ProxemicParams(lam=-1.0)


def test_the_front_gain_set_in_the_config_changes_the_anisotropic_cost():
    from multiprox.config import load_config

    xy, mask = np.array([[[1.0, 0.0]]]), np.ones((1, 1), bool)
    vel = np.array([[[-1.0, 0.0]]])  # walking at the robot: the front stretch reaches it
    params = [
        ProxemicParams.from_config(load_config(None, {"reward.proxemic.aniso_front_gain": g}))
        for g in (0, 1, 2)
    ]
    costs = [proxemic_cost(xy, mask, p, human_vel=vel, anisotropic=True)[0] for p in params]
    assert costs[0] < costs[1] < costs[2]


def test_the_world_builds_its_params_from_the_config():
    from multiprox.config import load_config
    from multiprox.env.world import proxemic_params

    cfg = load_config(None, {"reward.proxemic.aniso_front_gain": 0.5})
    assert proxemic_params(cfg) == ProxemicParams.from_config(cfg)
