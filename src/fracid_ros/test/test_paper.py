"""The paper's printed models (Table 2, eqs. 39-42) and figures, as data."""

from fracid_ros import paper
from fracid_ros.core.metrics import static_gain_error
import pytest
from trms_sim.linear import plant_spec


def test_table2_holds_three_rows_per_benchmark_in_the_papers_notation():
    assert sorted(paper.TABLE2) == [(p, m) for p in ('G1', 'G2')
                                    for m in ('berner2017a', 'proposed', 'proposed_snr20')]
    g1 = paper.TABLE2['G1', 'proposed']
    # the example of docs/interfaces.md is the paper's printed g11 of G1
    assert g1.models['g11'].format('g11') == 'g11(s) = 12.67 / (17.01 s^0.952 + 0.95) e^(-0.84 s)'
    assert g1.models['g22'].format('g22') == 'g22(s) = -20.43 / (14.37 s^0.987 + 1.01) e^(-2.74 s)'
    assert g1.e_t == (0.0268, 0.1348) and g1.e_f == {'g11': 4.5087, 'g12': 7.7185, 'g21': 6.4401, 'g22': 4.4085}
    berner = paper.TABLE2['G2', 'berner2017a']
    assert all(m.den_orders == (1.0, 0.0) for m in berner.models.values())
    assert berner.models['g22'].format('g22') == 'g22(s) = 1.02 / (0.17 s + 1) e^(-1.04 s)'
    assert [r.method for r in paper.printed_results('g2')] == ['proposed', 'proposed_snr20', 'berner2017a']
    assert paper.printed_results('TRMS') == []


@pytest.mark.parametrize('plant', ['G1', 'G2'])
def test_the_printed_gains_are_near_the_true_ones(plant):
    # A transcription check: every printed static gain is within 60 % of the truth (the one printed
    # sign that is not, G2's g21 at 20 dB, is listed as printed).
    e = plant_spec(plant).elements
    truth = {f'g{i + 1}{j + 1}': e[i][j] for i in range(2) for j in range(2)}
    for row in paper.printed_results(plant):
        for g, model in row.models.items():
            error = static_gain_error(model, truth[g])
            if (plant, row.method, g) == ('G2', 'proposed_snr20', 'g21'):
                assert model.static_gain() < 0 and error > 200
            else:
                assert error < 60, (row.label, g, error)


def test_the_trms_models_and_table3():
    assert paper.TRMS_MODELS['g11'].format('g11') == 'g11(s) = 4.178 / (3.082 s^2.164 + 5.576 s^0.947 + 10.62)'
    assert paper.TRMS_MODELS['g22'].static_gain() == pytest.approx(9.348 / 9.005)
    assert all(m.delay == 0 and m.structure == 'fo2' for m in paper.TRMS_MODELS.values())
    assert paper.TABLE3['step']['error'] == (0.76, 0.30)
    assert paper.TABLE3['mixed_sinusoid']['error'] == (0.12, 1.89)
