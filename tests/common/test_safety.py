"""The safety filter (cmas_common.safety): the QP against clarabel, the limits as constraints, and
robots driven at each other, at an obstacle and at a wall, with fresh and with late, lossy news."""

import math

import clarabel
import numpy as np
import pytest
from scipy import sparse

from cmas_common.actuators import ActuatorLimits
from cmas_common.planar_qp import closest_point, least_violation
from cmas_common.safety import DeadlockBreaker, SafetyFilter, circulation

BURGER = ActuatorLimits(0.22, 2.84)
FOOTPRINT = 0.178
T = 0.02


def arc_step(poses, v, omega, dt):
    """The unicycle after dt at held (v, omega): the exact arc (tests/common may not import cmas_sim)."""
    poses = np.array(poses, dtype=float)
    flat = poses.reshape(-1, 3)
    v = np.broadcast_to(np.asarray(v, dtype=float), len(flat))
    omega = np.broadcast_to(np.asarray(omega, dtype=float), len(flat))
    half = 0.5 * omega * dt
    chord = v * dt * np.sinc(half / np.pi)
    heading = flat[:, 2] + half
    out = np.column_stack(
        [flat[:, 0] + chord * np.cos(heading), flat[:, 1] + chord * np.sin(heading), flat[:, 2] + 2 * half]
    )
    return out.reshape(poses.shape)


def burger_filter(**kwargs) -> SafetyFilter:
    return SafetyFilter(BURGER, 0.3, **kwargs)


# -- the nominal command ------------------------------------------------------------------------


def test_nothing_near_leaves_the_command_unchanged_bit_for_bit():
    f = burger_filter(obstacles=[(10.0, 10.0, 0.5)], arena=(-20, 20, -20, 20))
    v, omega = 0.1234567890123, -1.23456789
    far = np.array([[5.0, 0.0], [0.0, -4.0]])
    result = f.filter((0.0, 0.0, 0.3), v, omega, far, [0.0, 1.0], [0.1, 0.5])
    assert result.v is v and result.omega is omega
    assert not result.changed and result.active == () and result.change == 0.0 and not result.infeasible
    bare = f.filter((0.0, 0.0, 0.3), v, omega)
    assert bare.v is v and bare.omega is omega and bare.constraints == 0


def test_a_command_outside_the_limits_is_brought_inside():
    f = burger_filter()
    result = f.filter((0.0, 0.0, 0.0), 0.5, -4.0)
    assert (result.v, result.omega) == (0.22, -2.84)
    assert result.changed and set(result.active) == {"v_max", "omega_min"}
    no_reverse = burger_filter(allow_reverse=False).filter((0.0, 0.0, 0.0), -0.1, 0.0)
    assert no_reverse.v == 0.0 and no_reverse.active == ("v_min",)


def test_a_neighbour_ahead_slows_the_robot_and_names_the_constraint():
    f = burger_filter()
    result = f.filter((0.0, 0.0, 0.0), 0.22, 0.0, [[0.55, 0.0]], [math.pi], [0.0])
    assert result.changed and result.v < 0.22 and "robot 0" in result.active
    assert abs(result.v) <= 0.22 + 1e-12 and abs(result.omega) <= 2.84 + 1e-12


def test_the_margin_grows_with_age_period_and_localization_error():
    base = burger_filter().pair_radius(0.0)
    rho = math.hypot(0.05, 0.05)  # the point's distance from the axle's centre (look_ahead, look_aside)
    s = math.hypot(0.22, rho * 2.84)
    assert base > 0.3 + 2 * rho + 2 * s * T
    assert burger_filter().pair_radius(0.2) == pytest.approx(base + 0.2 * s)
    assert burger_filter(localization_error=0.02).pair_radius(0.0) == pytest.approx(base + 0.04)
    slow = SafetyFilter(BURGER, 0.3, period=0.1, barrier_gain=1.0).pair_radius(0.0)
    assert slow == pytest.approx(0.3 + 2 * rho + 2 * s * 0.1 + 2 * 2.84 * s * 0.1**2 / 2)
    unknown = burger_filter().pair_radius(0.2, heading_known=False)
    assert unknown == pytest.approx(base + rho + 0.22 * 0.2)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"min_distance": 0.0}, "min_distance: expected a positive number"),
        ({"look_ahead": -0.1}, "look_ahead: expected a positive number"),
        ({"barrier_gain": 60.0}, "barrier_gain: expected a positive number up to 50 1/s"),
        ({"obstacles": [(1.0, 2.0)]}, r"obstacles\[0\]: expected \(x, y, radius\)"),
        ({"obstacles": [(1.0, 2.0, -1.0)]}, r"obstacles\[0\].radius: expected a positive number"),
        ({"arena": (1.0, 0.0, 0.0, 1.0)}, "arena: expected x_min < x_max"),
        ({"weights": (1.0, 0.0)}, r"weights\[1\]: expected a positive number"),
        ({"responsibility": 0.0}, "responsibility"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, message):
    settings = {"min_distance": 0.3} | kwargs
    with pytest.raises(ValueError, match=message):
        SafetyFilter(BURGER, **settings)


