"""The recorder splits a run's bag as rosbag2 does (issue 14 section 1): the real launcher and
recorder on the lockstep graph. A run split by size holds, across its files, the messages of
an unsplit run with the same seed, each file complete for the mcap library and the folder one
bag for rosbags; the summary is the same; a recorder killed (SIGKILL) after two splits leaves
the closed files whole and the bag readable."""

import os
import signal
import subprocess
import time

from conftest import next_domain, replay_recorded, ROOT, tuna
from mcap.reader import make_reader
from procs import node_pids
import pytest
from rosbags.rosbag2 import Reader as RosbagsReader
from tuna_bringup.bagfile import RecordingReader, rosbag2_decode_problems
import yaml

SPLIT_SIZE = 32768   # B: a 3 s run is about 300 kB of MCAP


def _meta(run_dir):
    with open(os.path.join(run_dir, 'metadata.yaml'), encoding='utf-8') as f:
        return yaml.safe_load(f)['rosbag2_bagfile_information']


def _complete(path):
    """A file closed whole: the mcap library reads it from its summary. Its messages by
    topic, and its channels' topics."""
    out = {}
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, f'{path} has no summary'
        for _, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append(bytes(message.data))
    assert sum(map(len, out.values())) == summary.statistics.message_count
    return out, {c.topic for c in summary.channels.values()}


def _by_topic(messages):
    out = {}
    for topic, data in messages:
        out.setdefault(topic, []).append(data)
    return out


WALL = {'/diagnostics', '/rosout'}   # the topics that carry wall times


@pytest.fixture(scope='module')
def split_run(runs_dir):
    tuna('run', '--duration', 3, '--name', 'split', '--runs-dir', runs_dir,
         '--max-bag-size', SPLIT_SIZE, '--domain-id', next_domain(), '--no-status')
    return os.path.join(runs_dir, 'split')


def test_a_split_run_holds_the_unsplit_runs_messages(default_run, split_run):
    meta = _meta(split_run)
    files = meta['relative_file_paths']
    assert len(files) >= 3 and files == [f'split_{i}.mcap' for i in range(len(files))]
    assert sorted(f for f in os.listdir(split_run) if f.endswith('.mcap')) == sorted(files)
    assert rosbag2_decode_problems(meta) == []
    merged = {}
    first_topics = None
    for k, name in enumerate(files):
        msgs, topics = _complete(os.path.join(split_run, name))
        # Every topic known when the file opened has its channel there again.
        first_topics = first_topics or topics
        assert first_topics <= topics, name
        assert meta['files'][k]['message_count'] == sum(map(len, msgs.values()))
        if k < len(files) - 1:
            assert os.path.getsize(os.path.join(split_run, name)) >= SPLIT_SIZE
        for topic, data in msgs.items():
            merged.setdefault(topic, []).extend(data)
    base, _ = _complete(os.path.join(default_run[1], 'base.mcap'))
    assert set(merged) == set(base)
    for topic in set(base) - WALL:
        assert merged[topic] == base[topic], f'{topic} differs from the unsplit run'
    # rosbags reads the folder as one bag, its files in order; so does our reader.
    with RosbagsReader(split_run) as bag:
        theirs = _by_topic((c.topic, bytes(raw)) for c, _, raw in bag.messages())
    ours = _by_topic((m.topic, bytes(m.data)) for m in RecordingReader(split_run).messages())
    assert theirs == ours == merged


def test_the_summary_of_a_split_run_is_the_unsplit_runs(default_run, split_run):
    def load(run_dir):
        with open(os.path.join(run_dir, 'summary.yaml'), encoding='utf-8') as f:
            s = yaml.safe_load(f)
        for key in ('counts', 'rates_hz'):
            s[key] = {t: v for t, v in s[key].items() if t not in WALL}
        return s

    base, split = load(default_run[1]), load(split_run)
    assert split['files'] == _meta(split_run)['relative_file_paths'] and split['closed']
    assert base['files'] == ['base.mcap']
    # Not figures of the recorded data: the wall time and the real-time factors, and the
    # rates, which are of the receive times (they differ between two unsplit runs too).
    ignore = {'recording', 'files', 'wall_time_s', 'sim_real_time_factor',
              'sim_physics_real_time_factor', 'rates_hz'}
    assert set(split['rates_hz']) == set(base['rates_hz'])
    assert {k: v for k, v in split.items() if k not in ignore} == {
        k: v for k, v in base.items() if k not in ignore}
    text = open(os.path.join(split_run, 'summary.txt')).read()
    assert f'split_0.mcap .. {split["files"][-1]} ({len(split["files"])} files)' in text
    info = tuna('info', split_run).stdout
    assert f'({len(split["files"])} files)' in info and 'Closed:           yes' in info


