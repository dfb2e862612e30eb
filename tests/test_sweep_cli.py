"""`tuna sweep` as a user runs it: the grid on the cores, a CSV with the issue's columns, a
plot, and bad flags refused before anything runs."""

import csv
import os

from conftest import tuna

COLUMNS = ('frequency_hz', 'phase_lag_pi', 'speed_mps', 'speed_bl_s', 'amplitude1_rad',
           'amplitude2_rad', 'amplitude3_rad', 'phase_lag12_pi', 'phase_lag23_pi',
           'swing_factor', 'strouhal', 'power_w', 'cost_of_transport', 'tank_speed_mps')


def test_sweep_writes_the_grid_and_the_plot(tmp_path):
    out = tmp_path / 'grid.csv'
    p = tuna('sweep', '--frequencies', '1,3', '--phase-lags-pi', '0,0.3', '--duration', 2,
             '--joints', 'em', '--controller-mode', 'closed_loop', '--out', out, '--plot')
    assert '4 cells (em joints' in p.stdout and 'loading the compiled kernels' in p.stdout
    assert '4/4 cells' in p.stderr  # the progress bar
    rows = list(csv.DictReader(open(out)))
    assert tuple(rows[0]) == COLUMNS and len(rows) == 4
    assert [(float(r['frequency_hz']), float(r['phase_lag_pi'])) for r in rows] == [
        (1.0, 0.0), (1.0, 0.3), (3.0, 0.0), (3.0, 0.3)]
    assert all(float(r['power_w']) > 0.0 for r in rows)  # EM joints draw power
    # From rest, the 2 s tank trial's mean is below the second-half mean of an accelerating
    # fish.
    assert all(0.0 < float(r['tank_speed_mps']) < float(r['speed_mps']) for r in rows[2:])
    assert os.path.getsize(tmp_path / 'grid.png') > 10_000


def test_sweep_refuses_bad_flags_with_reasons(tmp_path):
    p = tuna('sweep', '--frequencies', '0,3', '--dt', 0.005, '--out', tmp_path / 'x.csv',
             check=False)
    assert p.returncode == 2
    assert '--frequencies must be in (0, 8] Hz' in p.stderr and '--dt must divide' in p.stderr
    assert not (tmp_path / 'x.csv').exists()
    p = tuna('sweep', '--tank-length', 0.3, '--out', tmp_path / 'y.csv', check=False)
    assert p.returncode == 2 and '--tank-length must be longer than the fish' in p.stderr
    assert not (tmp_path / 'y.csv').exists()
