import math
import warnings

import numpy as np
import pytest

from multiprox.eval.metrics import (
    METRIC_KEYS,
    aggregate,
    aggregate_common_success,
    collision_anatomy,
    episode_metrics,
    summarise_collisions,
    surface_distances,
    time_to_collision,
)

DT = 0.25


def straight(x0, x1, y=0.0, dt=DT, speed=1.0):
    n = round(abs(x1 - x0) / (speed * dt))
    xs = np.linspace(x0, x1, n + 1)
    return np.stack([xs, np.full_like(xs, y)], axis=-1)


def test_keys_and_types():
    r = straight(0, 2)
    m = episode_metrics(r, np.zeros((len(r), 1, 2)) + [5.0, 5.0])
    assert tuple(m) == METRIC_KEYS
    assert m["outcome"] == "success"
    assert all(isinstance(m[k], float) for k in METRIC_KEYS[1:])


def test_straight_pass_known_clearance():
    # robot walks y=0 from x=-5 to 5 at 1 m/s (40 steps); a human stands at (0, 0.8)
    r = straight(-5, 5)
    h = np.tile([[0.0, 0.8]], (len(r), 1, 1))
    m = episode_metrics(r, h, dt=DT)
    assert m["TL"] == pytest.approx(10.0)
    assert m["TT"] == pytest.approx(10.0)
    assert m["MD"] == pytest.approx(0.2)
    # d <= 0.25 for |x| <= 0.287 -> x in {-0.25, 0, 0.25}: 3 of 40 steps
    assert m["SC_0.25"] == pytest.approx(7.5)
    # d <= 0.45 for |x| <= 0.680 -> 5 of 40 steps
    assert m["SC_0.45"] == pytest.approx(12.5)
    # a never-walking human counts as "front"
    assert m["SC_0.45_front"] == pytest.approx(100.0)
    assert m["SC_0.45_back"] == pytest.approx(0.0)
    # lateral offset 0.8 > 0.6: never on a collision course
    assert math.isnan(m["TTC"])
    assert m["JE"] == pytest.approx(0.0, abs=1e-9)


def test_clearance_exactly_at_threshold_counts():
    r = straight(-5, 5)
    h = np.tile([[0.0, 1.05]], (len(r), 1, 1))  # d = 0.45 exactly at x = 0
    m = episode_metrics(r, h)
    assert m["MD"] == pytest.approx(0.45)
    assert m["SC_0.45"] == pytest.approx(100.0 / 40)
    assert m["SC_0.25"] == 0.0


def test_mixed_radii_and_clamp():
    r = np.array([[0.0, 0.0], [0.0, 0.0]])
    h = np.array([[[1.0, 0.0], [0.5, 0.0]]] * 2)
    d = surface_distances(r, h, 0.3, [0.3, 0.4])
    np.testing.assert_allclose(d[1], [0.4, 0.0])  # second overlaps -> clamped at 0


def test_head_on_ttc():
    # robot +x at 1 m/s from 0; human -x at 1 m/s from 10; 10 steps, closing speed 2 m/s
    t = np.arange(11) * DT
    r = np.stack([t, 0 * t], -1)
    h = np.stack([10 - t, 0 * t], -1)[:, None, :]
    m = episode_metrics(r, h, dt=DT)
    expected = np.mean([(10 - 0.5 * k - 0.6) / 2 for k in range(1, 11)])
    assert m["TTC"] == pytest.approx(expected)
    assert m["TTC"] == pytest.approx(3.325)
    # horizon cap drops the steps with TTC > 3 s
    m2 = episode_metrics(r, h, dt=DT, ttc_horizon=3.0)
    kept = [v for v in [(10 - 0.5 * k - 0.6) / 2 for k in range(1, 11)] if v <= 3.0]
    assert m2["TTC"] == pytest.approx(np.mean(kept))


def test_ttc_horizon_is_inclusive_and_beyond_it_means_no_collision_course():
    # head-on at closing speed 2 m/s, R = 0.6: at step k the gap is 10 - 0.5 k m, TTC = (9.4 - 0.5 k) / 2
    t = np.arange(11) * DT
    r = np.stack([t, 0 * t], -1)
    h = np.stack([10 - t, 0 * t], -1)[:, None, :]
    # steps 1..10 give 4.45, 4.2, ..., 2.2 s; a 3.2 s horizon keeps k = 6..10 (3.2 exactly included)
    m = episode_metrics(r, h, dt=DT, ttc_horizon=3.2)
    assert m["TTC"] == pytest.approx(np.mean([3.2, 2.95, 2.7, 2.45, 2.2]))
    # every step beyond the horizon: the episode has no TTC (NaN), it is not counted as 0 or as the cap
    assert math.isnan(episode_metrics(r, h, dt=DT, ttc_horizon=2.0)["TTC"])
    # an episode without a value does not enter the aggregate
    a = aggregate([episode_metrics(r, h, dt=DT, ttc_horizon=hz) for hz in (2.0, 3.2)])
    assert a["TTC"] == pytest.approx(2.7) and a["n_TTC"] == 1


