"""Pairing of commands to states in bags from other recorders: counts, rates and the one-sample shift."""

import warnings

from fracid_ros import bag_io
from fracid_ros.core.errors import InvalidRecordError
from fracid_ros.core.record import Record
from fracid_ros.core.record import relay_pairing_shift
import numpy as np
import pytest
from relay_bags import COMMAND_T
from relay_bags import experiment_messages
from relay_bags import STATE_T
from relay_bags import write_bag


def shifted(record, shift):
    """The record with each row holding the command of the state ``shift`` rows later."""
    t, u, y = record.t, record.u, record.y
    if shift > 0:
        return Record.from_arrays(t[:-shift], u[shift:, 0], u[shift:, 1], y[:-shift, 0], y[:-shift, 1], t0=record.t0)
    return Record.from_arrays(t[-shift:], u[:shift, 0], u[:shift, 1], y[-shift:, 0], y[-shift:, 1], t0=record.t0)


@pytest.mark.parametrize('plant', ['G1', 'G2'])
def test_the_relay_switches_tell_which_state_each_command_answered(relay_record, plant):
    record = relay_record(plant)
    assert relay_pairing_shift(record)['shift'] == 0
    assert relay_pairing_shift(record)['explained'][0] == 1.0
    assert relay_pairing_shift(shifted(record, 1))['shift'] == 1
    assert relay_pairing_shift(shifted(record, -1))['shift'] == -1


def test_a_record_without_relay_switches_says_nothing():
    t = np.arange(200) * 0.1
    record = Record.from_arrays(t, np.sin(t), np.cos(t), np.sin(t - 0.3), np.cos(t - 0.2), t0=5.0)
    assert relay_pairing_shift(record)['shift'] is None


def logged_early(messages, every=1):
    """Every ``every``-th command logged 1 ms before the state it answers (log times only)."""
    out = []
    seen = 0
    for topic, msgtype, stamp, raw in messages:
        if msgtype == COMMAND_T:
            seen += 1
            if seen % every == 0:
                stamp -= 3_000_000          # 3 ms: before its state (logged 2 ms before it)
        out.append((topic, msgtype, stamp, raw))
    return out


def test_a_log_time_bag_whose_commands_precede_their_states_is_re_paired_and_says_so(tmp_path, relay_record):
    record = relay_record('G1')
    bag = write_bag(tmp_path / 'early', logged_early(experiment_messages(record)))
    with pytest.warns(UserWarning, match='re-paired by one sample: each command sat beside the state before'):
        back = bag_io.read_record(bag)
    # the first command found no state and the last state's command went to the state before
    # it: the re-paired record is the record less its first and last sample, exactly
    assert back.t.size == record.t.size - 2
    np.testing.assert_array_equal(back.as_array(), record.as_array()[:, 1:-1])


def test_a_tenth_of_the_commands_early_is_refused_with_the_pairing_counts(tmp_path, relay_record):
    record = relay_record('G1')
    bag = write_bag(tmp_path / 'some', logged_early(experiment_messages(record), every=10))
    with pytest.raises(InvalidRecordError, match=r'do not pair one to one: 17\d command\(s\) found no state'):
        bag_io.read_record(bag)


def test_a_state_topic_at_a_tenth_of_the_command_rate_is_refused(tmp_path, relay_record):
    record = relay_record('G1')
    messages = []
    k = 0
    for m in experiment_messages(record):
        if m[1] == STATE_T:
            k += 1
            if k % 10:
                continue
        messages.append(m)
    bag = write_bag(tmp_path / 'slow', messages)
    with pytest.raises(InvalidRecordError, match='commands and states do not pair one to one.*different rates'):
        bag_io.read_record(bag)


def test_a_correctly_paired_bag_reads_without_a_warning(tmp_path, relay_record):
    record = relay_record('G1')
    bag = write_bag(tmp_path / 'fine', experiment_messages(record))
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        back = bag_io.read_record(bag)
    np.testing.assert_array_equal(back.as_array(), record.as_array())
