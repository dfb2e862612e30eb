"""The config's realtime section reaches the latency-critical processes of a running graph:
every thread of the simulator and the joint controllers on SCHED_FIFO at the priority and
pinned to the CPUs asked for, the others left alone (or, where the system refuses, a warning
and normal scheduling)."""

import os
import subprocess
import time

from conftest import next_domain, ROOT
from procs import finish, node_pids


def _policy(pid):
    """(policy, priority, affinity) of every thread of ``pid``."""
    out = set()
    for tid in os.listdir(f'/proc/{pid}/task'):
        tid = int(tid)
        out.add((os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
                 tuple(sorted(os.sched_getaffinity(tid)))))
    return out


def test_realtime_scheduling_reaches_the_hot_nodes_only(runs_dir, tmp_path):
    cfg = tmp_path / 'rt.yaml'
    cfg.write_text('realtime:\n  priority: 7\n  cpus: [0]\n')
    run_dir = os.path.join(runs_dir, 'rt')
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([os.path.join(ROOT, 'tuna'), 'run', '--config', str(cfg),
                             '--duration', '0', '--name', 'rt', '--runs-dir', str(runs_dir),
                             '--no-status'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    seen = {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            # Applied once the graph is up; the run's /clock then advances.
            if os.path.exists(os.path.join(run_dir, 'params.yaml')):
                pids = node_pids(run_dir)
                if {'sim', 'cpg', 'recorder', 'joint1_controller'} <= set(pids):
                    try:
                        seen = {name: _policy(pid) for name, pid in pids.items()}
                    except (FileNotFoundError, ProcessLookupError):
                        seen = {}
                    if any(p[0] == os.SCHED_FIFO for pol in seen.values() for p in pol):
                        time.sleep(1.0)   # threads started by then inherit it
                        seen = {name: _policy(pid) for name, pid in node_pids(run_dir).items()}
                        break
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(2)
        out, err = proc.communicate(timeout=120)
    finally:
        finish(proc, run_dir)
    if 'real-time scheduling refused by the system' in err:
        assert not any(p[0] == os.SCHED_FIFO for pol in seen.values() for p in pol)
        return
    assert 'real-time scheduling: SCHED_FIFO 7, CPUs [0] for sim (' in err, err[-2000:]
    hot = {'sim', 'joint1_controller', 'joint2_controller', 'joint3_controller'}
    assert hot <= set(seen), seen
    for name in hot:
        assert seen[name] == {(os.SCHED_FIFO, 7, (0,))}, (name, seen[name])
    for name in set(seen) - hot:   # cpg, state publisher, recorder: as the launcher left them
        assert all(p[0] == os.SCHED_OTHER for p in seen[name]), (name, seen[name])