def test_time_to_collision_cases():
    # offset hit: dp=(5, 0.3), dv=(-1,0), R=0.6 -> t = 5 - sqrt(0.36-0.09)
    assert time_to_collision([5, 0.3], [-1, 0], 0.6) == pytest.approx(5 - math.sqrt(0.27))
    assert math.isnan(time_to_collision([5, 0.0], [1, 0], 0.6))  # moving apart
    assert math.isnan(time_to_collision([5, 1.0], [-1, 0], 0.6))  # passes wide
    assert math.isnan(time_to_collision([5, 0.0], [0, 0], 0.6))  # no relative motion
    assert time_to_collision([0.5, 0.0], [1, 0], 0.6) == 0.0  # already overlapping
    assert time_to_collision([0.6, 0.0], [-1, 0], 0.6) == pytest.approx(0.0)  # touching
    v = time_to_collision([[5, 0.0], [5, 0.0]], [[-1, 0], [1, 0]], [0.6, 0.6])
    assert v[0] == pytest.approx(4.4) and math.isnan(v[1])


def test_ttc_closest_human_only():
    # closest human (static, beside the path, never hit) hides a far one on collision course
    t = np.arange(5) * DT
    r = np.stack([t, 0 * t], -1)
    near = np.tile([0.5, 0.9], (5, 1))
    far = np.stack([20 - t, 0 * t], -1)
    m = episode_metrics(r, np.stack([near, far], 1))
    assert math.isnan(m["TTC"])


def test_cubic_positions_constant_jerk():
    k = np.arange(21)
    t = k * DT
    cx, cy = 0.2, -0.1
    r = np.stack([cx * t**3 + 0.5 * t**2 + t, cy * t**3 - 0.3 * t**2], -1)
    m = episode_metrics(r, None, dt=DT)
    assert m["JE"] == pytest.approx(6 * math.hypot(cx, cy), rel=1e-6)
    # fewer than 3 steps: no jerk
    assert math.isnan(episode_metrics(r[:3], None)["JE"])
    assert not math.isnan(episode_metrics(r[:4], None)["JE"])


def _walker(steps=40, speed=1.0):
    x = np.arange(steps + 1) * DT * speed
    return np.stack([x, 0 * x], -1)


def test_front_and_back_of_walking_human():
    hum = _walker()
    ahead = hum + [0.9, 0.0]  # robot walks alongside, 0.3 m in front
    behind = hum + [-0.9, 0.0]
    mf = episode_metrics(ahead, hum[:, None], dt=DT)
    mb = episode_metrics(behind, hum[:, None], dt=DT)
    assert mf["SC_0.45"] == pytest.approx(100.0)
    assert (mf["SC_0.45_front"], mf["SC_0.45_back"]) == pytest.approx((100.0, 0.0))
    assert (mb["SC_0.45_front"], mb["SC_0.45_back"]) == pytest.approx((0.0, 100.0))


def test_front_back_split_passing_standing_robot():
    # human walks y=0 from 0 to 10; robot stands at (5.1, 0.9): intrusions at x_h in
    # {4.75, 5.0} (robot ahead) and {5.25, 5.5} (robot behind)
    hum = _walker()
    rob = np.tile([5.1, 0.9], (len(hum), 1))
    m = episode_metrics(rob, hum[:, None], dt=DT)
    assert m["SC_0.45"] == pytest.approx(100 * 4 / 40)
    assert m["SC_0.45_front"] == pytest.approx(50.0)
    assert m["SC_0.45_back"] == pytest.approx(50.0)
    assert m["SC_0.45_front"] + m["SC_0.45_back"] == pytest.approx(100.0)
    assert m["TL"] == 0.0


def test_heading_kept_after_stopping_and_override():
    # human walks +x for 4 steps then stands; robot appears 0.3 m ahead of it afterwards
    x = np.concatenate([np.arange(5) * DT, np.full(6, 1.0)])
    hum = np.stack([x, 0 * x], -1)
    rob = np.tile([5.0, 5.0], (len(x), 1))
    rob[5:] = [1.9, 0.0]
    m = episode_metrics(rob, hum[:, None])
    assert m["SC_0.45_front"] == pytest.approx(100.0)
    # an explicit velocity facing -x makes the same intrusions "back"
    hv = np.zeros((len(x), 1, 2))
    hv[:, 0, 0] = -1.0
    m2 = episode_metrics(rob, hum[:, None], human_vel=hv)
    assert m2["SC_0.45_back"] == pytest.approx(100.0)


