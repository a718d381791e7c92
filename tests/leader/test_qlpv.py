"""The qLPV model: vertex order, memberships (eqs. 2-3), blends of eq. (18), clipping."""

import numpy as np
import pytest

from cmas_leader.qlpv import (
    PAPER_SPACE,
    SchedulingSpace,
    SchedulingSpaceError,
    input_matrix,
    signal_index,
    signal_vector,
    state_matrix,
    vertex_matrices,
)

RNG = np.random.default_rng(7)


def random_inside(space, n):
    return space.lower + (space.upper - space.lower) * RNG.random((n, space.p))


def test_paper_box_and_vertex_order():
    assert PAPER_SPACE.names == ("omega_r", "v_r", "e_y", "e_x", "e_c")
    assert PAPER_SPACE.n_vertices == 32
    v = PAPER_SPACE.vertices()
    # vertex 0: all lower bounds; 31: all upper; omega_r is the most significant bit
    np.testing.assert_array_equal(v[0], PAPER_SPACE.lower)
    np.testing.assert_array_equal(v[31], PAPER_SPACE.upper)
    assert v[16, 0] == np.pi and (v[:16, 0] == -np.pi).all()
    assert v[1, 4] == 1.0 and v[0, 4] == 0.1  # e_c is the least significant
    assert v[2, 3] == 4.0 and v[8, 1] == 0.2


def test_membership_of_a_vertex_is_one_hot():
    rho, outside = PAPER_SPACE.memberships(PAPER_SPACE.vertices())
    np.testing.assert_allclose(rho, np.eye(32), atol=1e-15)
    assert not outside.any()


def test_memberships_are_convex_everywhere_in_the_box():
    zeta = np.vstack([random_inside(PAPER_SPACE, 2000), PAPER_SPACE.vertices()])
    rho, _ = PAPER_SPACE.memberships(zeta)
    assert rho.shape == (zeta.shape[0], 32)
    np.testing.assert_allclose(rho.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert (rho >= 0).all()


def test_eta0_belongs_to_the_lower_bound():
    space = SchedulingSpace(("v_r",), np.array([[0.0, 0.2]]))
    rho, _ = space.memberships(np.array([0.05]))
    # eta0 = (upper - zeta)/(upper - lower) = 0.75 weighs vertex 0 (the lower bound)
    np.testing.assert_allclose(rho, [0.75, 0.25])


@pytest.mark.parametrize("model", ["full", "small_error"])
def test_blend_of_vertex_matrices_is_the_model(model):
    A, B = vertex_matrices(PAPER_SPACE, model)
    zeta = random_inside(PAPER_SPACE, 200)
    rho, _ = PAPER_SPACE.memberships(zeta)
    np.testing.assert_allclose(np.einsum("ni,ijk->njk", rho, A), state_matrix(PAPER_SPACE, zeta), atol=1e-12)
    np.testing.assert_allclose(np.einsum("ni,ijk->njk", rho, B), input_matrix(PAPER_SPACE, zeta, model), atol=1e-12)


def test_model_matches_eq_17():
    zeta = np.array([0.3, 0.15, -1.0, 2.0, 0.8])  # omega_r, v_r, e_y, e_x, e_c
    np.testing.assert_array_equal(state_matrix(PAPER_SPACE, zeta), [[0, 0.3, 0], [-0.3, 0, 0.15], [0, 0, 0]])
    np.testing.assert_array_equal(input_matrix(PAPER_SPACE, zeta), [[-1, -1.0], [0, -2.0], [0, -0.8]])
    np.testing.assert_array_equal(input_matrix(PAPER_SPACE, zeta, "small_error"), [[-1, 0], [0, 0], [0, -0.8]])


def test_vertex_order_mistake_is_caught_by_the_blend():
    A, _ = vertex_matrices(PAPER_SPACE)
    zeta = random_inside(PAPER_SPACE, 20)
    rho, _ = PAPER_SPACE.memberships(zeta)
    wrong = np.einsum("ni,ijk->njk", rho[:, ::-1], A)  # bits read the other way round
    assert not np.allclose(wrong, state_matrix(PAPER_SPACE, zeta))


def test_outside_the_box_is_clipped_and_reported():
    zeta = np.array([5.0, 0.1, 0.0, -7.0, 0.5])
    rho, outside = PAPER_SPACE.memberships(zeta)
    np.testing.assert_array_equal(outside, [True, False, False, True, False])
    clipped, _ = PAPER_SPACE.clip(zeta)
    np.testing.assert_allclose(rho, PAPER_SPACE.memberships(clipped)[0])
    np.testing.assert_allclose(rho.sum(), 1.0)
    assert (rho >= 0).all()


def test_subspace_memberships_are_marginals():
    sub, to_sub = PAPER_SPACE.subspace(("omega_r", "v_r", "e_c"))
    assert sub.n_vertices == 8
    zeta = random_inside(PAPER_SPACE, 50)
    rho, _ = PAPER_SPACE.memberships(zeta)
    rho_sub, _ = sub.memberships(zeta[:, [0, 1, 4]])
    marginal = np.zeros_like(rho_sub)
    np.add.at(marginal.T, to_sub, rho.T)
    np.testing.assert_allclose(marginal, rho_sub, atol=1e-12)


def test_general_p_and_signals():
    space = SchedulingSpace(("e_c", "omega_r"), np.array([[0.1, 1.0], [-1.0, 1.0]]))
    assert space.n_vertices == 4
    sig = signal_vector(0.5, 0.2, np.array([1.0, 2.0, 0.3, 0.9]))
    np.testing.assert_array_equal(sig[signal_index(space)], [0.9, 0.5])


@pytest.mark.parametrize(
    "names,bounds,match",
    [
        (("v_r",), [[0.2, 0.2]], "lower 0.2 must be < upper"),
        (("v_r",), [[0.3, 0.1]], "must be <"),
        (("speed",), [[0.0, 1.0]], "unknown scheduling variable"),
        (("v_r", "v_r"), [[0, 1], [0, 1]], "repeated"),
        (("v_r",), [[0.0, np.inf]], "finite"),
        (("v_r", "e_c"), [[0.0, 1.0]], "pairs"),
    ],
)
def test_bad_boxes_are_refused(names, bounds, match):
    with pytest.raises(SchedulingSpaceError, match=match):
        SchedulingSpace(names, np.array(bounds, dtype=float))


def test_model_needs_its_variables():
    space = SchedulingSpace(("omega_r", "v_r", "e_c"), np.array([[-1, 1], [0.1, 0.2], [0.1, 1]]))
    vertex_matrices(space, "small_error")
    with pytest.raises(SchedulingSpaceError, match="needs scheduling variables"):
        vertex_matrices(space, "full")
