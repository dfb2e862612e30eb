"""The sweep's EM closed loop compiled (tuna_sim.compiled_loop): CPG, gait corrector, joint
controllers, Hall noise and physics of many cells in one numba loop give the Python cores'
run of every cell bit for bit (the CSV bytes too), serial and over numba's threads."""

import numpy as np
import pytest

from runs_equal import assert_runs_equal
from tuna_sim import batch, compiled_loop, sweep


# 2.5 s: past the corrector's first Newton steps and Broyden updates at 3-5 Hz (settle one
# period after the command, then one step per estimate round).
CFG = sweep.SweepConfig(duration=2.5, joints='em', controller_mode='closed_loop')
CELLS = [(5.0, 0.5), (1.0, 0.0), (3.0, 0.3)]


@pytest.fixture(scope='module')
def python_runs():
    return [sweep.simulate(f, lag, CFG) for f, lag in CELLS]


@pytest.mark.parametrize('parallel', [False, True])
def test_compiled_closed_loop_is_the_python_cores_bit_for_bit(python_runs, parallel) -> None:
    runs = compiled_loop.simulate_batch(CELLS, CFG, parallel=parallel)
    assert_runs_equal(python_runs, runs)
    # The cells differ (a batch that gave every cell the first one's run would fail).
    assert not np.array_equal(runs[0]['volts'], runs[1]['volts'])


def test_batch_uses_the_compiled_loop_and_keeps_the_csv(python_runs, tmp_path) -> None:
    rows = batch.run_cells_batch(CELLS, CFG)
    ref = [sweep.cell_figures(f, lag, run, CFG.env, CFG.tank_length)
           for (f, lag), run in zip(CELLS, python_runs)]
    sweep.write_csv(rows, str(tmp_path / 'b.csv'))
    sweep.write_csv(ref, str(tmp_path / 's.csv'))
    assert (tmp_path / 'b.csv').read_bytes() == (tmp_path / 's.csv').read_bytes()


def test_other_loops_are_refused() -> None:
    for cfg in (sweep.SweepConfig(joints='em', controller_mode='open_loop'),
                sweep.SweepConfig(joints='em', controller_mode='closed_loop', estimator='paper'),
                sweep.SweepConfig(joints='ideal')):
        assert not compiled_loop.supported(cfg)
        with pytest.raises(ValueError):
            compiled_loop.simulate_batch([(3.0, 0.3)], cfg)


def test_a_diverging_cell_is_refused_not_run() -> None:
    # Six joints on the three-joint fish's gains: the closed loop diverges and the Hall
    # readings turn NaN, where the Python cores go stale (0 V); the compiled loop stops
    # and refuses the batch (tuna_sim.batch then runs it on the Python cores).
    from tuna_sim.params import FishParams
    cfg = sweep.SweepConfig(duration=1.5, joints='em', controller_mode='closed_loop',
                            amplitudes=(0.26, 0.26, 0.24, 0.2, 0.16, 0.12),
                            params=FishParams().with_n_joints(6))
    ref = sweep.simulate(3.0, 0.3, cfg)
    assert not np.all(np.isfinite(ref['theta']))
    with pytest.raises(ValueError, match='not finite'):
        compiled_loop.simulate_batch([(3.0, 0.3)], cfg)
    assert_runs_equal([ref], batch.simulate_batch([(3.0, 0.3)], cfg))
