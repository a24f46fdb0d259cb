"""The single-run record: validation with clear messages, CSV round trip, exact block averages."""

import math

from fracid_ros.core.errors import InvalidRecordError
from fracid_ros.core.record import linear_block_averages
from fracid_ros.core.record import Record
from fracid_ros.core.record import zoh_block_averages
import numpy as np
import pytest


def make_arrays(n=64, ts=0.5, k0=20):
    t = np.arange(n) * ts
    rng = np.random.default_rng(0)
    u1, u2 = rng.standard_normal(n), rng.standard_normal(n)
    y1, y2 = np.cumsum(u1) * ts, np.cumsum(u2) * ts
    relay = (np.arange(n) >= k0).astype(float)
    return t, u1, u2, y1, y2, relay


def test_a_valid_record_keeps_its_signals_and_t0():
    t, u1, u2, y1, y2, relay = make_arrays()
    rec = Record.from_arrays(t, u1, u2, y1, y2, relay=relay)
    assert rec.t0 == pytest.approx(10.0)
    assert rec.index_t0 == 20
    assert rec.sample_time == pytest.approx(0.5)
    np.testing.assert_array_equal(rec.u[:, 1], u2)
    np.testing.assert_array_equal(rec.as_array()[5], relay)


def test_csv_round_trip(tmp_path):
    rec = Record.from_arrays(*make_arrays()[:5], relay=make_arrays()[5])
    path = tmp_path / 'run.csv'
    rec.to_csv(path)
    assert path.read_text().splitlines()[0] == 't,u1,u2,y1,y2,relay'
    back = Record.from_csv(path)
    np.testing.assert_array_equal(back.y, rec.y)
    assert back.t0 == rec.t0


def test_csv_without_relay_column_takes_t0(tmp_path):
    path = tmp_path / 'run.csv'
    t, u1, u2, y1, y2, _ = make_arrays()
    lines = ['t,u1,u2,y1,y2'] + [f'{a},{b},{c},{d},{e}' for a, b, c, d, e in zip(t, u1, u2, y1, y2)]
    path.write_text('\n'.join(lines) + '\n')
    assert Record.from_csv(path, t0=12.0).index_t0 == 24
    with pytest.raises(InvalidRecordError, match='no relay column; give the relay switch time t0'):
        Record.from_csv(path)


@pytest.mark.parametrize('header, row, match', [
    ('t,u1,y1,y2', '0,1,2,3', r'missing column\(s\) u2'),
    ('t,u1,u2,y1,y2', '0,1,x,3,4', "column u2 holds 'x'; expected a number"),
    ('t,u1,u2,y1,y2', '0,1,2', '3 cells; expected 5'),
])
def test_bad_csv_is_named(tmp_path, header, row, match):
    path = tmp_path / 'bad.csv'
    path.write_text(header + '\n' + row + '\n')
    with pytest.raises(InvalidRecordError, match=match):
        Record.from_csv(path, t0=1.0)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(InvalidRecordError, match='cannot read'):
        Record.from_csv(tmp_path / 'nope.csv')


def corrupt(index, value):
    arrays = list(make_arrays())
    arrays[index] = arrays[index].copy()
    arrays[index][5] = value
    return arrays


@pytest.mark.parametrize('arrays, match', [
    (corrupt(3, math.nan), r'y1 has 1 non-finite value\(s\), the first at sample 5'),
    (corrupt(2, math.inf), 'u2 has 1 non-finite'),
    (corrupt(0, 2.9), 'time steps are not equally spaced: step 4'),
    (corrupt(0, 1.0), 'time must increase strictly'),
    ([a[:10] for a in make_arrays()], 'the record has 10 samples; at least 16'),
    (list(make_arrays()[:5]) + [np.zeros(64)], 'the relay never switched in'),
    (list(make_arrays()[:5]) + [np.ones(64)], 'no sample before t0'),
    (list(make_arrays()[:5]) + [np.full(64, 0.5)], 'relay must hold only 0 and 1'),
])
def test_bad_records_are_rejected_with_the_reason(arrays, match):
    with pytest.raises(InvalidRecordError, match=match):
        Record.from_arrays(*arrays[:5], relay=arrays[5])


def test_jittered_stamps_are_kept_as_they_are_and_a_gap_is_refused_with_its_place():
    t, u1, u2, y1, y2, relay = make_arrays()
    rng = np.random.default_rng(3)
    jittered = t + rng.uniform(-0.2, 0.2, t.size) * 0.5        # each stamp up to 20 % early or late
    rec = Record.from_arrays(jittered, u1, u2, y1, y2, relay=relay)
    np.testing.assert_array_equal(rec.t, jittered)
    assert 0.2 < rec.stamp_jitter <= 0.8
    assert Record.from_arrays(t, u1, u2, y1, y2, relay=relay).stamp_jitter < 1e-12
    # one lost sample leaves a step of two periods
    keep = np.arange(t.size) != 30
    with pytest.raises(InvalidRecordError, match=r'step 29 \(t = 14.5 s\) is 1 s against a median of 0.5 s.*gap'):
        Record.from_arrays(*(a[keep] for a in (t, u1, u2, y1, y2)), relay=relay[keep])


def test_mismatched_lengths_are_named():
    t, u1, u2, y1, y2, relay = make_arrays()
    with pytest.raises(InvalidRecordError, match="signals differ in length: .*'y2': 63"):
        Record.from_arrays(t, u1, u2, y1, y2[:-1], relay=relay)


def test_zoh_block_averages_are_exact_for_held_samples():
    t = np.arange(8) * 1.0
    u = np.arange(8) * 1.0
    # blocks of 2 s average two held samples; blocks of 0.5 s repeat them
    np.testing.assert_allclose(zoh_block_averages(t, u, 0.0, 2.0, 4), [0.5, 2.5, 4.5, 6.5])
    np.testing.assert_allclose(zoh_block_averages(t, u, 0.0, 0.5, 4), [0, 0, 1, 1])
    # a block that straddles a sample instant mixes the two held values by time
    np.testing.assert_allclose(zoh_block_averages(t, u, 0.5, 1.0, 2), [0.5, 1.5])


def test_linear_block_averages_are_exact_for_a_ramp():
    t = np.arange(10) * 0.5
    y = 2.0 * t + 1.0
    got = linear_block_averages(t, y, 1.0, 0.75, 4)
    mids = 1.0 + 0.75 * (np.arange(4) + 0.5)
    np.testing.assert_allclose(got, 2.0 * mids + 1.0, rtol=1e-12)


def test_a_time_in_a_message_keeps_its_digits_when_it_is_an_epoch_stamp():
    from fracid_ros.core.record import format_time
    assert format_time(10.0) == '10' and format_time(378.25) == '378.25'
    assert format_time(1797545459.181875) == '1797545459.182'       # %g: 1.79755e+09
    assert format_time(float('nan')) == 'nan'
