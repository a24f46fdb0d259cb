"""The global screening's Sobol points: the published sequence, scrambled into a net."""

import subprocess
import sys

import numpy as np
import pytest

from fracid_ros.core.sobol import MAX_DIMENSIONS
from fracid_ros.core.sobol import scale
from fracid_ros.core.sobol import sobol_points


@pytest.mark.parametrize('dimensions', [1, 2, 5, MAX_DIMENSIONS])
def test_the_unscrambled_points_are_the_joe_kuo_sequence(dimensions):
    # scipy's generator carries the same table (new-joe-kuo-6.21201) in the same Gray-code order
    qmc = pytest.importorskip('scipy.stats').qmc
    expected = qmc.Sobol(dimensions, scramble=False).random(1024)
    assert np.array_equal(sobol_points(dimensions, 1024, scramble=False), expected)


def test_the_first_points_of_the_second_dimension_by_hand():
    # v_1 = 1/2, v_2 = 3/4 (m = 1, 3 from x + 1): 0, 1/2, 1/4 (= 1/2 xor 3/4), 3/4
    assert sobol_points(2, 4, scramble=False)[:, 1].tolist() == [0.0, 0.5, 0.25, 0.75]


@pytest.mark.parametrize('seed', [0, 1, 104729])
def test_scrambled_points_are_a_net_in_every_coordinate(seed):
    points = sobol_points(5, 512, seed=seed)
    assert points.shape == (512, 5)
    assert np.all((points >= 0) & (points < 1))
    # a (t, m, s)-net in base 2: each coordinate puts one point in each of the 512 intervals
    for k in range(5):
        assert np.unique(np.floor(points[:, k] * 512)).size == 512
    # and the first two coordinates (t = 0 for them) one point in each of 16 x 32 cells
    assert np.unique(np.floor(points[:, 0] * 16) * 32 + np.floor(points[:, 1] * 32)).size == 512


def test_scrambling_is_deterministic_in_its_seed_and_moves_with_it():
    assert np.array_equal(sobol_points(3, 64, seed=7), sobol_points(3, 64, seed=7))
    assert not np.allclose(sobol_points(3, 64, seed=7), sobol_points(3, 64, seed=8))
    assert not np.allclose(sobol_points(3, 64, seed=7), sobol_points(3, 64, scramble=False))


def test_scaled_points_fill_the_box():
    lower, upper = np.array([-2.0, 0.1]), np.array([3.0, 1.9])
    points = scale(sobol_points(2, 256, seed=3), lower, upper)
    assert np.all((points >= lower) & (points < upper))
    assert np.allclose(points.mean(axis=0), (lower + upper) / 2, atol=0.02 * (upper - lower))


@pytest.mark.parametrize('dimensions, count', [(0, 8), (MAX_DIMENSIONS + 1, 8), (2, 0)])
def test_out_of_range_requests_are_refused_with_the_value(dimensions, count):
    with pytest.raises(ValueError, match=str(dimensions if count else count)):
        sobol_points(dimensions, count)


def test_identification_does_not_import_scipy_stats():
    # scipy.stats took 0.35-0.55 s of every identifying process's start (BENCHMARKS.md section 2)
    code = ('import sys, fracid_ros.core, fracid_ros.cli, fracid_ros.core.identification; '
            'assert "scipy.stats" not in sys.modules')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
