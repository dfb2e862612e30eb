"""The processes of a run (ROS-free): each process group started in its own session with its
log, their exits, their stop in order, and real-time scheduling of some of them.

A group is one node (its executable) or several composed into one process
(``tuna_common.compose``, :data:`graph.COMPOSED`). Stopping sends SIGINT to every group but
the last ones (the recorder: it closes the file after the others are gone), waits up to
:data:`STOP_GRACE_S` for each, then does the same for the last; a group that does not exit
in time is killed.
"""

import os
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

from .graph import COMPOSED, NODE_CLASSES, NodeSpec

STOP_GRACE_S = 10.0     # wall time a node gets to exit after SIGINT


class RunFailed(Exception):
    """The run cannot go on: the reason is the message."""


def executable_path(package: str, executable: str) -> str:
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix(package), 'lib', package, executable)
    if not os.access(path, os.X_OK):
        raise RunFailed(f'executable {executable} of {package} not found at {path}')
    return path


class Processes:
    """The run's process groups by name, with their logs in ``logs``."""

    def __init__(self, logs: str) -> None:
        self.logs = logs
        self.procs: Dict[str, subprocess.Popen] = {}
        self.log_files: Dict[str, str] = {}
        self.composed: List[str] = []   # the nodes of the composed process

    def start(self, groups: Sequence[Tuple[str, List[NodeSpec]]], namespace: str,
              params_file: str, env: Dict[str, str]) -> None:
        os.makedirs(self.logs, exist_ok=True)
        for name, specs in groups:
            log_path = os.path.join(self.logs, f'{name}.log')
            log = open(log_path, 'w', encoding='utf-8')
            self.log_files[name] = log_path
            ros = ['--ros-args', '-r', f'__ns:={namespace}', '--params-file', params_file]
            if name == COMPOSED:
                self.composed = [s.name for s in specs]
                cmd = [sys.executable, '-m', 'tuna_common.compose',
                       *(f'{s.name}={NODE_CLASSES[s.executable]}' for s in specs), *ros]
            else:   # (the node's name before the parameter file: tests find it so)
                cmd = [executable_path(specs[0].package, specs[0].executable), ros[0],
                       '-r', f'__node:={name}', *ros[1:]]
            # Own process group: a Ctrl-C in the terminal reaches the launcher only, which
            # then stops the nodes in order.
            self.procs[name] = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
            log.close()

    def exited(self) -> Optional[Tuple[str, int]]:
        """(name, exit code) of the first group that has ended, or None."""
        for name, p in self.procs.items():
            code = p.poll()
            if code is not None:
                return name, code
        return None

    def what(self, name: str) -> str:
        """How a message names the group."""
        return (f'the composed process of {", ".join(self.composed)}' if name == COMPOSED
                else f'node {name}')

    def tail(self, name: str, lines: int = 15) -> str:
        """The last lines of the group's log, indented."""
        try:
            with open(self.log_files[name], encoding='utf-8', errors='replace') as f:
                text = f.read().splitlines()[-lines:]
        except OSError:
            return ''
        return '\n'.join('    | ' + t for t in text)

    def alive(self, node: str) -> bool:
        """The node's process (or the composed one holding it) is running."""
        p = self.procs.get(node)
        if p is None and node in self.composed:
            p = self.procs.get(COMPOSED)
        return p is not None and p.poll() is None

    def stop(self, last: Sequence[str] = ('recorder',)) -> Dict[str, Optional[int]]:
        """SIGINT every group but ``last``, then those; SIGKILL what hangs. Exit codes."""
        codes: Dict[str, Optional[int]] = {}
        for group in ([n for n in self.procs if n not in last],
                      [n for n in last if n in self.procs]):
            for name in group:
                p = self.procs[name]
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            deadline = time.monotonic() + STOP_GRACE_S
            for name in group:
                p = self.procs[name]
                try:
                    codes[name] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    p.kill()
                    codes[name] = p.wait()
                    print(f'warning: node {name} did not stop within {STOP_GRACE_S} s and was '
                          'killed', file=sys.stderr)
        return codes

    def set_scheduling(self, names: Sequence[str], priority: int,
                       cpus: Sequence[int]) -> List[str]:
        """SCHED_FIFO at ``priority`` (0: unchanged) and/or affinity to ``cpus`` ([]: any)
        for every thread of the groups ``names``; threads started later inherit both. The
        groups done, with their thread counts; PermissionError where the system refuses."""
        done = []
        for name in names:
            try:
                tids = [int(t) for t in os.listdir(f'/proc/{self.procs[name].pid}/task')]
                for tid in tids:
                    if priority:
                        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
                    if cpus:
                        os.sched_setaffinity(tid, list(cpus))
            except FileNotFoundError:
                continue   # it has just ended: its exit is reported
            done.append(f'{name} ({len(tids)} threads)')
        return done
