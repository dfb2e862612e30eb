"""Many cells per kernel call (tuna_sim.batch): every cell's run and CSV row as the per-cell
sweep gives them, bit for bit, serial and over numba's threads."""

import numpy as np
import pytest

from runs_equal import assert_runs_equal
from tuna_sim import batch, fastmodel, sweep
from tuna_sim.params import FishParams


# Cells that differ in frequency and lag, in an order that is not the grid's.
CELLS = [(3.0, 0.3), (1.0, 0.0), (5.0, 0.5)]


def _csv(rows, path):
    sweep.write_csv(rows, str(path))
    return path.read_bytes()


@pytest.mark.parametrize('parallel', [False, True])
def test_em_closed_loop_batch_is_the_per_cell_sweep(parallel, tmp_path) -> None:
    # The sweep's closed loop: CPG, gait corrector, three controllers, Hall noise, latency.
    cfg = sweep.SweepConfig(duration=1.5, joints='em', controller_mode='closed_loop')
    single = [sweep.simulate(f, lag, cfg) for f, lag in CELLS]
    runs = batch.simulate_batch(CELLS, cfg, parallel=parallel)
    assert_runs_equal(single, runs)
    # The cells really differ (a batch that gave every cell the first one's run would fail).
    assert not np.array_equal(runs[0]['theta'], runs[1]['theta'])
    rows = batch.run_cells_batch(CELLS, cfg, parallel=parallel)
    assert _csv(rows, tmp_path / 'b.csv') == _csv(
        [sweep.run_cell(f, lag, cfg) for f, lag in CELLS], tmp_path / 's.csv')


@pytest.mark.parametrize('env,fin', [('water', 'rigid'), ('air-pivot', 'passive')])
def test_ideal_batch_is_the_per_cell_sweep(env, fin) -> None:
    cfg = sweep.SweepConfig(duration=1.0, env=env,
                            params=FishParams().with_fin_joint(fin))
    single = [sweep.simulate(f, lag, cfg) for f, lag in CELLS]
    assert_runs_equal(single, batch.simulate_batch(CELLS, cfg, parallel=True))


def test_em_open_loop_burst_and_delay_batch_is_the_per_cell_sweep() -> None:
    # Burst drive (both coils: other joint tables) and no command latency.
    cfg = sweep.SweepConfig(duration=0.6, joints='em', drive_mode='burst', command_delay=0.0)
    single = [sweep.simulate(f, lag, cfg) for f, lag in CELLS[:2]]
    assert_runs_equal(single, batch.simulate_batch(CELLS[:2], cfg))


def test_one_cell_and_no_cell() -> None:
    cfg = sweep.SweepConfig(duration=0.3, joints='em')
    assert_runs_equal([sweep.simulate(2.0, 0.2, cfg)], batch.simulate_batch([(2.0, 0.2)], cfg))
    assert batch.simulate_batch([], cfg) == []


def test_the_compiled_kernels_are_there() -> None:
    # numba is pinned in requirements.txt: without it the batches would test the fallback only.
    assert fastmodel.AVAILABLE, 'numba is missing: make setup installs it'
