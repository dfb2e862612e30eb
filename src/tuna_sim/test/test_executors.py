"""The executor seam (tuna_sim.executors) that the sweep and the optimiser share: results put
back in cell / trial order whatever order an executor delivers them in, Ray imported only
when the ray executor is made (and a missing Ray said in one line), refusals of bad choices.
The ray executor itself runs against a Ray head in tests/test_ray_cli.py."""

import os
import subprocess
import sys

import pytest
from tuna_sim import executors, optimize as opt, sweep


class LastFirst:
    """An executor of the seam that delivers every result in reverse order of the tasks (as
    a cluster whose last task finishes first would), computing them in this process."""

    name = 'last-first'

    def __init__(self) -> None:
        self.delivered = []

    def imap_unordered(self, fn, tasks):
        results = [fn(t) for t in tasks][::-1]
        self.delivered += [r[0] for r in results]
        return iter(results)

    def close(self, cancel=False):
        pass


CELL = sweep.SweepConfig(duration=0.5, joints='em', controller_mode='closed_loop')
CELLS = [(2.0, 0.2), (2.0, 0.4), (3.0, 0.2), (3.0, 0.4)]


def test_the_sweep_orders_the_cells_whatever_the_order_they_finish_in(tmp_path):
    here = sweep.run_cells(CELLS, CELL, workers=1)
    late = LastFirst()
    rows = sweep.run_cells(CELLS, CELL, executor=late)
    assert late.delivered == [3, 2, 1, 0]
    assert [(r['frequency_hz'], r['phase_lag_pi']) for r in rows] == CELLS
    sweep.write_csv(here, tmp_path / 'a.csv')
    sweep.write_csv(rows, tmp_path / 'b.csv')
    assert (tmp_path / 'a.csv').read_bytes() == (tmp_path / 'b.csv').read_bytes()
    # Two local workers: the same bytes.
    sweep.write_csv(sweep.run_cells(CELLS, CELL, workers=2), tmp_path / 'c.csv')
    assert (tmp_path / 'c.csv').read_bytes() == (tmp_path / 'a.csv').read_bytes()


def _study(tmp_path, name, executor, trials=6):
    cfg = opt.make_config('speed', duration=0.5, seed=2, batch=3)
    study = opt.open_study(cfg, f'sqlite:///{tmp_path}/{name}.db')
    told = []
    opt.run_trials(study, cfg, trials, executor,
                   progress=lambda done, total, best: told.append(study.trials[done - 1]
                                                                  .state.name))
    opt.write_csv((opt.trial_row(t) for t in study.get_trials()), tmp_path / f'{name}.csv')
    return study, told


def test_the_optimiser_tells_each_batch_in_trial_order(tmp_path):
    late = LastFirst()
    study, told = _study(tmp_path, 'late', late)
    assert late.delivered == [2, 1, 0, 5, 4, 3]
    # Trial n is told n-th: when the progress reports n trials, the n-th is no longer running.
    assert len(told) == 6 and 'RUNNING' not in told
    complete = [t.datetime_complete for t in study.get_trials()]
    assert complete == sorted(complete)
    _study(tmp_path, 'here', executors.LocalExecutor(1))
    assert (tmp_path / 'late.csv').read_bytes() == (tmp_path / 'here.csv').read_bytes()


def test_ray_is_imported_only_by_the_ray_executor():
    code = ('import sys\n'
            'from tuna_sim import executors, optimize, sweep\n'
            'from tuna_bringup import cli, executor_cli, optimize_cli\n'
            'cli.build_parser()\n'
            'ex = executors.make_executor("local", 1)\n'
            'ex.close()\n'
            'print("ray" in sys.modules)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == 'False'


def test_a_missing_ray_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, 'ray', None)   # what `import ray` meets without it
    with pytest.raises(executors.ExecutorError) as exc:
        executors.make_executor('ray', 2, address='127.0.0.1:6379')
    assert str(exc.value) == executors.RAY_EXTRA
    assert 'make ray' in str(exc.value) and '\n' not in str(exc.value)


def test_bad_choices_are_refused():
    with pytest.raises(ValueError, match='executor must be one of local, ray'):
        executors.make_executor('dask')
    with pytest.raises(ValueError, match='a Ray address needs the ray executor'):
        executors.make_executor('local', 1, address='127.0.0.1:6379')
    with pytest.raises(ValueError, match='workers must be a positive integer'):
        executors.LocalExecutor(0)


def test_no_ray_head_at_an_address_is_said_at_once():
    import socket
    with socket.socket() as s:   # a port nothing listens on
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    env = dict(os.environ, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER='0', RAY_USAGE_STATS_ENABLED='0')
    code = ('from tuna_sim import executors\n'
            'try:\n'
            f'    executors.make_executor("ray", 1, address="127.0.0.1:{port}")\n'
            'except executors.ExecutorError as exc:\n'
            '    print(exc)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=env, timeout=60, check=True).stdout
    assert out.strip() == f'no Ray cluster at 127.0.0.1:{port}: Connection refused'
