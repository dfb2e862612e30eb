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


def test_closed_loop_summary_has_every_joint(closed_loop_run):
    assert [j['joint'] for j in closed_loop_run['joints']] == [1, 2, 3]
