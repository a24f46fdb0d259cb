"""
A fast slice of the validation corpus (``benchmarks/corpus.py``): records no preset was tuned on.

What must hold on every record, whatever the draw: no crash (a refusal names its reason), no
model called ok whose worst e_f exceeds 10 %, and noise-free records whose inputs separate the
paths identified well when the verdict is ok.  The whole corpus, with its figures, is
BENCHMARKS.md's.
"""

from pathlib import Path
import sys

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'benchmarks'))

import corpus  # noqa: E402

#: Seeds of the slice: two of four consecutive draws of the benchmark's (seed 2026 on), as they
#: come: a PID record logged from the step at 10 dB (2030) and a P record logged before it,
#: noise-free (2031).  The other two (2029: P, 20 dB; 2032: PID from the step, 20 dB) took 35 s
#: and 18 s of CI; they are in the benchmark with the 236 others.  2030 (22 s) runs with
#: FRACID_SLOW=1 only, to keep the suite within the CI's time.
SLICE = (pytest.param(2030, marks=pytest.mark.slow), 2031)


@pytest.mark.parametrize('seed', SLICE)
def test_a_record_of_the_corpus_is_identified_or_refused_with_a_reason(seed):
    spec, columns, info = corpus.draw_case(seed)
    row = corpus.score(spec, columns, info)
    assert row['status'] != 'crash', row.get('error')
    if row['status'] == 'refused' and 'e_f' not in row:
        assert row['error'], row                             # refused before a fit: says why
        return
    if row['ok']:
        assert row['worst_e_f'] <= 10.0, (spec, row['e_f'], row['warnings'])
    else:
        assert row['reasons'], row                           # not ok: says why
    if row['ok'] and spec['noise']['snr_db'] is None and abs(row['input_correlation']) <= 0.9:
        assert row['worst_e_f'] <= 5.0, (spec, row['e_f'])


def test_basin_hopping_takes_a_fit_out_of_a_wrong_valley_to_the_true_model():
    # Corpus record 2102 (noise-free, a P loop logged before a common step, slow lightly damped
    # g11 with a 7 s delay beside a fractional g12 with a 36 s one): the global search ends with
    # y1 at 3.3 % unexplained in a valley next to the truth's (g11 and g12 136 and 112 % off);
    # hopping around that solution finds the true model.
    spec, columns, info = corpus.draw_case(2102)
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    assert result.strategy['y1']['hopped'], result.strategy
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 1.0, errors
    assert result.ok, result.reasons


def test_an_output_whose_paths_differ_in_structure_is_searched_as_the_mixture():
    # Corpus record 2074 (noise-free, a P loop logged after the relays joined, no step): y1's
    # g11 is a single fractional pole, g12 a fractional double pole.  Both uniform fits and the
    # mixtures refined from them put g12 65 % off; the global search of the mixture finds the
    # true model.  Its verdict stays not ok: with no setpoint step the relay window hardly
    # determines g12's static gain, and the band says so.
    spec, columns, info = corpus.draw_case(2074)
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    assert result.strategy['y1']['mixtures_searched'], result.strategy['y1']
    assert result.fits['y1'].structure == 'fo1/fo2'
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 1.0, errors
    assert not result.ok and any(r.startswith('g12: the frequency response is uncertain') for r in result.reasons)


def test_a_double_pole_search_that_ends_above_a_mixture_it_nests_is_refitted_from_the_mixture():
    # Corpus record 2071 (noise-free, PI loops logged before the relays, no step), searched from
    # the Sobol scrambling of seed 1: y2's single pole fits to 99.99 %, so its double pole is not
    # searched, and the mixture fo2/fo1 found by the global search of the mixtures (sum of
    # squares 1.2e-6) puts g22, a fractional double pole, 17 % off.  The uniform double pole
    # nests the mixture; refitted from it, it reaches the true valley (7.9e-10).
    spec, columns, info = corpus.draw_case(2071)
    assert spec['noise']['snr_db'] is None and spec['plant']['elements']['g22']['family'] == 'fo2'
    from fracid_ros.core.identification import identify, IdentificationOptions
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'], options=IdentificationOptions(seed=1))
    nested = result.strategy['y2']['nested_refit']
    assert nested['from'] == 'fo2/fo1' and nested['used'] and nested['sse'][1] < 1e-3 * nested['sse'][0], nested
    assert result.fits['y2'].structure == 'fo2'
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 1.0, errors
    assert not result.ok and result.reasons                 # no step: the static gains' bands say so


