"""The local fit's stopping rules and the coarse-to-fine refinement of long records (core.solver)."""

from fracid_ros.core import solver
from fracid_ros.core.problem import Bounds
from fracid_ros.core.problem import OutputProblem
from fracid_ros.core.problem import PathStructure
from fracid_ros.core.problem import SampleRows
from fracid_ros.core.statistics import _normal_inverse
import numpy as np
import pytest

TRUE = np.array([[np.log(2.0), 0.8, 0.3], [np.log(5.0), 1.1, 0.7]])   # log tau, order, delay per path


def _long_problem(m=8192, h=0.01, noise=0.01, seed=3):
    """A fractional TITO output on a grid long enough to be refined coarse-to-fine."""
    path = PathStructure('fo1', Bounds(), None, (0.05, 50.0), (0.0, 2.0))
    t = h * np.arange(1, m + 1)
    inputs = np.zeros((1, 2, m))
    inputs[0, 0] = np.sign(np.sin(2 * np.pi * t / 7.3))              # two relays of other periods
    inputs[0, 1] = np.sign(np.sin(2 * np.pi * t / 11.9 + 1.0))

    def problem(value):
        rows = SampleRows(np.zeros(m, int), t, value, np.ones(m))
        return OutputProblem(rows, inputs, h, [path, path], levels=np.ones(1, bool))
    shape = problem(np.zeros(m))
    clean = 2.0 * shape.responses(0, TRUE[:1])[0, :m] - 0.5 * shape.responses(1, TRUE[1:])[0, :m]
    value = clean + noise * clean.std() * np.random.default_rng(seed).standard_normal(m)
    return problem(value)


@pytest.fixture
def full_grid_calls(monkeypatch):
    """Count the evaluations (residuals and Jacobians of a batch) on each grid length."""
    calls = {}
    original = solver._residuals_and_jacobian

    def counted(problem, x):
        calls[problem.m_fine] = calls.get(problem.m_fine, 0) + 1
        return original(problem, x)
    monkeypatch.setattr(solver, '_residuals_and_jacobian', counted)
    return calls


def test_a_long_record_is_refined_coarse_to_fine_to_the_full_grid_s_own_minimum(full_grid_calls):
    problem = _long_problem()
    start = np.concatenate([TRUE[0] + [1.0, -0.3, 0.2], TRUE[1] + [-1.0, 0.3, -0.3]])[None]
    x_full, cost_full, conv_full = solver.batched_levenberg_marquardt(
        problem, start, iterations=solver.FINE_ITERATIONS, tolerance=1e-8)
    direct = full_grid_calls.pop(problem.m_fine)
    x, cost, converged = solver.refine(problem, start, tolerance=1e-8)
    # 8192 blocks: grids of 2048 and 4096 blocks first, then the full one
    assert sorted(full_grid_calls) == [2048, 4096, 8192]
    assert converged[0] and conv_full[0]
    assert cost[0] == pytest.approx(cost_full[0], rel=1e-6)
    span = problem.upper() - problem.lower()
    assert np.max(np.abs(x[0] - x_full[0]) / span) < 1e-4
    # the true parameters, to the noise
    np.testing.assert_allclose(x[0], TRUE.ravel(), atol=0.01)
    # the iterations run on the coarser grids: 3 full-grid evaluations here against 11
    assert full_grid_calls[8192] <= direct / 3


def test_a_short_record_is_refined_on_its_own_grid_only(full_grid_calls):
    problem = _long_problem(m=3000, h=0.02)
    solver.refine(problem, TRUE.ravel()[None], tolerance=1e-8)
    assert list(full_grid_calls) == [3000]


def test_a_start_at_its_minimum_stops_without_trial_steps(full_grid_calls):
    # At a minimum the Gauss-Newton model cannot lower the cost: the start stops at once, without
    # the trial step (a full evaluation) that the other rules need to see it; in a curved valley
    # they need up to 17, until the damping passes 1e8.
    problem = _long_problem(m=1024, h=0.05)
    x, cost, _ = solver.batched_levenberg_marquardt(problem, TRUE.ravel()[None], iterations=240, tolerance=1e-10)
    full_grid_calls.clear()
    again, cost_again, converged = solver.batched_levenberg_marquardt(problem, x, iterations=240, tolerance=1e-8)
    assert converged[0] and cost_again[0] == cost[0]
    np.testing.assert_array_equal(again, x)
    assert full_grid_calls == {1024: 1}


