"""The simulator's range sensor and contact count (cmas_sim.sensing), ROS-free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cmas_sim.sensing import ContactMonitor, RangeSensor


def test_a_robot_senses_the_others_within_range_not_itself_nor_the_far_ones():
    sensor = RangeSensor(3, sensing_range=1.0, period=0.02)
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [3.0, 0.0, 2.0]])
    readings = sensor.read(0.0, poses)
    assert readings[0].index.tolist() == [1]
    assert (
        readings[0].x.tolist() == [0.5] and readings[0].heading.tolist() == [1.0] and readings[0].age.tolist() == [0.0]
    )
    assert readings[1].index.tolist() == [0]
    assert readings[2].index.tolist() == []


def test_a_delayed_sensor_reports_the_poses_of_that_long_ago_with_their_age():
    sensor = RangeSensor(2, sensing_range=10.0, period=0.02, delay=0.04)
    for k in range(5):
        readings = sensor.read(0.02 * k, np.array([[0.0, 0.0, 0.0], [0.1 * k, 0.0, 0.0]]))
        if k < 2:
            assert readings[0].index.tolist() == []  # nothing sensed yet: the first reading is 0.04 s old
        else:
            assert readings[0].x == pytest.approx([0.1 * (k - 2)])
            assert readings[0].age == pytest.approx([0.04])


def test_a_lossy_sensor_reports_the_last_reading_again_older_and_is_seeded():
    def ages(seed):
        sensor = RangeSensor(2, sensing_range=10.0, period=0.02, loss=0.5, seed=seed)
        return [sensor.read(0.02 * k, np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]))[0].age.tolist() for k in range(200)]

    seen = [a[0] for a in ages(3) if a]
    assert ages(3) == ages(3) and ages(3) != ages(4)
    assert 0 in [round(a, 9) for a in seen] and max(seen) >= 0.04  # fresh and older readings both occur
    assert all(round(a / 0.02, 6).is_integer() for a in seen)


def test_a_delay_that_is_not_a_whole_number_of_periods_is_refused():
    with pytest.raises(ValueError, match="whole number of control periods"):
        RangeSensor(2, 1.0, 0.02, delay=0.03)


def test_contacts_count_each_episode_once_and_keep_the_closest_approach():
    monitor = ContactMonitor(3, footprint=0.2, obstacles=[(5.0, 0.0, 0.5)])
    gaps = [1.0, 0.5, 0.15, 0.1, 0.3, 0.15, 0.6]  # two contacts (0.15, 0.1) and (0.15)
    for k, gap in enumerate(gaps):
        monitor.update(0.1 * k, np.array([[0.0, 0.0, 0.0], [gap, 0.0, 0.0], [0.0, 3.0, 0.0]]))
    d = monitor.as_dict(["a", "b", "c"])
    assert d["collisions"] == 2 and d["contact_steps"] == 3
    assert d["min_distance"] == pytest.approx(0.1) and d["min_distance_time"] == pytest.approx(0.3)
    assert d["min_distance_pair"] == ["a", "b"]
    assert d["obstacle_collisions"] == 0 and d["min_obstacle_clearance"] == pytest.approx(5.0 - 1.0 - 0.5 - 0.1)
    monitor.update(1.0, np.array([[4.6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 3.0, 0.0]]))
    assert monitor.as_dict(["a", "b", "c"])["obstacle_collisions"] == 1
    assert math.isfinite(monitor.min_obstacle_clearance) and monitor.min_obstacle_clearance < 0


def test_robots_of_different_footprints_touch_at_the_sum_of_their_radii_and_the_closest_bodies_are_kept():
    """a (0.4 m across) and b (0.2 m) touch below 0.3 m between centres; b and c (0.2 m) below 0.2 m."""
    monitor = ContactMonitor(3, footprint=[0.4, 0.2, 0.2], obstacles=[(5.0, 0.0, 0.5)])
    monitor.update(0.0, np.array([[0.0, 0.0, 0.0], [0.25, 0.0, 0.0], [0.25, 3.0, 0.0]]))  # a-b: 0.25 < 0.3
    monitor.update(0.1, np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.6, 0.25, 0.0]]))  # b-c: 0.25 > 0.2
    d = monitor.as_dict(["a", "b", "c"])
    assert d["collisions"] == 1 and d["contact_steps"] == 1 and d["footprint"] == [0.4, 0.2, 0.2]
    assert d["min_gap"] == pytest.approx(-0.05) and d["min_gap_pair"] == ["a", "b"] and d["min_gap_time"] == 0.0
    assert d["min_obstacle_clearance"] == pytest.approx(5.0 - 0.6 - 0.5 - 0.1)  # b at x = 0.6, its radius 0.1
    alike = ContactMonitor(3, footprint=0.2).as_dict(["a", "b", "c"])
    assert "min_gap" not in alike  # a team all alike: no second account
