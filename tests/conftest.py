"""Integration fixtures: the real graph, started by the real launcher, in its own DDS domain."""

import glob
import os
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNA = os.path.join(ROOT, 'tuna')
_domains = iter(range(1 + os.getpid() % 50 * 4, 1000))


def next_domain() -> int:
    """A DDS domain of its own for each graph, so tests never see each other."""
    return next(_domains) % 200 + 1


RECORDER = os.path.join(ROOT, 'install', 'tuna_bringup', 'lib', 'tuna_bringup', 'recorder')


def replay_recorded(source, out, *replay_args, env) -> subprocess.CompletedProcess:
    """`tuna replay source *replay_args` into a recorder of its own (simulated time, from the
    replayed /clock) writing ``out``; the recorder is stopped with Ctrl-C a second after the
    replay ends. Returns the replay's result."""
    rec = subprocess.Popen(
        [os.path.join(ROOT, 'scripts', 'with-env'), RECORDER, '--ros-args',
         '-p', f'output:={out}', '-p', 'use_sim_time:=true'],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        p = tuna('replay', source, *replay_args, '--wait-for-subscribers', 30, env=env,
                 timeout=120)
        time.sleep(1.0)
    finally:
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
    return p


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


def by_topic(run_dir):
    """topic -> [(the message's bytes, a function giving its bytes re-encoded from its
    decoded fields)] in recorded order."""
    out, coders = {}, {}
    with open(glob.glob(os.path.join(run_dir, '*.mcap'))[0], 'rb') as f:
        for schema, ch, m in make_reader(f).iter_messages():
            if schema.id not in coders:
                text = schema.data.decode()
                coders[schema.id] = (generate_dynamic(schema.name, text)[schema.name],
                                     serialize_dynamic(schema.name, text)[schema.name])
            dec, enc = coders[schema.id]
            out.setdefault(ch.topic, []).append(
                (bytes(m.data), lambda data=m.data, dec=dec, enc=enc: enc(dec(data))))
    return out


def same_messages(first, second, topic, counted):
    """Both lists hold the same messages: byte for byte, or, where the bytes differ, field
    for field (the CDR padding between fields is memory the middleware does not clear: the
    markers' once held 'ise' of another message's 'cruise', and nothing else differed). Counts
    the messages equal only field for field in counted[topic]."""
    if len(first) != len(second):
        return False
    for (a, a_fields), (b, b_fields) in zip(first, second):
        if a != b:
            if a_fields() != b_fields():
                return False
            counted[topic] = counted.get(topic, 0) + 1
    return True
