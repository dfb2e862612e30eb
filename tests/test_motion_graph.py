"""Closed loop through the whole graph: the run summary's achieved vs commanded swing."""

import os

from conftest import next_domain, tuna
import pytest
import yaml


@pytest.fixture(scope='module')
def closed_loop_run(runs_dir):
    tuna('run', '--duration', 10, '--controller-mode', 'closed_loop', '--estimator', 'fast',
         '--name', 'closed', '--runs-dir', runs_dir, '--domain-id', next_domain(),
         '--no-status')
    with open(os.path.join(runs_dir, 'closed', 'summary.yaml'), encoding='utf-8') as f:
        return yaml.safe_load(f)


def test_closed_loop_holds_amplitude_and_phase_lag(closed_loop_run):
    """Issue item 4: 3 Hz / 0.3 pi, every joint within 2 % of its amplitude and 0.02 pi of its
    phase lag, as the run summary prints them (fits over the second half of 10 s)."""
    joints = closed_loop_run['joints']
    assert [j['joint'] for j in joints] == [1, 2, 3]
    for j in joints:
        assert abs(j['amplitude'] - j['amplitude_cmd']) <= 0.02 * j['amplitude_cmd'], j
        if 'phase_lag_pi' in j:
            assert abs(j['phase_lag_pi'] - j['phase_lag_cmd_pi']) <= 0.02, j


def test_commanded_heading_is_reached_through_the_graph(runs_dir):
    """The cpg's heading loop on the head gyro turns the fish to +0.5 rad and holds it."""
    tuna('run', '--duration', 15, '--heading', 0.5, '--name', 'heading', '--runs-dir',
         runs_dir, '--domain-id', next_domain(), '--no-status')
    with open(os.path.join(runs_dir, 'heading', 'summary.yaml'), encoding='utf-8') as f:
        s = yaml.safe_load(f)
    assert abs(s['heading_rad'] - 0.5) < 0.1, s['heading_rad']
    for j in s['joints']:  # the turn comes from the offsets; the swing stays as commanded
        assert abs(j['amplitude'] - j['amplitude_cmd']) <= 0.05 * j['amplitude_cmd']
