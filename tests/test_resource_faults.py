"""Resource faults through the real launcher: a disk that fills up while recording."""

import os
import subprocess

from conftest import next_domain, tuna
import pytest

SMALL_FS = 700 * 1024   # bytes: full after a few seconds of the default run's recording


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of SMALL_FS bytes (needs root, as CI has here: a missing privilege fails)."""
    mnt = tmp_path / 'small'
    mnt.mkdir()
    assert os.geteuid() == 0, 'mounting the small filesystem needs root'
    subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={SMALL_FS}', 'tmpfs', str(mnt)],
                   check=True)
    try:
        yield mnt
    finally:
        subprocess.run(['umount', '-l', str(mnt)], check=False)


def test_a_full_disk_stops_the_graph_with_the_reason_and_keeps_the_recording(small_disk):
    from tuna_bringup.bagfile import RecordingReader, stamp_from_cdr
    p = tuna('run', '--duration', 60, '--name', 'full', '--runs-dir', small_disk,
             '--domain-id', next_domain(), '--no-status', check=False, timeout=180)
    run_dir = small_disk / 'full'
    assert p.returncode == 1, p.stderr
    # The reason, from the recorder's last status (its own log is on the full disk).
    assert 'the recorder could not write' in p.stderr, p.stderr
    assert 'No space left on device' in p.stderr, p.stderr
    kept = float(p.stderr.split('messages up to log time ')[1].split(' s')[0])
    # The graph stopped well before its 60 s, every node with it.
    assert 'simulated time' not in p.stderr.split('could not write')[0]
    left = subprocess.run(['pgrep', '-f', f'params-file {run_dir}'], capture_output=True)
    assert left.stdout == b'', 'nodes left running after the recorder failed'
    # Readable at least up to the last flush the recorder reported (in log time: the
    # recorder's clock, which a backlog of /clock messages on a loaded machine can run ahead
    # of: a CI run kept /clock up to 11.89 s at log time 12.77 s), /clock without a gap, and
    # said to be unclosed.
    msgs = list(RecordingReader(str(run_dir / 'full.mcap')).messages())
    assert max(m.log_time_ns for m in msgs) * 1e-9 >= kept - 0.0005   # printed to 1 ms
    clock = [stamp_from_cdr(m.data) for m in msgs if m.topic == '/clock']
    assert len(clock) > 100 and clock == [k * 10_000_000 for k in range(len(clock))]
    assert 'NO: the file was not closed' in tuna('info', run_dir / 'full.mcap').stdout
    # The summary is printed from what was kept, and not saving it is said.
    assert 'tuna run summary' in p.stdout
    assert 'could not save the summary' in p.stderr