def test_limits_without_a_bound_are_refused():
    with pytest.raises(ValueError, match="limits.omega_max: the safety filter needs a finite bound"):
        SafetyFilter(ActuatorLimits(0.22, None), 0.3)


# -- the QP against clarabel --------------------------------------------------------------------


def clarabel_qp(A, b, z0):
    """min |z - z0|^2 s.t. A z <= b with clarabel; None if it is not solved."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    P = sparse.csc_matrix(2.0 * np.eye(2))
    solver = clarabel.DefaultSolver(
        P, -2.0 * z0, sparse.csc_matrix(A), b, [clarabel.NonnegativeConeT(len(b))], settings
    )
    solution = solver.solve()
    if "Infeasible" in str(solution.status):
        return None
    return np.array(solution.x)


def random_polygon(rng):
    m = int(rng.integers(3, 20))
    angles = rng.uniform(0, 2 * np.pi, m)
    A = np.column_stack([np.cos(angles), np.sin(angles)])
    b = rng.uniform(-0.3, 1.0, m)
    return A, b


def test_the_projection_equals_clarabel_on_random_polygons():
    rng = np.random.default_rng(22)
    solved = empty = 0
    for _ in range(400):
        A, b = random_polygon(rng)
        z0 = rng.uniform(-2.0, 2.0, 2)
        ours = closest_point(A, b, z0)
        theirs = clarabel_qp(A, b, z0)
        if ours is None:
            empty += 1
            assert theirs is None or np.max(A @ theirs - b) > 1e-7
            continue
        solved += 1
        assert theirs is not None
        np.testing.assert_allclose(ours, theirs, atol=1e-6)
    assert solved > 150 and empty > 20


def test_the_filter_equals_clarabel_on_random_scenes():
    """The whole filter (rows, weights, box) against clarabel's QP in (v, omega) on the same rows."""
    rng = np.random.default_rng(7)
    f = burger_filter(obstacles=[(0.9, 0.4, 0.2)], arena=(-2.0, 2.0, -2.0, 2.0))
    changed = 0
    for _ in range(300):
        pose = np.array([*rng.uniform(-0.8, 0.8, 2), rng.uniform(-np.pi, np.pi)])
        k = int(rng.integers(1, 11))
        angles = rng.uniform(0, 2 * np.pi, k)
        ranges = rng.uniform(0.46, 1.2, k)
        positions = pose[:2] + np.column_stack([ranges * np.cos(angles), ranges * np.sin(angles)])
        headings = rng.uniform(-np.pi, np.pi, k)
        ages = rng.uniform(0.0, 0.05, k)
        v0, w0 = rng.uniform(-0.3, 0.3), rng.uniform(-3.5, 3.5)
        result = f.filter(pose, v0, w0, positions, headings, ages)
        A, b, _ = f._rows(pose, positions, headings, ages, None, None, None)
        W = np.diag(f.weights)
        box = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
        A_all = np.vstack([box, A])
        b_all = np.concatenate([[0.22, 0.22, 2.84, 2.84], b])
        z = clarabel_qp(A_all @ np.linalg.inv(W), b_all, W @ [v0, w0])
        if result.infeasible:
            assert z is None or np.max(A_all @ np.linalg.solve(W, z) - b_all) > 1e-7
            continue
        assert z is not None
        np.testing.assert_allclose([result.v, result.omega], np.linalg.solve(W, z), atol=1e-6)
        changed += result.changed
    assert changed > 100


