"""A Ray head of a test's (or a bench's) own on this machine: `ray start --head --block` on free
loopback ports, 2 CPUs, a small object store, no dashboard, no usage statistics, its own
--temp-dir, in a session of its own; stopped (SIGTERM, then SIGKILL) with every process of that
session, whatever happened (and by itself when the process that started it dies). Only the
processes of that session are signalled.

Ray binds to the node's IP address; RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 makes it take the
loopback address instead (Ray's single-machine mode), so nothing of the test leaves 127.0.0.1.
"""

import ctypes
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from typing import Dict, List, Optional

RAY = os.path.join(os.path.dirname(sys.executable), 'ray')
PR_SET_PDEATHSIG = 1   # linux/prctl.h
LOCAL_ONLY = {'RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER': '0', 'RAY_USAGE_STATS_ENABLED': '0'}
# `ray start --block` drains its node for up to 30 s on SIGTERM (for Ray Serve) before it
# stops its processes; a test head has nothing to drain.
DRAIN = {'RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S': '0'}


def token_auth() -> Dict[str, str]:
    """Ray's token authentication with a token of this head's own, for it and its drivers
    (without RAY_AUTH_MODE a head takes ~/.ray/auth_token when there is one, and a driver
    given an address takes none)."""
    return {'RAY_AUTH_MODE': 'token', 'RAY_AUTH_TOKEN': secrets.token_hex(32)}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def session_pids(sid: int) -> List[int]:
    """The processes of session ``sid`` (from /proc)."""
    out = []
    for name in os.listdir('/proc'):
        if not name.isdigit():
            continue
        try:
            with open(f'/proc/{name}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != 'Z':   # session id; zombies are gone
            out.append(int(name))
    return out


class RayHead:
    """``with RayHead(temp_dir) as head:`` head.address (127.0.0.1:PORT), head.env (the
    environment of its drivers: loopback only, its token), head.start_s (wall seconds until
    it took drivers)."""

    def __init__(self, temp_dir: str, num_cpus: int = 2,
                 object_store_bytes: int = 80 * 1024 * 1024,
                 env: Optional[Dict[str, str]] = None, timeout: float = 120.0) -> None:
        self.temp_dir = temp_dir
        self.env = dict(env or os.environ, **LOCAL_ONLY, **token_auth())
        self.env.pop('RAY_ADDRESS', None)
        self.head_env = dict(self.env, **DRAIN)
        self.port = free_port()
        self.address = f'127.0.0.1:{self.port}'
        self.log = os.path.join(temp_dir, 'ray-start.log')
        self.cmd = [RAY, 'start', '--head', '--block', '--port', str(self.port),
                    '--node-ip-address', '127.0.0.1', '--num-cpus', str(num_cpus),
                    '--object-store-memory', str(object_store_bytes), '--temp-dir', temp_dir,
                    '--include-dashboard=false', '--disable-usage-stats',
                    '--dashboard-agent-listen-port', str(free_port()),
                    '--min-worker-port', '0', '--max-worker-port', '0']
        self.timeout = timeout
        self.proc: Optional[subprocess.Popen] = None
        self.start_s = float('nan')

    def __enter__(self) -> 'RayHead':
        os.makedirs(self.temp_dir, exist_ok=True)
        t0 = time.monotonic()
        with open(self.log, 'w') as log:
            self.proc = subprocess.Popen(self.cmd, stdout=log, stderr=subprocess.STDOUT,
                                         env=self.head_env, start_new_session=True,
                                         preexec_fn=_term_with_parent)
        try:
            self._wait_ready(t0)
        except BaseException:
            self.stop()
            raise
        self.start_s = time.monotonic() - t0
        return self

    def _wait_ready(self, t0: float) -> None:
        """Until `ray start` says the runtime started (then the GCS takes drivers)."""
        while time.monotonic() - t0 < self.timeout:
            if self.proc.poll() is not None:
                raise RuntimeError(f'ray start exited with {self.proc.returncode}: '
                                   + self.tail())
            if 'Ray runtime started' in self.tail(100_000):
                return
            time.sleep(0.2)
        raise RuntimeError(f'the Ray head did not start within {self.timeout:g} s: '
                           + self.tail())

    def tail(self, n: int = 2000) -> str:
        try:
            with open(self.log, errors='replace') as f:
                return f.read()[-n:]
        except OSError:
            return ''

    def stop(self, grace: float = 15.0) -> List[int]:
        """SIGTERM to `ray start` (which stops the processes it started: no drain, see
        DRAIN), then to whatever of its session is left after ``grace`` s, SIGKILL to what is
        left 5 s later; the pids that needed SIGKILL."""
        if self.proc is None:
            return []
        sid = self.proc.pid
        _signal(sid, signal.SIGTERM)
        if not self._wait_gone(sid, grace):
            for pid in session_pids(sid):
                _signal(pid, signal.SIGTERM)
            self._wait_gone(sid, 5.0)
        killed = session_pids(sid)
        for pid in killed:
            _signal(pid, signal.SIGKILL)
        self._wait_gone(sid, 10.0)
        self.proc = None
        return killed

    def _wait_gone(self, sid: int, seconds: float) -> bool:
        deadline = time.monotonic() + seconds
        while True:
            self.proc.poll()   # reaps `ray start`
            if not session_pids(sid):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.1)

    def __exit__(self, *exc) -> None:
        self.stop()


def _term_with_parent() -> None:
    """In the child before exec: SIGTERM when the process that started it dies (the test or
    bench killed outright), so that `ray start` stops its processes then too."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass
