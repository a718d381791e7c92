"""Reference trajectories: corrected heading and turn rate, continuity, config errors, ROS parameters."""

import math

import numpy as np
import pytest

from cmas_leader.trajectories import Circle, Lemniscate, WaypointPath, reference_from_config, reference_from_parameters

SQUARE_ISH = [[0.0, 0.0], [3.0, 0.0], [3.5, 2.0], [0.0, 3.0]]


def finite_difference_residuals(trajectory, ts):
    """Max |numerical derivative - model| for x' = v cos phi, y' = v sin phi, phi' = omega."""
    ref = trajectory.sample_many(ts)
    dt = ts[1] - ts[0]
    inner = slice(1, -1)
    dx = np.gradient(ref.x, dt)[inner]
    dy = np.gradient(ref.y, dt)[inner]
    dphi = np.gradient(ref.phi, dt)[inner]
    return (
        np.max(np.abs(dx - (ref.v * np.cos(ref.phi))[inner])),
        np.max(np.abs(dy - (ref.v * np.sin(ref.phi))[inner])),
        np.max(np.abs(dphi - ref.omega[inner])),
    )


@pytest.mark.parametrize("direction", [1, -1])
def test_circle_turn_rate_is_speed_over_radius_with_direction_sign(direction):
    circle = Circle(center=(1.0, -2.0), radius=3.0, speed=0.4, direction=direction, start_phase=0.7)
    ref = circle.sample_many(np.linspace(0.0, 100.0, 501))
    np.testing.assert_allclose(ref.omega, direction * 0.4 / 3.0, rtol=1e-12)
    np.testing.assert_allclose(ref.v, 0.4, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(ref.x - 1.0, ref.y + 2.0), 3.0, rtol=1e-12)


def test_paper_circle_starts_at_2_0_heading_north_and_laps_in_62_83_s():
    circle = Circle()
    start = circle.sample(0.0)
    assert (start.x, start.y) == pytest.approx((2.0, 0.0))
    assert start.phi == pytest.approx(math.pi / 2)
    assert circle.period == pytest.approx(2 * math.pi * 2.0 / 0.2)
    after_lap = circle.sample(circle.period)
    assert after_lap.phi == pytest.approx(start.phi + 2 * math.pi)


@pytest.mark.parametrize(
    "trajectory",
    [
        Circle(),
        Circle(direction=-1, start_phase=2.0),
        Lemniscate(width=4.0, height=2.0, period=40.0),
        Lemniscate(center=(1.0, 1.0), width=3.0, height=3.0, period=30.0, direction=-1, start_phase=1.0),
        WaypointPath(SQUARE_ISH, speed=0.25, closed=True),
    ],
    ids=repr,
)
def test_numerical_derivatives_match_speed_heading_and_turn_rate(trajectory):
    ts = np.linspace(-10.0, 130.0, 70001)
    ex, ey, ephi = finite_difference_residuals(trajectory, ts)
    assert ex < 1e-6 and ey < 1e-6
    assert ephi < 1e-4


@pytest.mark.parametrize(
    "trajectory",
    [
        Circle(),
        Circle(direction=-1),
        Lemniscate(period=20.0),
        WaypointPath(SQUARE_ISH, closed=True),
        WaypointPath(SQUARE_ISH, closed=False),
    ],
    ids=repr,
)
def test_heading_is_continuous_and_single_samples_agree_with_vectorised(trajectory):
    ts = np.linspace(-50.0, 250.0, 30001)
    ref = trajectory.sample_many(ts)
    assert np.max(np.abs(np.diff(ref.phi))) < 0.05
    assert np.all(ref.v >= 0.0)
    for k in (0, 777, 15000, 29999):
        single = trajectory.sample(ts[k])
        assert single.phi == pytest.approx(ref.phi[k], abs=1e-12)
        assert single.omega == pytest.approx(ref.omega[k], abs=1e-12)


def test_lemniscate_heading_winds_back_each_period_and_crosses_its_centre():
    figure8 = Lemniscate(center=(0.5, -0.5), width=4.0, height=2.0, period=40.0)
    one_lap = figure8.sample_many(np.array([0.0, 20.0, 40.0, 80.0]))
    np.testing.assert_allclose(one_lap.x, 0.5, atol=1e-12)
    np.testing.assert_allclose(one_lap.y, -0.5, atol=1e-12)
    # a figure-eight has turning number 0: same heading after every full figure
    assert one_lap.phi[2] == pytest.approx(one_lap.phi[0])
    assert one_lap.phi[3] == pytest.approx(one_lap.phi[0])


