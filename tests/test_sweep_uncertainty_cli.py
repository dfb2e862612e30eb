"""`tuna sweep --uncertainty N` as a user runs it (issue 16 item 5): the band columns after
the sweep's own, the nominal inside its band, the same CSV bytes run after run, bad counts
refused before anything runs."""

import csv

from conftest import tuna

from tuna_sim import uncertainty


def _sweep(out, *extra):
    return tuna('sweep', '--frequencies', '3', '--phase-lags-pi', '0.3', '--duration', 2,
                '--workers', 1, '--out', out, *extra)


def test_sweep_uncertainty_band_columns_reproducible(tmp_path):
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    p = _sweep(a, '--uncertainty', 3)
    assert '4/4 cells' in p.stderr    # the nominal and 3 draws
    _sweep(b, '--uncertainty', 3)
    assert a.read_bytes() == b.read_bytes()
    (row,) = list(csv.DictReader(open(a)))
    assert tuple(row)[-len(uncertainty.BAND_COLUMNS):] == uncertainty.BAND_COLUMNS
    for m in uncertainty.BANDED:
        lo, mid, hi = (float(row[k]) for k in (f'{m}_p5', m, f'{m}_p95'))
        assert lo <= mid <= hi and hi > lo, (m, lo, mid, hi)
    plain = tmp_path / 'plain.csv'
    _sweep(plain)
    (nominal,) = list(csv.DictReader(open(plain)))
    assert nominal == {k: v for k, v in row.items() if k in nominal}


def test_sweep_uncertainty_refuses_bad_counts(tmp_path):
    p = tuna('sweep', '--frequencies', '3', '--phase-lags-pi', '0.3', '--uncertainty', 1,
             '--out', tmp_path / 'x.csv', check=False)
    assert p.returncode == 2 and '--uncertainty must be 2 .. 1000' in p.stderr
    assert not (tmp_path / 'x.csv').exists()
