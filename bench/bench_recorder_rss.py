"""The recorder's memory over a long run, with and without splitting the bag.

Runs `tuna run` (the default gait, lockstep) twice for the same simulated time, once as one
file and once split (--max-bag-duration), and samples the recorder process's resident set
(VmRSS of /proc/PID/status) every --every s of wall time. Prints, for each run, the RSS after
the first tenth of the run, the largest and the last, the files written and the bag's size, and
the ratio of the runs' growth. The recorder keeps the open file's chunk and message indexes
until the file closes (its summary), so without a split they grow with the run.

    TUNA_DEV=1 scripts/with-env python bench/bench_recorder_rss.py [--duration 60] [--split 10]

With --writer RUN_FOLDER, the recorder's writer alone (bagfile.RecordingWriter, no graph) in
this process: the run's messages written again and again, shifted in time, for --hours of
recorded time, a chunk closed every --chunk-every s of it (the recorder closes one every 0.5 s
of wall time), once as one file and once split; the process's RSS growth per recorded hour.

    TUNA_DEV=1 scripts/with-env python bench/bench_recorder_rss.py --writer runs/NAME --hours 1
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNA = os.path.join(ROOT, 'tuna')
DOMAIN_BASE = 190   # domains 190.. are this bench's
sys.path.insert(0, os.path.join(ROOT, 'tests'))
from procs import node_pids, proc_sample  # noqa: E402


def _rss_kib(pid: int) -> int:
    sample = proc_sample(pid)
    return sample[0] // 1024 if sample else 0


def run(name: str, runs: str, duration: float, domain: int, every: float, extra) -> dict:
    run_dir = os.path.join(runs, name)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([TUNA, 'run', '--duration', str(duration), '--name', name,
                             '--runs-dir', runs, '--domain-id', str(domain), '--no-status',
                             *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, env=env)
    samples = []
    pid = None
    t0 = time.monotonic()
    while proc.poll() is None:
        pid = pid or node_pids(run_dir).get('recorder')
        if pid:
            try:
                samples.append((time.monotonic() - t0, _rss_kib(pid)))
            except OSError:
                pass   # it has ended
        time.sleep(every)
    err = proc.stderr.read()
    if proc.returncode != 0 or not samples:
        sys.stderr.write(err)
        raise SystemExit(f'{name}: tuna run exited with {proc.returncode}')
    files = sorted(f for f in os.listdir(run_dir) if f.endswith('.mcap'))
    size = sum(os.path.getsize(os.path.join(run_dir, f)) for f in files)
    early = samples[max(0, len(samples) // 10 - 1)][1]
    return {'early': early, 'max': max(s for _, s in samples), 'last': samples[-1][1],
            'files': len(files), 'size': size, 'wall': time.monotonic() - t0}


def writer_only(run_dir: str, hours: float, chunk_every: float, split: float) -> None:
    import gc
    from tuna_bringup.bagfile import parse_qos_yaml, RecordingReader, RecordingWriter
    reader = RecordingReader(run_dir)
    msgs = [(m.topic, m.data, m.log_time_ns) for m in reader.messages()]
    info = reader.info
    start = info.start_ns
    span = (info.end_ns - info.start_ns) + 10_000_000
    reps = int(hours * 3600e9 // span)
    print(f'writer alone: {len(msgs)} messages of {span / 1e9:.2f} s of {run_dir}, '
          f'{reps} times ({reps * span / 3600e9:.2f} h), a chunk every {chunk_every:g} s')
    for label, limit in (('one file', 0.0), (f'split {split:g} s', split)):
        out = tempfile.mkdtemp(prefix='bench-writer-')
        w = RecordingWriter(os.path.join(out, 'w.mcap'), flush_period_ns=1 << 62,
                            max_bag_duration_ns=int(limit * 1e9))
        for topic, st in info.topics.items():
            w.add_topic(topic, st.type, info.schemas.get(st.type, ''),
                        parse_qos_yaml(info.qos.get(topic, '')))
        gc.collect()
        rss0 = _rss_kib(os.getpid())
        next_chunk = chunk_every * 1e9
        t0 = time.monotonic()
        for k in range(reps):
            base = k * span
            for topic, data, t in msgs:
                t += base - start
                w.write(topic, data, t)
                if t >= next_chunk:
                    w._flush()   # what the recorder's flush timer does
                    next_chunk += chunk_every * 1e9
        gc.collect()
        rss1 = _rss_kib(os.getpid())
        w.finish()
        size = sum(os.path.getsize(os.path.join(out, f)) for f in os.listdir(out))
        print(f'{label:12} RSS {rss0} -> {rss1} KiB: {(rss1 - rss0) / hours / 1024:7.1f} MiB '
              f'per recorded hour; {len(w.files)} files, {size / 1e6:.0f} MB, '
              f'{time.monotonic() - t0:.0f} s')
        for f in os.listdir(out):
            os.remove(os.path.join(out, f))
        os.rmdir(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0, help='simulated s per run')
    ap.add_argument('--split', type=float, default=10.0, help='max_bag_duration, s')
    ap.add_argument('--every', type=float, default=1.0, help='RSS sample period, wall s')
    ap.add_argument('--writer', metavar='RUN_FOLDER', help='the writer alone, on this run')
    ap.add_argument('--hours', type=float, default=0.25, help='--writer: recorded hours')
    ap.add_argument('--chunk-every', type=float, default=0.25,
                    help='--writer: recorded s between chunks')
    a = ap.parse_args()
    if a.writer:
        writer_only(a.writer, a.hours, a.chunk_every, a.split)
        return 0
    runs = tempfile.mkdtemp(prefix='bench-rss-')
    res = {'one file': run('one', runs, a.duration, DOMAIN_BASE, a.every, []),
           f'split {a.split:g} s': run('split', runs, a.duration, DOMAIN_BASE + 1, a.every,
                                       ['--max-bag-duration', str(a.split)])}
    print(f'recorder RSS over a {a.duration:g} s lockstep run (VmRSS, KiB)')
    print(f'{"":12} {"after 1/10":>11} {"max":>8} {"last":>8} {"growth":>8} {"files":>6} '
          f'{"bag MB":>7} {"wall s":>7}')
    for label, r in res.items():
        print(f'{label:12} {r["early"]:>11} {r["max"]:>8} {r["last"]:>8} '
              f'{r["max"] - r["early"]:>8} {r["files"]:>6} {r["size"] / 1e6:>7.2f} '
              f'{r["wall"]:>7.1f}')
    one, split = res['one file'], list(res.values())[1]
    g1, g2 = one['max'] - one['early'], split['max'] - split['early']
    print(f'growth ratio one file / split: {g1 / g2:.2f}' if g2 > 0 else
          f'growth one file {g1} KiB, split {g2} KiB')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