def test_closed_waypoint_path_interpolates_waypoints_at_nearly_constant_speed():
    path = WaypointPath(SQUARE_ISH, speed=0.25, closed=True)
    ref = path.sample_many(np.linspace(0.0, path.period, 50001))  # 0.24 mm apart
    np.testing.assert_allclose(ref.v, 0.25, rtol=1e-4)
    assert path.period == pytest.approx(path.length / 0.25)
    dist = np.hypot(ref.x[:, None] - np.array(SQUARE_ISH)[:, 0], ref.y[:, None] - np.array(SQUARE_ISH)[:, 1])
    assert np.max(np.min(dist, axis=0)) < 2e-4  # passes through every waypoint
    again = path.sample(path.period + 3.0)
    first = path.sample(3.0)
    assert (again.x, again.y) == pytest.approx((first.x, first.y), abs=1e-9)
    assert again.phi == pytest.approx(first.phi + 2 * math.pi)  # ccw loop: one turn per lap


def test_open_waypoint_path_is_at_rest_outside_its_duration():
    path = WaypointPath(SQUARE_ISH, speed=0.2, closed=False)
    before, after = path.sample(-1.0), path.sample(path.duration + 5.0)
    assert (before.x, before.y, before.v, before.omega) == pytest.approx((0, 0, 0, 0))
    assert (after.x, after.y, after.v, after.omega) == pytest.approx((0, 3, 0, 0), abs=1e-9)
    end = path.sample(path.duration)
    assert after.phi == pytest.approx(end.phi)
    ts = np.linspace(0.0, path.duration, 20001)
    ex, ey, ephi = finite_difference_residuals(path, ts)
    assert ex < 1e-6 and ey < 1e-6 and ephi < 1e-4


def test_config_builds_each_type():
    circle = reference_from_config(
        {"type": "circle", "center": [0, 0], "radius": 2, "speed": 0.2, "direction": 1, "start_phase": 0}
    )
    assert isinstance(circle, Circle) and circle.radius == 2.0
    assert isinstance(reference_from_config({"type": "lemniscate", "period": 50}), Lemniscate)
    path = reference_from_config({"type": "waypoints", "waypoints": SQUARE_ISH, "closed": False})
    assert isinstance(path, WaypointPath) and not path.closed


@pytest.mark.parametrize(
    "config, message",
    [
        ({"type": "circle", "radius": -1}, "reference.radius: expected a positive number, got -1"),
        ({"type": "circle", "radius": True}, "reference.radius: expected a positive number"),
        ({"type": "circle", "speed": 0}, "reference.speed: expected a positive number, got 0"),
        (
            {"type": "circle", "radus": 2},
            "reference.radus: unknown key (did you mean 'radius'?); allowed: type, center",
        ),
        ({"type": "circle", "direction": 2}, "reference.direction: expected +1"),
        ({"type": "circle", "center": [0, 0, 0]}, "reference.center: expected a point"),
        ({"type": "circle", "start_phase": "north"}, "reference.start_phase: expected a finite"),
        ({"type": "spiral"}, "reference.type: expected one of"),
        ({"radius": 2}, "reference.type: expected one of"),
        ({"type": "lemniscate", "period": float("nan")}, "reference.period: expected a positive"),
        ({"type": "waypoints"}, "reference.waypoints: missing"),
        ({"type": "waypoints", "waypoints": [[0, 0], [0, 0], [1, 1]]}, "reference.waypoints: points 0 and 1 coincide"),
        ({"type": "waypoints", "waypoints": [[0, 0], [1, 1]]}, "reference.waypoints: a closed path needs at least 3"),
        (
            {"type": "waypoints", "waypoints": [[0, 0], [1, 1]], "closed": "yes"},
            "reference.closed: expected true or false",
        ),
    ],
)
def test_bad_config_names_the_field(config, message):
    with pytest.raises(ValueError) as caught:
        reference_from_config(config)
    assert message in str(caught.value)


def test_config_must_be_a_mapping():
    with pytest.raises(ValueError, match="reference: expected a mapping"):
        reference_from_config([1, 2])


def test_reference_from_flat_ros_parameters():
    path = reference_from_parameters(
        {"type": "waypoints", "waypoints": [0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 0.0, 2.0], "speed": 0.2}
    )
    assert path.sample(0.0).v == pytest.approx(0.2, rel=0.2)
    with pytest.raises(ValueError, match="reference.radius"):
        reference_from_parameters({"type": "circle", "radius": -1.0})