def test_zero_humans():
    r = straight(0, 3)
    for h in (np.zeros((len(r), 0, 2)), None):
        m = episode_metrics(r, h, outcome="timeout")
        assert m["TL"] == pytest.approx(3.0) and m["TT"] == pytest.approx(3.0)
        assert math.isnan(m["MD"]) and math.isnan(m["TTC"])
        assert m["SC_0.25"] == 0.0 and m["SC_0.45"] == 0.0
        assert math.isnan(m["SC_0.45_front"]) and math.isnan(m["SC_0.45_back"])
        assert m["JE"] == pytest.approx(0.0, abs=1e-9)


def test_absent_human_nan_positions_ignored():
    r = straight(0, 2)
    h = np.tile([[1.0, 0.5], [1.0, 5.0]], (len(r), 1, 1)).astype(float)
    h[:, 0] = np.nan  # human 0 never present
    m = episode_metrics(r, h)
    assert m["MD"] == pytest.approx(5.0 - 0.6, abs=1e-9)


def test_zero_steps_and_validation():
    m = episode_metrics(np.zeros((1, 2)), np.zeros((1, 2, 2)) + 3.0)
    assert m["TL"] == 0.0 and m["TT"] == 0.0 and math.isnan(m["MD"])
    with pytest.raises(ValueError):
        episode_metrics(np.zeros((3, 2)), np.zeros((3, 1, 2)), outcome="win")
    with pytest.raises(ValueError):
        episode_metrics(np.zeros((3, 2)), np.zeros((4, 1, 2)))
    with pytest.raises(ValueError):
        episode_metrics(np.zeros((3, 2)), np.zeros((3, 2, 2)), human_radius=[0.3, 0.3, 0.3])


def test_aggregate_rates_and_success_only_means():
    nan = float("nan")
    base = {k: nan for k in METRIC_KEYS[1:]}
    eps = [
        {**base, "outcome": "success", "TL": 10.0, "MD": 0.5, "TTC": 2.0, "JE": 1.0},
        {**base, "outcome": "success", "TL": 12.0, "MD": 0.7, "TTC": nan, "JE": 3.0},
        {**base, "outcome": "collision", "TL": 1.0, "MD": 0.0, "TTC": 0.1, "JE": 50.0},
        {**base, "outcome": "timeout", "TL": 30.0, "MD": 0.2, "TTC": 5.0, "JE": 9.0},
    ]
    a = aggregate(eps)
    assert (a["SR"], a["CR"], a["TO"]) == (0.5, 0.25, 0.25)
    assert a["SR"] + a["CR"] + a["TO"] == pytest.approx(1.0)
    assert a["n_episodes"] == 4 and a["n_success"] == 2
    assert a["TL"] == pytest.approx(11.0)
    assert a["MD"] == pytest.approx(0.6)
    assert a["TTC"] == pytest.approx(2.0) and a["n_TTC"] == 1
    assert a["JE"] == pytest.approx(2.0)
    assert math.isnan(a["SC_0.45_front"]) and a["n_SC_0.45_front"] == 0
    al = aggregate(eps, success_only=False)
    assert al["TL"] == pytest.approx(53.0 / 4)
    e = aggregate([])
    assert math.isnan(e["SR"]) and e["n_episodes"] == 0


def test_aggregate_end_to_end():
    r = straight(-5, 5)
    h = np.tile([[0.0, 0.8]], (len(r), 1, 1))
    ms = [episode_metrics(r, h, outcome=o) for o in ("success", "success", "collision")]
    a = aggregate(ms)
    assert a["SR"] == pytest.approx(2 / 3)
    assert a["MD"] == pytest.approx(0.2)
    assert a["SC_0.45"] == pytest.approx(12.5)


def _ep(episode, outcome, robot=0, **values):
    nan = float("nan")
    return {
        **{k: nan for k in METRIC_KEYS[1:]},
        "episode": episode,
        "robot": robot,
        "outcome": outcome,
        **values,
    }