def test_a_recorder_killed_after_two_splits_leaves_the_closed_files_whole(runs_dir):
    run_dir = os.path.join(runs_dir, 'killed')
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen(
        [os.path.join(ROOT, 'tuna'), 'run', '--duration', '0', '--name', 'killed',
         '--runs-dir', str(runs_dir), '--max-bag-duration', '0.5', '--no-status'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        # Until metadata.yaml names a third file: two splits done (simulated time ~1 s).
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if len(_meta(run_dir)['relative_file_paths']) >= 3:
                    break
            except (OSError, TypeError, KeyError):
                pass
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        pid = node_pids(run_dir).get('recorder')
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=60)
    assert proc.returncode != 0 and 'recorder' in err, err[-2000:]
    meta = _meta(run_dir)
    files = meta['relative_file_paths']
    assert len(files) >= 3 and rosbag2_decode_problems(meta) == []
    # The bag reads on: the closed files whole, then the open one up to its last flush. The
    # open one may be a file the recorder opened after its last rewrite of metadata.yaml (the
    # kill fell between the two), which the reader takes too.
    reader = RecordingReader(run_dir)
    got = _by_topic((m.topic, bytes(m.data)) for m in reader.messages())
    names = [f.path for f in reader.info.files]
    assert names[:len(files)] == files and len(names) - len(files) in (0, 1), names
    assert [f.closed for f in reader.info.files] == [True] * (len(names) - 1) + [False]
    assert reader.info.problem.startswith(names[-1] + ': ')
    closed = {}
    for k, name in enumerate(names[:-1]):
        msgs, _ = _complete(os.path.join(run_dir, name))
        count = sum(map(len, msgs.values()))
        assert count > 0 and reader.info.files[k].count == count
        if k < len(files) - 1:   # closed when metadata.yaml was last written
            assert meta['files'][k]['message_count'] == count
            # Each closed file spans at most max_bag_duration of receive time.
            assert meta['files'][k]['duration']['nanoseconds'] <= 500_000_000
        for topic, data in msgs.items():
            closed.setdefault(topic, []).extend(data)
    for topic, data in closed.items():
        assert got[topic][:len(data)] == data
    left = subprocess.run(['pgrep', '-f', f'params-file {run_dir}'], capture_output=True)
    assert left.stdout == b'', 'nodes left running'


def test_replay_and_report_read_every_file_of_a_split_bag(split_run, tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    out = tmp_path / 'part' / 'part.mcap'
    replay_recorded(split_run, out, '--topics', '/tuna/odom', '--start', 0.5, '--end', 2.5,
                    '--rate', 4, env=env)
    got = [bytes(m.data) for m in RecordingReader(str(out)).messages(['/tuna/odom'])]
    # The recorded odometry of the window, selected with the mcap library file by file: it
    # spans several files of the bag.
    window, spanned = [], set()
    names = _meta(split_run)['relative_file_paths']
    with open(os.path.join(split_run, names[0]), 'rb') as f:
        first = make_reader(f).get_summary().statistics.message_start_time
    for name in names:
        with open(os.path.join(split_run, name), 'rb') as f:
            for _, _, m in make_reader(f).iter_messages(topics=['/tuna/odom']):
                if first + 500_000_000 <= m.log_time <= first + 2_500_000_000:
                    window.append(bytes(m.data))
                    spanned.add(name)
    assert len(spanned) >= 2 and got == window
    p = tuna('report', split_run)
    assert 'report written' in p.stdout
    report = open(os.path.join(split_run, 'report.md')).read()
    assert f'split_0.mcap .. {names[-1]} ({len(names)} files)' in report
    mean = yaml.safe_load(open(os.path.join(split_run, 'summary.yaml')))['mean_speed_mps']
    assert f'mean speed        {mean:.4f} m/s' in report