def test_infeasible_gives_the_least_violating_command_and_says_so():
    f = burger_filter()
    # two neighbours well inside the margin on either side, closing on the robot
    result = f.filter((0.0, 0.0, 0.0), 0.22, 0.0, [[0.35, 0.0], [-0.35, 0.0]], [math.pi, 0.0], [0.0, 0.0])
    assert result.infeasible and result.slack > 0
    assert abs(result.v) <= 0.22 + 1e-12 and abs(result.omega) <= 2.84 + 1e-12
    # the slack is the LP optimum: no command in the box does better (checked on a fine grid)
    A, b, _ = f._rows((0.0, 0.0, 0.0), [[0.35, 0.0], [-0.35, 0.0]], [math.pi, 0.0], [0.0, 0.0], None, None, None)
    Az = A / np.array(f.weights)
    norms = np.linalg.norm(Az, axis=1)
    vs, ws = np.meshgrid(np.linspace(-0.22, 0.22, 89), np.linspace(-2.84, 2.84, 89))
    grid = np.column_stack([vs.ravel() * f.weights[0], ws.ravel() * f.weights[1]])
    worst = np.max((grid @ (Az / norms[:, None]).T) - b / norms, axis=1)
    assert result.slack <= worst.min() + 1e-9


def test_least_violation_matches_clarabel_lp():
    rng = np.random.default_rng(3)
    box_A = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    box_b = np.array([0.22, 0.22, 0.284, 0.284])
    for _ in range(50):
        A, b = random_polygon(rng)
        b = b - 1.0  # mostly infeasible
        t, z = least_violation(box_A, box_b, A, b)
        # clarabel on the same LP in (z, t)
        G = np.vstack([np.column_stack([A, -np.ones(len(A))]), np.column_stack([box_A, np.zeros(4)]), [[0, 0, -1.0]]])
        h = np.concatenate([b, box_b, [0.0]])
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solver = clarabel.DefaultSolver(
            sparse.csc_matrix((3, 3)), np.array([0, 0, 1.0]), sparse.csc_matrix(G), h,
            [clarabel.NonnegativeConeT(len(h))], settings,
        )  # fmt: skip
        assert t == pytest.approx(solver.solve().x[2], abs=1e-6)
        assert np.max(A @ z - b) <= t + 1e-9 and np.all(box_A @ z <= box_b + 1e-9)
    # two opposite rows: the least violation is reached along a segment, and the point of it
    # nearest z0 is returned
    opposite, both = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-0.1, -0.1])
    for z0, nearest in (((0.2, 0.1), (0.0, 0.1)), ((0.0, 1.0), (0.0, 0.284)), ((-0.3, -0.5), (0.0, -0.284))):
        t, z = least_violation(box_A, box_b, opposite, both, np.array(z0))
        assert t == pytest.approx(0.1) and z == pytest.approx(nearest)


def clarabel_lp(A, b, box_A, box_b) -> float:
    """min t s.t. A z - t <= b, box_A z <= box_b, t >= 0 with clarabel."""
    G = np.vstack(
        [np.column_stack([A, -np.ones(len(A))]), np.column_stack([box_A, np.zeros(len(box_A))]), [[0, 0, -1.0]]]
    )
    h = np.concatenate([b, box_b, [0.0]])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(
        sparse.csc_matrix((3, 3)), np.array([0, 0, 1.0]), sparse.csc_matrix(G), h,
        [clarabel.NonnegativeConeT(len(h))], settings,
    )  # fmt: skip
    return float(solver.solve().x[2])