def test_common_success_means_over_the_episodes_every_model_succeeded_in():
    nan = float("nan")
    # a: succeeds in 0, 1, 2 (MD 0.2, 0.4, 0.9); b: in 1, 2, 3; c: in 0, 1, 2, 3 -> common {1, 2}
    a = [_ep(0, "success", MD=0.2), _ep(1, "success", MD=0.4, TTC=1.0), _ep(2, "success", MD=0.9, TTC=nan),
         _ep(3, "collision", MD=0.0)]  # fmt: skip
    b = [_ep(0, "timeout", MD=0.8), _ep(1, "success", MD=0.5, TTC=3.0), _ep(2, "success", MD=0.7, TTC=2.0),
         _ep(3, "success", MD=1.5)]  # fmt: skip
    c = [
        _ep(3, "success", MD=2.0),
        _ep(2, "success", MD=0.1),
        _ep(1, "success", MD=0.3),
        _ep(0, "success", MD=0.6),
    ]
    out = aggregate_common_success({"a": a, "b": b, "c": c})
    assert out["n_common"] == 2 and out["n_episodes"] == 4 and out["common"] == [(1, 0), (2, 0)]
    m = out["models"]
    assert m["a"]["MD"] == pytest.approx(0.65) and m["b"]["MD"] == pytest.approx(0.6)
    assert m["c"]["MD"] == pytest.approx(0.2)  # episodes 1 and 2 by their index, not by list order
    assert m["a"]["TTC"] == pytest.approx(1.0) and m["a"]["n_TTC"] == 1  # NaN values are skipped
    assert m["b"]["TTC"] == pytest.approx(2.5) and m["b"]["n_TTC"] == 2
    assert math.isnan(m["c"]["TTC"]) and m["c"]["n_TTC"] == 0
    # the plain success-only means differ: they average each model over its own successes
    assert aggregate(b)["MD"] == pytest.approx(0.9) and aggregate(c)["MD"] == pytest.approx(0.75)
    # no common success: every mean is NaN
    none = aggregate_common_success({"a": a, "x": [_ep(i, "collision", MD=0.1) for i in range(4)]})
    assert none["n_common"] == 0 and math.isnan(none["models"]["a"]["MD"])


def test_common_success_pairs_robots_and_refuses_different_episode_sets():
    # two robots per episode: (episode, robot) is the unit
    a = [
        _ep(0, "success", 0, MD=0.1),
        _ep(0, "success", 1, MD=0.2),
        _ep(1, "collision", 0),
        _ep(1, "success", 1, MD=0.4),
    ]
    b = [
        _ep(0, "success", 0, MD=0.5),
        _ep(0, "timeout", 1),
        _ep(1, "success", 0),
        _ep(1, "success", 1, MD=0.8),
    ]
    out = aggregate_common_success({"a": a, "b": b})
    assert out["common"] == [(0, 0), (1, 1)]
    assert out["models"]["a"]["MD"] == pytest.approx(0.25) and out["models"]["b"]["MD"] == pytest.approx(0.65)
    with pytest.raises(ValueError, match="'a' and 'short' were not evaluated on the same episodes"):
        aggregate_common_success({"a": a, "short": b[:3]})
    with pytest.raises(ValueError, match="not evaluated on the same episodes"):
        aggregate_common_success({"a": a, "b": [{**e, "episode": e["episode"] + 1} for e in b]})
    with pytest.raises(ValueError, match="at least 2 models"):
        aggregate_common_success({"a": a})
    with pytest.raises(ValueError, match="unknown outcome"):
        aggregate_common_success({"a": a, "b": [*b[:3], {**b[3], "outcome": "win"}]})


# ----------------------------------------------------------------- pinned by mutation testing
def test_validation_errors_name_the_argument():
    r = straight(0, 1)
    for bad in (np.zeros(3), np.zeros((3, 3)), np.zeros((0, 2))):  # 1-D, (T+1, 3), no step
        with pytest.raises(ValueError, match="robot_xy must have shape"):
            episode_metrics(bad, None)
    with pytest.raises(ValueError, match="robot_xy contains non-finite values"):
        episode_metrics(np.array([[0.0, 0.0], [np.nan, 0.0]]), None)
    for bad in (np.zeros((len(r) + 1, 1, 2)), np.zeros((len(r), 2)), np.zeros((len(r), 1, 3))):
        with pytest.raises(ValueError, match="human_xy must have shape"):
            episode_metrics(r, bad)
    with pytest.raises(ValueError, match="human_radius must be a float or shape"):
        episode_metrics(r, np.zeros((len(r), 2, 2)), human_radius=[0.3])
    with pytest.raises(ValueError, match="outcome must be one of"):
        episode_metrics(r, None, outcome="win")
    with pytest.raises(ValueError, match="dt must be > 0"):
        episode_metrics(r, None, dt=0.0)
    with pytest.raises(ValueError, match="human_vel must have shape"):
        episode_metrics(r, np.zeros((len(r), 1, 2)), human_vel=np.zeros((len(r), 2, 2)))
    with pytest.raises(ValueError, match="unknown outcome 'win'"):
        aggregate([{"outcome": "win"}])


def test_empty_human_arrays_mean_no_humans():
    r = straight(0, 1)
    ref = episode_metrics(r, None)
    for h in ([], np.zeros((len(r), 0)), np.zeros((0,))):
        m = episode_metrics(r, h)
        assert m["SC_0.45"] == ref["SC_0.45"] == 0.0 and math.isnan(m["MD"])


def test_surface_distance_default_radii_and_episode_radius():
    r = np.zeros((2, 2))
    h = np.array([[[2.0, 0.0]]] * 2)
    np.testing.assert_allclose(surface_distances(r, h), [[1.4], [1.4]])  # 2 - 0.3 - 0.3
    m = episode_metrics(np.array([[0.0, 0.0], [0.0, 0.25]]), h, human_radius=0.5)
    assert m["MD"] == pytest.approx(math.hypot(2.0, 0.25) - 0.8)


