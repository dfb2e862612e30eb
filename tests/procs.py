"""The processes of a run, from /proc (no psutil in requirements.txt): which are its nodes,
and what each uses. For the tests and the benches (bench/ puts tests/ on its path).

VmRSS of /proc/PID/status (bytes), the entries of /proc/PID/fd, utime + stime of
/proc/PID/stat (s, CPU time used).
"""

import os
import signal

from tuna_bringup.graph import COMPOSED

CLK_TCK = os.sysconf('SC_CLK_TCK')


def proc_sample(pid):
    """(RSS bytes, open fds, CPU s) of a process, None if it is gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            rss = next(int(line.split()[1]) * 1024 for line in f if line.startswith('VmRSS:'))
        fds = len(os.listdir(f'/proc/{pid}/fd'))
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, StopIteration, IndexError, ValueError):
        return None
    return rss, fds, cpu


def node_pids(run_dir):
    """name -> pid of every node process of a run (its --params-file names the run folder);
    the composed process by its name, graph.COMPOSED."""
    out = {}
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as f:
                args = f.read().decode(errors='replace').split('\0')
        except OSError:
            continue
        if not any(run_dir in a for a in args) or '--ros-args' not in args:
            continue
        names = [a.split(':=', 1)[1] for a in args if a.startswith('__node:=')]
        if 'tuna_common.compose' in args:
            names = [COMPOSED]
        out[names[0] if names else f'pid{pid}'] = int(pid)
    return out


def kill_leftovers(run_dir):
    """SIGKILL every node process of the run still there (a failed test's cleanup: the
    launcher starts the nodes in their own sessions); their names."""
    left = node_pids(run_dir)
    for pid in left.values():
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return sorted(left)


def finish(proc, run_dir):
    """A test's cleanup of a `tuna run` it started: killed if still running, then every node
    process it left; their names."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    return kill_leftovers(run_dir)