def test_a_record_whose_window_cannot_determine_the_model_keeps_the_record_fit_and_refuses_it():
    # Corpus record 2111 (20 dB in the loops, PI loops logged before staggered steps): over the
    # relay window u1 and u2 move together (corr -0.997), so the window fit of y1 explains the
    # window best with g11 and g12 69 % off, and the record fit, within 2 % of the truth,
    # explains it 105 times worse: the parts disagree.  The window alone determines nothing (its
    # bands exceed 10 %), so the model is the record's, refused for the disagreement.
    spec, columns, info = corpus.draw_case(2111)
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    y1 = result.strategy['y1']
    assert y1['chosen'] == 'record' and not y1['agreement']['agree'], y1
    assert 'the window alone does not determine the model' in y1['why']
    assert not result.ok and any(r.startswith("y1: the record's parts disagree") for r in result.reasons)
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 5.0, errors


def test_a_noise_free_record_is_refitted_on_finer_grids_while_the_grid_error_is_most_of_its_residual():
    # Corpus record 2257 (noise-free, PI loops logged before staggered steps, fractional orders
    # 0.9 and 1.4/0.8): on the samples' grid the scheme's error is 3.5e-5 of the signal, below
    # the evaluation's precision target, and it is most of what the fit leaves; along g12's
    # weakly determined directions it put g12 2 % off.  Refitted on grids 2, 4 and 8 times finer
    # while that lowers the relay window's residual (y1 to 4 times), every element is within 0.2 % (0.11 %).
    spec, columns, info = corpus.draw_case(2257)
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 0.2, errors
    assert result.strategy['y1']['grid_refinement'] >= 4, result.strategy['y1']
    assert result.ok, result.reasons


def test_a_noise_free_record_with_jittered_stamps_is_refitted_with_its_inputs_averaged_on_finer_grids():
    # Corpus record 2192 (noise-free, P loops, relays from rest, stamps jittering by up to 20 % of
    # the 2.4 s period): a relay switch between grid instants enters the grid step as its
    # average, first-order wrong in the step's width, and on eight grid steps per sample that
    # error (2e-4 of the signal) put g21 1.4 % off.  A grid only repeating those averages
    # cannot lower it; the record's held inputs averaged on grids 2, 4 and 8 times finer do.
    spec, columns, info = corpus.draw_case(2192)
    assert spec['jitter'] == 0.2
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 0.1, errors
    assert result.strategy['y2']['grid_refinement'] == 8, result.strategy['y2']


def test_a_noise_free_record_logged_after_the_step_fits_its_window_with_the_past_unknown():
    # Corpus record 2035 (noise-free, P loops logged after staggered steps, a fractional g11 of
    # order 0.7): the loops pass the settling check before the window (drift under 0.1 % of the
    # swing), but the fractional lag still creeps, and a window fitted from a steady state put
    # g11 7 % off.  Fitted again with its past unknown (from the settled fit's solution), the
    # window holds that creep and every element is within 1 %.  The verdict refuses the record for
    # one band only: with 2.5 s before the window and the inputs before that unknown, the static
    # gain of the weak cross path g12 is determined to 23 % at the evaluation's precision floor
    # (an exact fit's band comes from that floor; BENCHMARKS.md section 8).
    spec, columns, info = corpus.draw_case(2035)
    assert spec['noise']['snr_db'] is None and spec['logging'] == 'after'
    from fracid_ros.core.identification import identify
    from fracid_ros.core.identification import IdentificationOptions
    from fracid_ros.core.metrics import frequency_error
    from fracid_ros.core.preparation import prepare
    record = corpus.to_record(columns)
    prep = prepare(record, IdentificationOptions(window=info['window']))
    assert not prep.problems['window'].segments[0].past and prep.problems['window_past'].segments[0].past
    assert any(note.startswith('no rest before the window and no measurable noise') for note in prep.notes)
    result = identify(record, window=info['window'])
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 1.0, errors
    assert len(result.reasons) == 1 and result.reasons[0].startswith(
        'g12: the frequency response is uncertain by up to') and 'at 0 rad/s' in result.reasons[0], result.reasons
    # The same record with 30 dB noise in the loops keeps the window from its steady state: there
    # the creep is below the noise, and the past's freedom let wrong minima pass the verdict.
    noisy = dict(spec, noise=dict(spec['noise'], snr_db=30.0))
    noisy_columns, noisy_info = corpus.build(noisy)
    prep = prepare(corpus.to_record(noisy_columns), IdentificationOptions(window=noisy_info['window']))
    assert 'window_past' not in prep.problems, prep.notes