def test_the_filter_equals_clarabel_on_infeasible_scenes():
    """Crowded scenes (neighbours inside the margin): the slack is clarabel's LP optimum and the
    command clarabel's QP nearest nominal among the commands that violate by no more."""
    rng = np.random.default_rng(11)
    f = burger_filter(arena=(-2.0, 2.0, -2.0, 2.0))
    box = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    W = np.diag(f.weights)
    box_b = np.array([0.22, 0.22, 2.84, 2.84]) * np.array([1.0, 1.0, 0.1, 0.1])
    infeasible = 0
    for _ in range(200):
        pose = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)])
        k = int(rng.integers(2, 11))
        angles = rng.uniform(0, 2 * np.pi, k)
        positions = pose[:2] + np.column_stack(np.array([np.cos(angles), np.sin(angles)]) * rng.uniform(0.3, 0.6, k))
        headings = rng.uniform(-np.pi, np.pi, k)
        v0, w0 = rng.uniform(-0.3, 0.3), rng.uniform(-3.5, 3.5)
        result = f.filter(pose, v0, w0, positions, headings)
        if not result.infeasible:
            continue
        infeasible += 1
        A, b, _ = f._rows(pose, positions, headings, None, None, None, None)
        Az = A @ np.linalg.inv(W)
        norms = np.linalg.norm(Az, axis=1)
        Az, bz = Az / norms[:, None], b / norms
        t = clarabel_lp(Az, bz, box, box_b)
        assert result.slack == pytest.approx(t, abs=1e-7)
        z = clarabel_qp(np.vstack([box, Az]), np.concatenate([box_b, bz + t + 1e-9]), W @ [v0, w0])
        assert z is not None
        np.testing.assert_allclose(W @ [result.v, result.omega], z, atol=1e-5)  # in the cost's metric
    assert infeasible > 50


# -- robots driven at each other ------------------------------------------------------------------