def test_a_start_creeping_along_a_flat_valley_stalls_after_its_window():
    # The stall window: a start whose cost falls by less than STALL_GAIN per STALL_ITERATIONS
    # iterations has stalled; with a window of 5 it is checked from the 10th iteration on.
    problem = _long_problem(m=1024, h=0.05)
    start = np.concatenate([TRUE[0] + [1.0, -0.3, 0.2], TRUE[1] + [-1.0, 0.3, -0.3]])[None]
    _, cost20, _ = solver.batched_levenberg_marquardt(problem, start, iterations=240, tolerance=1e-12)
    _, cost5, _ = solver.batched_levenberg_marquardt(problem, start, iterations=240, tolerance=1e-12, stall=5)
    # a shorter window stops no later and, at the same rate of decrease, no more than a
    # per cent above the default's minimum
    assert cost5[0] >= cost20[0] * (1 - 1e-12)
    assert cost5[0] <= cost20[0] * 1.01


def test_a_problem_refined_with_its_own_inputs_repeated_is_the_default_refinement_and_other_shapes_are_refused():
    problem = _long_problem(m=512)
    x = np.concatenate(TRUE)
    repeated = problem.refined(2, inputs=np.repeat(problem.inputs, 2, axis=-1))
    assert repeated.m_fine == problem.refined(2).m_fine == 1024
    np.testing.assert_array_equal(repeated.responses(0, TRUE[:1]), problem.refined(2).responses(0, TRUE[:1]))
    assert solver._cost(repeated, x) == solver._cost(problem.refined(2), x)
    with pytest.raises(ValueError, match=r'inputs on a grid 2 times finer must have the shape \(1, 2, 1024\); '
                                         r'got \(1, 2, 512\)'):
        problem.refined(2, inputs=problem.inputs)