def test_the_double_pole_of_a_record_also_searches_its_relay_window_weighted_up():
    # Corpus record 2134 (noise-free, a P loop logged before a common step, stamps jittering by
    # 20 %; y2 has two fractional double poles, g22's gain 30 times g21's): the transient carries
    # almost all of the record's energy.  Searched on the record as it is, the double pole
    # found the true valley in 1 of 4 scramblings (the identification's ended explaining 73 % of
    # the relay window, g21 106 % off); with the window weighted up, in 4 of 4.
    spec, columns, info = corpus.draw_case(2134)
    assert spec['noise']['snr_db'] is None and spec['plant']['elements']['g22']['family'] == 'fo2'
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 0.1, errors
    assert result.ok, result.reasons


def test_a_relay_cycle_of_four_samples_is_not_taken_for_noise():
    # Corpus record 2155 (noise-free, P loops, no setpoint steps, 319 samples): both relays
    # cycle in four samples, which the fourth differences read as noise (70 % of y2's window
    # RMS), so y2's fit counted as explained and was not searched again (g21 418 % off).  The
    # samples' own annihilating filter reads the record as noise-free; hopping finds y2's valley.
    spec, columns, info = corpus.draw_case(2155)
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    from fracid_ros.core.statistics import noise_floor
    record = corpus.to_record(columns)
    window = (record.t >= info['schedule']['t0']) & (record.t < info['schedule']['t0'] + info['window'])
    assert all(noise_floor(record.y[window], record.t[window]) < 1e-6 * record.y[window].std(axis=0))
    result = identify(record, window=info['window'])
    assert result.strategy['y2']['hopped'], result.strategy['y2']
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 5.0, errors
    assert not result.ok and result.reasons                 # its bands: a short record, no steps


@pytest.mark.slow
def test_an_unknown_past_left_unexplained_is_refitted_with_a_denser_past():
    # Corpus record 2063 (noise-free, PI loops, logged after a staggered step, the relays in
    # before the loops settled): y1's fit from the past at halves left 5.9e-5 of its relay
    # window; with twice as many leads per octave 2.5e-6, and the worst e_f 0.195 -> 0.023 %.
    # 54 s: with FRACID_SLOW=1 only, to keep the suite within the CI's time.
    spec, columns, info = corpus.draw_case(2063)
    from fracid_ros.core.identification import identify
    from fracid_ros.core.metrics import frequency_error
    result = identify(corpus.to_record(columns), window=info['window'])
    denser = result.strategy['y1']['denser_past']
    assert denser['used'] and denser['denser'][0] == 2 * denser['leads'][0], denser
    assert denser['relay_rms'][1] < 0.1 * denser['relay_rms'][0], denser
    assert any('lead times instead of' in n for n in result.notes)
    errors = {g: frequency_error(result.models[g], info['truth'][g], info['w_c'][g]) for g in corpus.ELEMENTS}
    assert max(errors.values()) <= 0.1, errors
    assert result.ok, result.reasons