def go_to(pose, goal, gain=1.0):
    """A nominal go-to-goal command that ignores everyone else (and may exceed the limits)."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    error = math.remainder(math.atan2(dy, dx) - pose[2], 2 * math.pi)
    distance = math.hypot(dx, dy)
    return 0.3 * math.tanh(gain * distance) * max(math.cos(error), 0.0), 3.0 * error


def drive(poses, goals, steps, *, delay_steps=0, loss=0.0, seed=0, safety=True, breaker=False, **filter_kwargs):
    """Every robot filters its go-to-goal command against the others' poses as it last heard them
    (``delay_steps`` periods late, each message lost with probability ``loss``), inside a
    :class:`DeadlockBreaker` if ``breaker``; the true minimum pairwise distance, the final poses
    and the count of infeasible steps."""
    rng = np.random.default_rng(seed)
    poses = np.array(poses, dtype=float)
    n = len(poses)
    filters: list = [burger_filter(**filter_kwargs) for _ in range(n)]
    if breaker:
        filters = [DeadlockBreaker(f) for f in filters]
    history = [poses.copy()]
    heard = np.zeros((n, n), dtype=int)  # the step of the last message i has from j
    min_distance, infeasible = np.inf, 0
    for k in range(steps):
        arrived = k - delay_steps
        if arrived >= 0:
            kept = rng.random((n, n)) >= loss
            heard = np.where(kept, arrived, heard)
        commands = []
        for i in range(n):
            others = [j for j in range(n) if j != i]
            seen = np.array([history[heard[i, j]][j] for j in others])
            ages = np.array([(k - heard[i, j]) * T for j in others])
            v, w = go_to(poses[i], goals[i])
            if not safety:
                commands.append(BURGER.saturate(v, w))
                continue
            error = {"error": math.dist(poses[i, :2], goals[i])} if breaker else {}
            result = filters[i].filter(poses[i], v, w, seen[:, :2], seen[:, 2], ages, **error)
            infeasible += result.infeasible
            commands.append((result.v, result.omega))
        v, w = np.array(commands).T
        poses = arc_step(poses, v, w, T)
        history.append(poses.copy())
        d = np.linalg.norm(poses[:, None, :2] - poses[None, :, :2], axis=2) + np.eye(n) * 1e9
        min_distance = min(min_distance, float(d.min()))
    return min_distance, poses, infeasible


@pytest.mark.parametrize("look_aside", [0.05, 0.0])
def test_two_robots_head_on_stop_or_swerve_and_keep_the_limit(look_aside):
    """Exactly head-on: with the point off the axis both swerve right and pass; on the axis
    (Wang et al.'s point) both only brake and stop (safe, but a deadlock)."""
    start = [(-1.0, 0.0, 0.0), (1.0, 0.0, math.pi)]
    goals = [(1.0, 0.0), (-1.0, 0.0)]
    closest, poses, infeasible = drive(start, goals, 1000, look_aside=look_aside)
    assert 0.3 <= closest and infeasible == 0
    passed = poses[0, 0] > 0.9 and poses[1, 0] < -0.9
    assert passed == (look_aside > 0)


def test_head_on_with_messages_late_and_lost_keeps_the_limit():
    start = [(-1.0, 0.0, 0.0), (1.0, 0.0, math.pi)]
    goals = [(1.0, 0.0), (-1.0, 0.0)]
    for seed in range(3):
        closest, _, _ = drive(start, goals, 600, delay_steps=10, loss=0.3, seed=seed)
        assert closest >= 0.3, f"seed {seed}: {closest:.3f} m"


@pytest.mark.parametrize("with_ages", [True, False])
def test_the_age_margin_is_what_keeps_the_limit_with_late_news(with_ages):
    """Both robots see each other 1.5 s late: told the age, the filter keeps them apart; told the
    news is fresh, the same scene comes closer than the limit (so the margin does the work)."""
    start = [(-1.0, 0.0, 0.0), (1.0, 0.0, math.pi)]
    goals = [(1.0, 0.0), (-1.0, 0.0)]
    poses = np.array(start)
    filters = [burger_filter(barrier_gain=20.0) for _ in range(2)]
    history = [poses.copy()]
    closest = np.inf
    for k in range(500):
        sent = max(0, k - 75)
        seen, ages = history[sent], [(k - sent) * T] if with_ages else None
        commands = [
            filters[i].filter(poses[i], *go_to(poses[i], goals[i]), seen[[1 - i], :2], seen[[1 - i], 2], ages)
            for i in (0, 1)
        ]
        poses = arc_step(poses, [c.v for c in commands], [c.omega for c in commands], T)
        history.append(poses.copy())
        closest = min(closest, float(np.linalg.norm(poses[0, :2] - poses[1, :2])))
    assert (closest >= 0.3) == with_ages, f"{closest:.3f} m"


def test_two_rows_swapping_sides_unfiltered_break_the_limit():
    """Two rows of three, the rows 0.2 m apart sideways: every robot's straight path passes
    0.2 m from an oncoming one, so unfiltered they come closer than the limit. Filtered, none
    does, with the deadlock breaker or without (the right-hand-rule test below, which also
    shows that liveness needs the breaker)."""
    rows = (-0.6, 0.0, 0.6)
    left = [(-1.2, y, 0.0) for y in rows]
    right = [(1.2, y + 0.2, math.pi) for y in rows]
    goals = [(1.2, y) for y in rows] + [(-1.2, y + 0.2) for y in rows]
    closest, _, _ = drive(left + right, goals, 2000, safety=False)
    assert closest < 0.3, f"{closest:.3f} m"


@pytest.mark.parametrize("breaker", [True, False])
def test_robots_aimed_at_an_obstacle_stay_outside_it(breaker):
    """Three robots aimed through an obstacle's centre: never inside it nor closer than the limit;
    the filter alone leaves two stuck in front of it, the deadlock breaker takes all three round."""
    obstacle = (0.0, 0.0, 0.3)
    start = [(-1.5, 0.0, 0.0), (0.0, -1.5, math.pi / 2), (1.2, 1.2, -3 * math.pi / 4)]
    goals = [(1.5, 0.0), (0.0, 1.5), (-1.2, -1.2)]
    history = []
    filters: list = [burger_filter(obstacles=[obstacle], body_radius=FOOTPRINT / 2) for _ in start]
    if breaker:
        filters = [DeadlockBreaker(f) for f in filters]
    poses = np.array(start)
    for _ in range(3000):
        cmds = []
        for i in range(3):
            others = [j for j in range(3) if j != i]
            extra = {"error": math.dist(poses[i, :2], goals[i])} if breaker else {}
            nominal = go_to(poses[i], goals[i])
            cmds.append(filters[i].filter(poses[i], *nominal, poses[others, :2], poses[others, 2], **extra))
        poses = arc_step(poses, [c.v for c in cmds], [c.omega for c in cmds], T)
        history.append(poses.copy())
    path = np.array(history)
    clearance = np.linalg.norm(path[..., :2], axis=2) - obstacle[2]
    assert clearance.min() >= FOOTPRINT / 2
    assert np.linalg.norm(path[:, :, None, :2] - path[:, None, :, :2], axis=3)[:, [0, 0, 1], [1, 2, 2]].min() >= 0.3
    reached = np.linalg.norm(poses[:, :2] - np.array(goals), axis=1) < 0.01
    assert reached.all() == breaker, reached


def test_a_robot_driven_at_the_wall_stays_in_the_arena():
    f = burger_filter(arena=(-1.0, 1.0, -1.0, 1.0), body_radius=FOOTPRINT / 2)
    pose = np.array([0.0, 0.0, 0.3])
    worst = 0.0
    for _ in range(1000):
        result = f.filter(pose, 0.22, 0.0)
        pose = arc_step(pose, result.v, result.omega, T)
        worst = max(worst, abs(pose[0]), abs(pose[1]))
    assert worst <= 1.0 - FOOTPRINT / 2


# -- deadlocks: the right-hand rule -----------------------------------------------------------------


def test_circulation_passes_a_blocker_ahead_on_the_robots_left():
    """A neighbour dead ahead: the rule moves the look-ahead point to the robot's right (-y) at the
    given speed, and gives nothing when the nominal does not push into a barrier."""
    f = burger_filter()
    pose = (0.0, 0.0, 0.0)
    A, b, _ = f._rows(pose, [[0.55, -0.05]], [math.pi], [0.0], None, None, None)
    v, omega = circulation(A, b, (0.22, 0.0), 0.0, f.look_ahead, f.look_aside, 0.1)
    J = np.array([[1.0, f.look_aside], [0.0, f.look_ahead]])  # p' = J u at phi = 0
    velocity = J @ (v, omega)
    assert velocity[1] == pytest.approx(-0.1, abs=0.02) and np.hypot(*velocity) == pytest.approx(0.1)
    assert circulation(A, b, (-0.1, 0.0), 0.0, f.look_ahead, f.look_aside, 0.1) is None


def test_the_breaker_circulates_only_after_its_patience_and_lets_go():
    breaker = DeadlockBreaker(burger_filter(), patience=0.1, release=0.1)
    pose, blocker = (0.0, 0.0, 0.0), ([[0.55, -0.05]], [math.pi], [0.0])
    for _ in range(4):  # 0.08 s bound: still patient
        breaker.filter(pose, 0.22, 0.0, *blocker, error=1.0)
    assert not breaker.circulating
    for _ in range(2):
        breaker.filter(pose, 0.22, 0.0, *blocker, error=1.0)
    assert breaker.circulating
    for _ in range(5):  # nothing near for 0.1 s
        breaker.filter(pose, 0.22, 0.0, error=1.0)
    assert not breaker.circulating and breaker.steps > 0
    progressing = DeadlockBreaker(burger_filter(), patience=0.1, progress=0.05)
    for k in range(20):  # bound all along but closing on its goal by 5 cm per 0.1 s
        progressing.filter(pose, 0.22, 0.0, *blocker, error=1.0 - 0.02 * k)
    assert not progressing.circulating
    near_goal = DeadlockBreaker(burger_filter(), patience=0.1, engage=0.2)
    for _ in range(20):  # bound all along but 0.1 m from its goal: held off it, not stuck
        near_goal.filter(pose, 0.22, 0.0, *blocker, error=0.1)
    assert not near_goal.circulating


@pytest.mark.parametrize("breaker", [True, False])
def test_two_rows_swapping_sides_get_through_with_the_right_hand_rule(breaker):
    """The rows of the test above: the filter alone leaves four robots jammed in the middle;
    with the deadlock breaker every robot reaches its goal, still never closer than the limit."""
    rows = (-0.6, 0.0, 0.6)
    start = [(-1.2, y, 0.0) for y in rows] + [(1.2, y + 0.2, math.pi) for y in rows]
    goals = np.array([(1.2, y) for y in rows] + [(-1.2, y + 0.2) for y in rows])
    closest, poses, _ = drive(start, goals, 3000, breaker=breaker)
    assert closest >= 0.3
    reached = np.linalg.norm(poses[:, :2] - goals, axis=1) < 0.01
    assert reached.all() == breaker, reached
