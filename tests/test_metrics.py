import math

import numpy as np
import pytest

from multiprox.eval.metrics import (
    METRIC_KEYS,
    aggregate,
    episode_metrics,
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
