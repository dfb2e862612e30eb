"""Integration fixtures: the real graph, started by the real launcher, in its own DDS domain."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNA = os.path.join(ROOT, 'tuna')
_domains = iter(range(1 + os.getpid() % 50 * 4, 1000))


def next_domain() -> int:
    """A DDS domain of its own for each graph, so tests never see each other."""
    return next(_domains) % 200 + 1


def tuna(*args, timeout=300, check=True, env=None, **kw) -> subprocess.CompletedProcess:
    env = dict(env or os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(next_domain()))
    p = subprocess.run([TUNA, *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, env=env, **kw)
    if check and p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise AssertionError(f'tuna {" ".join(map(str, args))} exited with {p.returncode}')
    return p


@pytest.fixture(scope='session')
def runs_dir(tmp_path_factory):
    return tmp_path_factory.mktemp('runs')


@pytest.fixture(scope='session')
def default_run(runs_dir):
    """The default gait, 3 s of simulated time, in lockstep."""
    p = tuna('run', '--duration', 3, '--name', 'base', '--runs-dir', runs_dir,
             '--domain-id', next_domain(), '--no-status')
    return p, os.path.join(runs_dir, 'base')
