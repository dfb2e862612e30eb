"""`tuna sweep` and `tuna optimize` on Ray (--executor ray, --ray-address) as a user runs them,
against a Ray head this module starts (tests/rayhead.py: `ray start --head` on free loopback
ports, 2 CPUs, a small object store, no dashboard, its own --temp-dir; stopped whatever
happens, and no process of it may be left): the same CSV bytes and best.yaml as the local run,
the tasks run by the cluster's workers; a missing Ray and bad flags refused in one line."""

import glob
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from conftest import ROOT, tuna
import pytest
from rayhead import RayHead, session_pids, token_auth

SWEEP = ('sweep', '--frequencies', '2,3', '--phase-lags-pi', '0.2,0.4', '--duration', 1,
         '--joints', 'em', '--controller-mode', 'closed_loop')
OPTIMIZE = ('optimize', '--objective', 'speed', '--duration', 1, '--seed', 3, '--trials', 6,
            '--batch', 3, '--amplitude-range', '0.1,0.35')


@pytest.fixture(scope='module')
def head(tmp_path_factory):
    h = RayHead(str(tmp_path_factory.mktemp('ray')))   # short: Ray's socket paths
    with h:
        sid = h.proc.pid
        yield h
    assert session_pids(sid) == [], 'processes of the Ray head are left'


def _worker_logs(head):
    return set(glob.glob(os.path.join(head.temp_dir, 'session_*', 'logs', 'worker-*.out')))


def test_sweep_on_ray_writes_the_local_csv(head, tmp_path):
    local, ray = tmp_path / 'local.csv', tmp_path / 'ray.csv'
    tuna(*SWEEP, '--workers', 2, '--out', local, env=head.env)
    before = _worker_logs(head)
    p = tuna(*SWEEP, '--executor', 'ray', '--ray-address', head.address, '--out', ray,
             env=head.env)
    assert '4 cells (em joints, water, rigid fin) in' in p.stdout
    assert f'on the Ray cluster at {head.address} (2 CPUs)' in p.stdout
    assert '4/4 cells' in p.stderr
    assert ray.read_bytes() == local.read_bytes()
    assert len(ray.read_text().splitlines()) == 5
    assert _worker_logs(head) - before, 'no worker of the cluster ran the cells'


def test_optimize_on_ray_writes_the_local_trials_and_best(head, tmp_path):
    local, ray = tmp_path / 'local', tmp_path / 'ray'
    tuna(*OPTIMIZE, '--workers', 2, '--out', local, env=head.env)
    p = tuna(*OPTIMIZE, '--executor', 'ray', '--ray-address', head.address, '--out', ray,
             env=head.env)
    assert f'6 trials of 1 s (0 before, 6 in the study) on the Ray cluster at {head.address}' \
        in p.stdout
    assert 'trial 6/6' in p.stderr
    assert (ray / 'trials.csv').read_bytes() == (local / 'trials.csv').read_bytes()
    assert (ray / 'best.yaml').read_bytes() == (local / 'best.yaml').read_bytes()
    assert len((ray / 'trials.csv').read_text().splitlines()) == 7


def test_ctrl_c_on_ray_fails_the_trials_under_way_and_keeps_the_rest(head, tmp_path):
    """A terminal's Ctrl-C (SIGINT to the command's process group) during a study on the
    head: the tasks under way are cancelled, their trials told failed, the outputs written."""
    from conftest import TUNA
    from test_optimize_cli import _rows, _told
    out = tmp_path / 'cut'
    args = OPTIMIZE[:7] + ('--trials', 400, '--batch', 4, '--executor', 'ray',
                           '--ray-address', head.address, '--out', out)
    proc = subprocess.Popen([TUNA, *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=head.env,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and len(_told(out)) < 8:
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and 'interrupted:' in err
    rows = _rows(out / 'trials.csv')
    assert 8 <= len(rows) < 400
    assert {r['state'] for r in rows} <= {'COMPLETE', 'FAIL'}
    assert all(r['error'] == 'interrupted' for r in rows if r['state'] == 'FAIL')
    assert all(r['state'] == 'COMPLETE' for r in rows[:4])


def test_a_ray_of_its_own_gives_the_same_csv(tmp_path):
    """--executor ray without an address: a Ray started inside the tuna process (on the
    loopback address, its default; its own temp dir here), gone with it."""
    local, own = tmp_path / 'local.csv', tmp_path / 'own.csv'
    tuna(*SWEEP, '--workers', 1, '--out', local)
    temp = tempfile.mkdtemp(prefix='tuna-ray-')   # short: Ray's socket paths
    env = dict(os.environ, RAY_TMPDIR=temp, **token_auth())   # no ~/.ray/auth_token made
    env.pop('RAY_ADDRESS', None)
    try:
        proc = subprocess.Popen([os.path.join(ROOT, 'tuna'), *map(str, SWEEP), '--executor',
                                 'ray', '--workers', '2', '--out', str(own)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env, start_new_session=True)
        try:
            out, err = proc.communicate(timeout=300)
        finally:
            proc.kill()
            proc.wait()
        left = session_pids(proc.pid)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    finally:
        shutil.rmtree(temp, ignore_errors=True)
    assert proc.returncode == 0, out + err
    assert 'on a Ray of its own (2 CPUs, at most 2 at once)' in out
    assert own.read_bytes() == local.read_bytes()
    assert left == [], 'the Ray of the tuna process outlived it'


def _cli(args, env):
    """The tuna command in a process where `import ray` fails as without the extra."""
    code = ("import sys; sys.modules['ray'] = None\n"
            'from tuna_bringup.cli import main\n'
            'sys.exit(main(sys.argv[1:]))\n')
    return subprocess.run([sys.executable, '-c', code, *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=120)


def test_without_ray_the_ray_executor_is_one_error_line(tmp_path):
    for args, out in ((SWEEP + ('--out', tmp_path / 'x.csv'), tmp_path / 'x.csv'),
                      (OPTIMIZE + ('--out', tmp_path / 'opt'), tmp_path / 'opt')):
        p = _cli(args + ('--executor', 'ray', '--ray-address', '127.0.0.1:6379'), os.environ)
        assert p.returncode == 2, p.stderr
        assert p.stderr.splitlines() == [
            'error: the ray executor needs Ray, an optional extra: make ray '
            '(pip install -r requirements-ray.txt)']
        assert not out.exists()
    # The local executor does not need it.
    p = _cli(SWEEP + ('--duration', 0.2, '--workers', 1, '--out', tmp_path / 'y.csv'),
             os.environ)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / 'y.csv').exists()


def test_ray_flags_are_refused_with_reasons(tmp_path):
    for cmd in (SWEEP, OPTIMIZE):
        p = tuna(*cmd, '--ray-address', '127.0.0.1:6379', '--workers', 0,
                 '--out', tmp_path / 'z', check=False)
        assert p.returncode == 2
        assert '--ray-address needs --executor ray' in p.stderr
        assert '--workers must be at least 1' in p.stderr
        assert not (tmp_path / 'z').exists()