def test_trial_steps_evaluated_without_derivatives_give_the_same_iterates(monkeypatch):
    # A trial's Jacobian is used only where its step is taken.  On a long batch whose steps are
    # mostly refused the trials' residuals are evaluated alone and the Jacobians at the steps
    # taken: the residuals are those of the full evaluation to the bit, so are the iterates.
    problem = _long_problem(m=2048, h=0.02, noise=0.05)
    rng = np.random.default_rng(5)
    span = problem.upper() - problem.lower()
    starts = np.clip(np.concatenate(TRUE) + 0.2 * span * rng.uniform(-1.0, 1.0, (6, 6)),
                     problem.lower(), problem.upper())
    r_full, _ = solver._residuals_and_jacobian(problem, starts)
    np.testing.assert_array_equal(solver._residuals(problem, starts), r_full)
    calls = {'residuals': 0}
    residuals = solver._residuals

    def counted(p, x):
        calls['residuals'] += 1
        return residuals(p, x)
    monkeypatch.setattr(solver, '_residuals', counted)
    results = {}
    for points, acceptance in ((10 ** 12, 0.0), (1, 1.1)):       # never; always once a trial is seen
        monkeypatch.setattr(solver, 'LAZY_JACOBIAN_POINTS', points)
        monkeypatch.setattr(solver, 'LAZY_ACCEPTANCE', acceptance)
        results[points] = solver.batched_levenberg_marquardt(problem, starts, iterations=60, tolerance=1e-10)
        if points == 1:
            assert calls['residuals'] > 10
        else:
            assert calls['residuals'] == 0
    (x_full, c_full, v_full), (x_lazy, c_lazy, v_lazy) = results[10 ** 12], results[1]
    np.testing.assert_allclose(x_lazy, x_full, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(c_lazy, c_full, rtol=1e-9)
    np.testing.assert_array_equal(v_lazy, v_full)


def test_the_starts_kept_after_ten_iterations_are_chosen_on_the_first_grid_of_the_ladder(full_grid_calls):
    # The fine refinement of several starts on a long grid: every start runs its first ten
    # iterations on the ladder's coarsest grid, only the best FINE_KEEP go on there, and only
    # they are refined on the finer grids.
    problem = _long_problem()
    x = np.concatenate(TRUE)
    span = problem.upper() - problem.lower()
    near = x + 0.02 * span * np.sign(np.arange(6) % 2 - 0.5)
    far = np.clip(x + 0.45 * span * np.array([1, -1, 1, -1, 1, -1]), problem.lower(), problem.upper())
    other = np.clip(x - 0.35 * span, problem.lower(), problem.upper())
    starts = np.array([far, near, other, x])
    seen = []
    original = solver.batched_levenberg_marquardt

    def recorded(grid, batch, *args, **kwargs):
        seen.append((grid.m_fine, len(batch), kwargs.get('keep')))
        return original(grid, batch, *args, **kwargs)

    solver.batched_levenberg_marquardt = recorded
    try:
        xs, cost, converged = solver.refine(problem, starts, keep=2)
    finally:
        solver.batched_levenberg_marquardt = original
    # four starts with keep on 2048 blocks, then the two kept on 4096 and 8192 blocks
    assert seen == [(2048, 4, 2), (4096, 2, None), (8192, 2, None)]
    assert xs.shape == (2, 6) and converged.all()
    # the two kept are the truth and the start next to it: both end at the minimum, to the noise
    np.testing.assert_allclose(cost, cost.min(), rtol=1e-6)
    assert np.max(np.abs(xs - x) / span) < 0.01
    assert problem.evaluations > 0                  # the coarser grids' counts, added to the problem's
    # a short grid: the same call as the local fit on it alone, keep included
    short = _long_problem(m=2048)
    seen.clear()
    solver.batched_levenberg_marquardt = recorded
    try:
        solver.refine(short, starts, keep=2)
    finally:
        solver.batched_levenberg_marquardt = original
    assert seen == [(2048, 4, 2)]


def test_the_columns_are_laid_out_row_innermost_and_projected_through_views():
    # Criterion rows gathered with an index array come out with the row axis outermost in memory,
    # and every product over them then strides across the batch (an einsum over the TRMS's
    # derivatives took 30 times as long).  They are gathered row-innermost, and a segment's
    # contiguous rows are projected through a slice: the same numbers, to rounding (a product
    # over strided rows sums in another order).
    problem = _long_problem(m=1024, h=0.05)
    theta = np.repeat(TRUE[:1], 3, axis=0)
    y, dy = problem.columns_and_derivatives(0, theta)
    assert y.flags['C_CONTIGUOUS'] and dy.flags['C_CONTIGUOUS']
    assert problem.columns(0, theta).flags['C_CONTIGUOUS']
    members, _, _ = problem._level_rows[0]
    assert members == slice(0, 1024)
    a = problem.weights * y
    by_index = a.copy()
    d, norm = problem._level_rows[0][1:]
    index = np.arange(1024)
    by_index[..., index] -= (by_index[..., index] @ d / norm)[..., None] * d
    np.testing.assert_allclose(problem.project(a.copy()), by_index, rtol=0, atol=1e-14)


def test_only_rows_that_run_up_one_by_one_become_a_slice():
    from fracid_ros.core.problem import _index
    assert _index(np.arange(3, 9)) == slice(3, 9)
    for rows in ([0, 2, 1, 3], [4, 6, 7], []):      # out of time order, a gap, none
        assert isinstance(_index(np.array(rows, int)), np.ndarray)


@pytest.mark.parametrize('structure', ['fo1', 'fo2', 'foptd'])
@pytest.mark.parametrize('fixed_delay', [None, 0.37])
def test_the_columns_exact_derivatives_are_their_central_differences(structure, fixed_delay):
    # The kernel's derivatives come factored (each parameter's rows of dN and dD as combinations
    # of a few shared rows, one convolution per shared row): the columns' derivatives, with a
    # step at the segment's start and one before it (its kernel beyond the grid), must be the
    # central differences of the columns themselves.
    m, h = 600, 0.05
    path = PathStructure(structure, Bounds(), fixed_delay, (0.05, 50.0), (0.0, 2.0))
    t = h * np.arange(1, m + 1)
    inputs = np.zeros((1, 2, m))
    inputs[0, 0] = np.sign(np.sin(2 * np.pi * t / 7.3))
    inputs[0, 1] = np.sign(np.sin(2 * np.pi * t / 4.1 + 1.0))
    rows = SampleRows(np.zeros(m, int), t - 0.4 * h, np.zeros(m), np.ones(m))   # rows between grid instants
    problem = OutputProblem(rows, inputs, h, [path, path], levels=np.ones(1, bool), steps=np.ones(1, bool),
                            leads=[(2.0,)])
    assert problem._extension > 0 and not problem._on_grid
    rng = np.random.default_rng(5)
    lower, upper = path.lower, path.upper
    theta = lower + (upper - lower) * rng.uniform(0.25, 0.75, (3, path.size))
    y, dy = problem.columns_and_derivatives(0, theta)
    assert np.all(np.isfinite(y)) and dy.shape == y.shape[:2] + (path.size,) + y.shape[2:]
    for k in range(path.size):
        step = 1e-6 * (upper[k] - lower[k])
        plus, minus = theta.copy(), theta.copy()
        plus[:, k] += step
        minus[:, k] -= step
        central = (problem.columns(0, plus) - problem.columns(0, minus)) / (2 * step)
        scale = np.abs(dy[:, :, k]).max()
        np.testing.assert_allclose(dy[:, :, k], central, atol=1e-5 * scale, err_msg=path.names[k])
    # the paths evaluated together give the same numbers
    together = problem.paths_columns_and_derivatives([theta, theta[::-1]])
    np.testing.assert_allclose(together[0][1], dy, rtol=1e-12, atol=1e-14 * np.abs(dy).max())



def test_the_normal_matrix_is_inverted_from_the_scaled_jacobian_s_singular_values():
    # where the normal matrix is well conditioned, its own inverse; a column of NaN is refused
    a = np.random.default_rng(2).standard_normal((50, 4)) * np.array([1.0, 10.0, 0.1, 3.0])
    np.testing.assert_allclose(_normal_inverse(a, np.linalg.norm(a, axis=0)), np.linalg.inv(a.T @ a), rtol=1e-10)
    a[:, 3] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        _normal_inverse(a, np.ones(4))


def test_a_mixture_embedded_in_the_uniform_double_pole_keeps_its_double_pole_and_nears_its_single_one():
    # The uniform double pole nests a mixture (identification._nested_refit): the mixture's
    # double-pole path is carried over as it is, its single-pole path embedded two ways.
    m, h = 2048, 0.05
    t = h * np.arange(1, m + 1)
    inputs = np.zeros((1, 2, m))
    inputs[0, 0] = np.sign(np.sin(2 * np.pi * t / 7.3))
    inputs[0, 1] = np.sign(np.sin(2 * np.pi * t / 11.9 + 1.0))
    rows = SampleRows(np.zeros(m, int), t, np.zeros(m), np.ones(m))
    box = ((0.05, 50.0), (0.0, 2.0))
    single, double = (PathStructure(kind, Bounds(), None, *box) for kind in ('fo1', 'fo2'))
    mixture = OutputProblem(rows, inputs, h, [double, single], levels=np.ones(1, bool))
    uniform = OutputProblem(rows, inputs, h, [double, double], levels=np.ones(1, bool))
    own = np.array([np.log(3.0), np.log(1.5), 0.7, 0.6, 0.4])     # log tau1, log tau2, order1, gap, delay
    lag = np.array([np.log(5.0), 1.1, 0.7])                        # log tau, order, delay
    seeds = solver.double_pole_seeds(mixture.join([own, lag]), mixture, uniform, box[0])
    assert len(seeds) == 2
    lag_response = mixture.responses(1, lag[None])[0]
    for seed in seeds:
        first, second = uniform.split(seed)
        np.testing.assert_array_equal(first, own)
        assert second[-1] == lag[-1]                                # the delay carried over
        embedded = uniform.responses(1, second[None])[0]
        # the small term moves the response, but not beyond a start's reach
        assert np.linalg.norm(embedded - lag_response) < 0.25 * np.linalg.norm(lag_response)