def test_one_step_episode_has_distance_metrics():
    m = episode_metrics(np.array([[0.0, 0.0], [0.25, 0.0]]), np.array([[[1.0, 0.0]], [[1.0, 0.0]]]))
    assert m["MD"] == pytest.approx(0.15)
    assert m["SC_0.25"] == 100.0 and m["SC_0.45_front"] == 100.0
    assert m["TTC"] == pytest.approx(0.15)  # robot at 1 m/s, human standing


def test_time_to_collision_edge_cases():
    # grazing: disc in (0, 1), and exactly tangent (disc == 0) still collides
    disc = 100 - 4 * (25 + 0.59**2 - 0.36)
    assert time_to_collision([5, 0.59], [-1, 0], 0.6) == pytest.approx((10 - math.sqrt(disc)) / 2)
    assert time_to_collision([5, 0.6], [-1, 0], 0.6) == 5.0
    # slowly moving apart (b in (0, 1)) or touching and moving apart: no collision course
    assert math.isnan(time_to_collision([1.0, 0.0], [0.1, 0.0], 0.6))
    assert math.isnan(time_to_collision([0.6, 0.0], [1.0, 0.0], 0.6))
    # the "no relative motion" threshold is 1e-9 m/s, not more, not less
    assert time_to_collision([5, 0.0], [-1e-6, 0.0], 0.6) == pytest.approx(4.4e6)
    assert math.isnan(time_to_collision([5, 0.0], [-1e-10, 0.0], 0.6))
    # scalars come back as Python floats, arrays as arrays
    assert type(time_to_collision([5, 0.3], [-1, 0], 0.6)) in (float, np.float64)
    assert time_to_collision([[5, 0.3]], [[-1, 0]], [0.6]).shape == (1,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(time_to_collision([5, 0.0], [0.0, 0.0], 0.6))  # 0 / 0
        assert math.isnan(time_to_collision([5, 1.0], [1e-170, 0.0], 0.6))  # a underflows to 0


def test_heading_carried_after_stopping_makes_intrusions_back():
    # human walks +x for 4 steps then stands; the robot appears 0.3 m *behind* it afterwards:
    # the kept heading says "back" (a standing human is not "never walked")
    x = np.concatenate([np.arange(5) * DT, np.full(6, 1.0)])
    hum = np.stack([x, 0 * x], -1)
    rob = np.tile([5.0, 5.0], (len(x), 1))
    rob[5:] = [0.1, 0.0]
    m = episode_metrics(rob, hum[:, None])
    assert (m["SC_0.45_front"], m["SC_0.45_back"]) == (0.0, 100.0)
    # walking exactly at STANDING_SPEED counts as walking
    slow = np.stack([np.arange(11) * DT * 0.05, np.zeros(11)], -1)
    rob = slow - [0.9, 0.0]  # 0.3 m clearance behind it
    hv = np.zeros((11, 1, 2))
    hv[1:, 0, 0] = 0.05
    m = episode_metrics(rob, slow[:, None], human_vel=hv)
    assert m["SC_0.45_back"] == 100.0


def test_initial_velocity_seeds_the_heading_of_a_standing_human():
    # a human standing from step 1 on, robot 0.3 m on its -x side: with human_vel[0] = (-1, 0)
    # (it had been walking towards -x) the robot is in front; (1, 0): behind; a human_vel[0]
    # slower than STANDING_SPEED gives no heading (counted as front), exactly 0.05 gives one
    hum = np.zeros((6, 1, 2))
    rob = np.tile([-0.9, 0.0], (6, 1))
    for v0, front in (((-1.0, 0.0), 100.0), ((1.0, 0.0), 0.0), ((0.01, 0.0), 100.0), ((0.05, 0.0), 0.0)):
        hv = np.zeros((6, 1, 2))
        hv[0, 0] = v0
        m = episode_metrics(rob, hum, human_vel=hv)
        assert m["SC_0.45_front"] == front, v0
        assert m["SC_0.45_front"] + m["SC_0.45_back"] == 100.0


def test_abeam_counts_as_back_and_threshold_intrusions_are_split():
    # robot exactly abeam of a walking human (u . h == 0) is "back" (docs/metrics.md)
    hum = _walker(steps=8)
    m = episode_metrics(hum + [0.0, 0.9], hum[:, None])
    assert (m["SC_0.45_front"], m["SC_0.45_back"]) == (0.0, 100.0)
    # a pass at exactly 0.45 m clearance is an intrusion for the front/back split too
    r = straight(-5, 5)
    m = episode_metrics(r, np.tile([[0.0, 1.05]], (len(r), 1, 1)))
    assert (m["SC_0.45_front"], m["SC_0.45_back"]) == (100.0, 0.0)


def test_front_back_split_ignores_non_intrusions():
    # 20 steps 1.0 m behind a walking human (no intrusion), then 20 steps 0.3 m ahead of it
    hum = _walker(steps=40)
    rob = hum.copy()
    rob[:21, 0] -= 1.6
    rob[21:, 0] += 0.9
    m = episode_metrics(rob, hum[:, None])
    assert m["SC_0.45"] == 50.0
    assert (m["SC_0.45_front"], m["SC_0.45_back"]) == (100.0, 0.0)


def test_aggregate_counts_and_non_numeric_values():
    nan = float("nan")
    base = {k: nan for k in METRIC_KEYS[1:]}
    eps = [
        {**base, "outcome": "collision", "TL": 1.0},
        {**base, "outcome": "timeout", "TL": 2.0},
        {**base, "outcome": "timeout", "TL": None},
        {**base, "outcome": "success", "TL": ""},
        {**base, "outcome": "success", "TL": "x", "MD": 0.5},
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no mean of an empty list
        a = aggregate(eps)
        al = aggregate(eps, success_only=False)
    assert (a["n_episodes"], a["n_success"], a["n_collision"], a["n_timeout"]) == (5, 2, 1, 2)
    assert math.isnan(a["TL"]) and a["n_TL"] == 0 and a["MD"] == 0.5
    assert al["TL"] == 1.5 and al["n_TL"] == 2


# ----------------------------------------------------------------------------------------------
# collision anatomy: hand-computed last steps
# ----------------------------------------------------------------------------------------------


def test_head_on_collision_anatomy():
    # robot (0,0) -> (0.25,0) at 1 m/s, heading 0; human (0.9,0) -> (0.775,0) at 0.5 m/s:
    # centres 0.525 m apart at the end < 0.6, straight ahead, the robot closing twice as fast
    robot = [[-0.25, 0.0], [0.0, 0.0], [0.25, 0.0]]
    human = [[[1.025, 0.0]], [[0.9, 0.0]], [[0.775, 0.0]]]
    det = [[True], [False], [True]]
    a = collision_anatomy(robot, human, [0.0, 0.0, 0.0], det)
    assert a["human"] == 0 and a["sector"] == "front"
    assert a["bearing"] == pytest.approx(0.0, abs=1e-12)
    assert a["robot_closing"] == pytest.approx(1.0) and a["human_closing"] == pytest.approx(0.5)
    assert a["robot_speed"] == pytest.approx(1.0) and a["turn"] == 0.0
    assert a["detected"] is False  # the observation at T-1 (index 1), not at T


def test_bearing_is_taken_from_the_last_steps_motion_and_the_swerve_is_measured():
    # the robot moved along +x (heading 0 at T-1), then swerves left onto +y in the last step
    # (heading pi/2 at T) and drives into a human standing ahead of that motion: front, turn +90;
    # in the old heading frame the human was abeam (+90)
    robot = [[-0.25, 0.0], [0.0, 0.0], [0.0, 0.25]]
    human = [[[0.0, 0.7]]] * 3
    a = collision_anatomy(robot, human, [0.0, 0.0, math.pi / 2])
    assert a["sector"] == "front" and a["bearing"] == pytest.approx(0.0, abs=1e-12)
    assert a["turn"] == pytest.approx(90.0)
    assert a["robot_closing"] == pytest.approx(1.0) and a["human_closing"] == 0.0
    # a reversal to the right wraps into (-180, 180]: heading 3 rad -> -3 rad is a turn of
    # 2 pi - 6 rad to the left, not -6 rad
    b = collision_anatomy(robot, human, [0.0, 3.0, -3.0])
    assert b["turn"] == pytest.approx(math.degrees(2 * math.pi - 6.0))
    c = collision_anatomy(robot, human, [0.0, -3.0, 3.0])
    assert c["turn"] == pytest.approx(-math.degrees(2 * math.pi - 6.0))


def test_struck_from_behind_while_standing():
    # robot stands at the origin facing +y; a human walks up its back along +y at 1 m/s
    robot = [[0.0, 0.0], [0.0, 0.0]]
    human = [[[0.0, -0.7]], [[0.0, -0.45]]]
    a = collision_anatomy(robot, human, [math.pi / 2, math.pi / 2], [[True], [True]])
    assert a["sector"] == "back" and a["bearing"] == pytest.approx(180.0)
    assert a["robot_closing"] == pytest.approx(0.0, abs=1e-12)
    assert a["human_closing"] == pytest.approx(1.0)
    assert a["robot_speed"] == 0.0
    assert a["detected"] is True


def test_bearing_sign_and_side_sector():
    # heading 0, human on the left (+y) stepping in sideways: +90 degrees; on the right: -90
    robot = [[0.0, 0.0], [0.0, 0.0]]
    left = collision_anatomy(robot, [[[0.0, 0.7]], [[0.0, 0.5]]], [0.0, 0.0])
    right = collision_anatomy(robot, [[[0.0, -0.7]], [[0.0, -0.5]]], [0.0, 0.0])
    assert left["bearing"] == pytest.approx(90.0) and left["sector"] == "side"
    assert right["bearing"] == pytest.approx(-90.0) and right["sector"] == "side"
    assert math.isnan(left["detected"])  # no sensing given
    # 45 degrees exactly is still front, 135 still side
    r = 0.7 / math.sqrt(2.0)
    edge = collision_anatomy(robot, [[[r, r]], [[0.4, 0.4]]], [0.0, 0.0])
    assert edge["bearing"] == pytest.approx(45.0) and edge["sector"] == "front"
    edge = collision_anatomy(robot, [[[-r, r]], [[-0.4, 0.4]]], [0.0, 0.0])
    assert edge["bearing"] == pytest.approx(135.0) and edge["sector"] == "side"


def test_contact_swept_along_the_step_picks_the_human_touched():
    # human 0 crosses in front of the standing robot within the step: 0.5 m at mid-step (< 0.6),
    # 0.86 m at both ends; human 1 stands 0.65 m away (closer at the end, never touching)
    robot = [[0.0, 0.0], [0.0, 0.0]]
    human = [[[-0.7, 0.5], [0.65, 0.0]], [[0.7, 0.5], [0.65, 0.0]]]
    a = collision_anatomy(robot, human, [0.0, 0.0])
    assert a["human"] == 0
    assert a["bearing"] == pytest.approx(math.degrees(math.atan2(0.5, -0.7)))
    assert a["sector"] == "back"
    # its closing speed along the line at T-1: velocity (5.6, 0) m/s onto the unit vector
    # human -> robot (0.7, -0.5) / |.|
    assert a["human_closing"] == pytest.approx(5.6 * 0.7 / math.hypot(0.7, 0.5))


def test_collision_without_a_human_and_validation():
    robot = [[0.0, 0.0], [0.25, 0.0]]
    a = collision_anatomy(robot, [[[3.0, 0.0]], [[3.0, 0.0]]], [0.0, 0.0])
    assert a["human"] == -1 and a["sector"] == "other" and math.isnan(a["bearing"])
    assert a["robot_speed"] == pytest.approx(1.0)
    assert collision_anatomy(robot, None, [0.0, 0.0])["human"] == -1
    with pytest.raises(ValueError, match="robot_theta"):
        collision_anatomy(robot, None, [0.0])
    with pytest.raises(ValueError, match="at least one step"):
        collision_anatomy([[0.0, 0.0]], None, [0.0])
    with pytest.raises(ValueError, match="detected"):
        collision_anatomy(robot, [[[0.5, 0.0]], [[0.5, 0.0]]], [0.0, 0.0], [[True, False]])


def test_summarise_collisions_shares_and_means():
    def c(human, sector, det, rc, hc, sp, turn=0.0):
        keys = ("human", "sector", "detected", "robot_closing", "human_closing", "robot_speed", "turn")
        return dict(zip(keys, (human, sector, det, rc, hc, sp, turn)))

    nan = float("nan")
    s = summarise_collisions(
        [
            c(0, "front", True, 1.0, 0.5, 1.0, -120.0),
            c(2, "back", False, 0.0, 1.0, 0.0, 45.0),
            c(1, "front", True, 0.2, 0.8, 0.4, 15.0),
            c(-1, "other", nan, nan, nan, 0.9, 170.0),
        ]
    )
    assert s["n"] == 4 and s["with_human"] == 0.75
    assert s["detected"] == pytest.approx(2 / 3)
    assert s["front"] == pytest.approx(2 / 3) and s["back"] == pytest.approx(1 / 3) and s["side"] == 0.0
    assert s["robot_closing"] == pytest.approx(0.4) and s["human_closing"] == pytest.approx(2.3 / 3)
    assert s["robot_led"] == pytest.approx(1 / 3)
    assert s["robot_speed"] == pytest.approx(1.4 / 3)
    assert s["turn"] == pytest.approx(60.0) and s["swerved"] == pytest.approx(1 / 3)  # 45 is not > 45
    # a tie is not robot-led
    assert summarise_collisions([c(0, "front", True, 0.5, 0.5, 0.5)])["robot_led"] == 0.0
    empty = summarise_collisions([])
    assert empty["n"] == 0 and math.isnan(empty["front"]) and math.isnan(empty["with_human"])


def _eps(outcomes, md, robot=0):
    return [
        {"episode": i, "robot": robot, "outcome": o, "MD": m} for i, (o, m) in enumerate(zip(outcomes, md))
    ]


def _bootstrap_reference(d, n_boot, level, seed):
    """The percentile bootstrap of a mean difference written out loop by loop (float64)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(d), size=(n_boot, len(d)))
    means = [sum(d[j] for j in row) / len(d) for row in idx]
    return float(np.quantile(means, (1 - level) / 2)), float(np.quantile(means, (1 + level) / 2))


def test_paired_bootstrap_differences_and_intervals_by_hand():
    from multiprox.eval.metrics import paired_bootstrap

    S, C = "success", "collision"
    # 4 episodes: the model fails episode 3; MD over the common successes {0, 1, 2}
    ref = _eps([S, S, S, S], [0.2, 0.4, 0.6, 0.8])
    mod = _eps([S, S, S, C], [0.3, 0.4, 0.9, 0.0])
    b = paired_bootstrap(ref, mod, keys=("MD",), n_boot=500, seed=3)
    assert b["SR"]["n"] == 4 and b["SR"]["delta"] == pytest.approx(-0.25)
    assert b["MD"]["n"] == 3 and b["MD"]["delta"] == pytest.approx((0.1 + 0.0 + 0.3) / 3)
    # the same draws as the loop-by-loop reference: one generator, SR drawn first, then MD
    rng_sr = _bootstrap_reference([0.0, 0.0, 0.0, -1.0], 500, 0.95, 3)
    assert (b["SR"]["lo"], b["SR"]["hi"]) == pytest.approx(rng_sr)
    rng = np.random.default_rng(3)
    rng.integers(0, 4, size=(500, 4))  # the SR draw
    idx = rng.integers(0, 3, size=(500, 3))
    d = np.array([0.1, 0.0, 0.3])
    assert (b["MD"]["lo"], b["MD"]["hi"]) == pytest.approx(tuple(np.quantile(d[idx].mean(1), (0.025, 0.975))))
    assert 0.0 <= b["MD"]["lo"] < b["MD"]["hi"] <= 0.3 + 1e-12  # within the range of the differences
    # a constant shift has a zero-width interval at the shift; identical runs give 0 [0, 0]
    c = paired_bootstrap(ref, _eps([S] * 4, [0.3, 0.5, 0.7, 0.9]), keys=("MD",), n_boot=200)
    assert (c["MD"]["delta"], c["MD"]["lo"], c["MD"]["hi"]) == pytest.approx((0.1, 0.1, 0.1))
    z = paired_bootstrap(ref, ref, keys=("MD",), n_boot=200)
    assert (z["SR"]["lo"], z["SR"]["hi"], z["MD"]["lo"], z["MD"]["hi"]) == (0.0, 0.0, 0.0, 0.0)


def test_paired_bootstrap_resolves_a_real_difference_and_not_noise():
    from multiprox.eval.metrics import paired_bootstrap

    rng = np.random.default_rng(0)
    n = 400
    base_md = rng.uniform(0.2, 0.6, n)
    noise = rng.normal(0.0, 0.1, n)
    ref = _eps(["success"] * n, base_md)
    shifted = paired_bootstrap(ref, _eps(["success"] * n, base_md + 0.05 + noise), keys=("MD",))
    assert shifted["MD"]["lo"] > 0.0 and shifted["MD"]["lo"] < 0.05 < shifted["MD"]["hi"]
    null = paired_bootstrap(ref, _eps(["success"] * n, base_md + noise), keys=("MD",))
    assert null["MD"]["lo"] < 0.0 < null["MD"]["hi"]
    # SR: 90 % against 70 % success on 400 paired episodes is resolved
    out = np.where(rng.uniform(size=n) < 0.7, "success", "collision")
    better = np.where(rng.uniform(size=n) < 0.9, "success", "collision")
    sr = paired_bootstrap(_eps(out, base_md), _eps(better, base_md), keys=())["SR"]
    assert sr["lo"] > 0.0 and sr["delta"] == pytest.approx(
        np.mean(better == "success") - np.mean(out == "success")
    )


def test_paired_bootstrap_pairs_robots_skips_missing_values_and_refuses_bad_input():
    from multiprox.eval.metrics import paired_bootstrap

    S = "success"
    ref = _eps([S, S], [0.2, 0.4]) + _eps([S, S], [1.0, 1.0], robot=1)
    mod = _eps([S, S], [0.2, 0.4]) + _eps([S, S], [1.5, None], robot=1)  # a stored NaN is null
    b = paired_bootstrap(ref, list(reversed(mod)), keys=("MD", "TTC"), n_boot=100)
    assert b["SR"]["n"] == 4 and b["MD"]["n"] == 3 and b["MD"]["delta"] == pytest.approx(0.5 / 3)
    assert b["TTC"]["n"] == 0 and math.isnan(b["TTC"]["delta"])  # no episode has the key
    with pytest.raises(ValueError, match="same episode set"):
        paired_bootstrap(ref, mod[:3])
    with pytest.raises(ValueError, match="level"):
        paired_bootstrap(ref, mod, level=1.0)
    with pytest.raises(ValueError, match="n_boot"):
        paired_bootstrap(ref, mod, n_boot=0)
