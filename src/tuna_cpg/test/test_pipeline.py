"""The gait pipeline (ROS-free): what the cpg node and the sweep's stack both run."""

import math

import pytest
from tuna_cpg.cpg import GaitCommand
from tuna_cpg.node_params import pipeline_config
from tuna_cpg.pipeline import GaitPipeline, PipelineConfig
from tuna_cpg.schedule import parse

MS = 1_000_000


def _pipeline(**values) -> GaitPipeline:
    cfg, cmd = pipeline_config(values)
    return GaitPipeline(cfg, cmd)


def _run(pipe: GaitPipeline, steps: int, feed=None):
    out = []
    for k in range(steps):
        if feed:
            feed(pipe, k)
        out.append([(r.angle, r.velocity) for r in pipe.step(k * 10 * MS).refs])
    return out


def test_estimates_count_by_stamp_not_by_arrival():
    # The same estimates, handed in early or just in time and in any order, give the same
    # references: they are used estimate_delay after their stamp, in (stamp, joint) order.
    est = [(j, k * 10 * MS, 0.2 + 0.01 * j + 0.001 * k, 0.1 * k, True)
           for k in range(0, 200, 10) for j in (1, 2, 3)]

    def early(pipe, k):
        if k == 0:
            for e in reversed(est):
                pipe.add_estimate(*e)

    def on_time(pipe, k):
        for e in est:
            if e[1] == k * 10 * MS:
                pipe.add_estimate(*e)

    a = _run(_pipeline(swing_correction=True), 250, early)
    b = _run(_pipeline(swing_correction=True), 250, on_time)
    c = _run(_pipeline(swing_correction=True), 250)
    assert a == b
    assert a != c   # the estimates did change the references


def test_a_late_estimate_changes_the_result_only_when_past_its_delay():
    def late(delay_steps):
        def feed(pipe, k):
            if k == 100 + delay_steps:
                pipe.add_estimate(1, 100 * 10 * MS, 0.3, 0.5, True)
        return feed
    # Delivered 4 steps (40 ms) late, within the 50 ms delay: the same as on time.
    assert _run(_pipeline(swing_correction=True), 200, late(0)) == \
        _run(_pipeline(swing_correction=True), 200, late(4))


def test_schedule_entries_apply_at_their_time_and_repeat_times_change_nothing():
    entries, why = parse([{'at': 0.5, 'gait': {'frequency': 2.0}}])
    assert not why
    cfg, cmd = pipeline_config({})
    cfg.schedule = entries
    pipe = GaitPipeline(cfg, cmd)
    events = []
    for k in range(100):
        step = pipe.step(k * 10 * MS)
        events += step.events
        if k == 60:
            assert pipe.step(k * 10 * MS) is None and pipe.step((k - 1) * 10 * MS) is None
    assert [(e.index, e.t_ns, e.changed) for e in events] == [(1, 500 * MS, True)]
    assert pipe.command.frequency_hz == 2.0


def test_references_are_subsampled_to_the_rate_and_bad_configs_refused():
    # A 100 Hz clock, references at 40 Hz: 40-41 in 0.99 s (both ends), none closer than one tick
    # to another.
    pipe = _pipeline(rate=40.0)
    got = [k for k in range(100) if pipe.step(k * 10 * MS).refs is not None]
    assert len(got) in (40, 41) and min(b - a for a, b in zip(got, got[1:])) >= 2
    with pytest.raises(ValueError, match='turn_sign'):
        GaitPipeline(PipelineConfig(turn_sign=0.5),
                     GaitCommand(1.0, 0.0, (0.1,) * 3, (0.0,) * 3))
    with pytest.raises(ValueError, match='heading mode'):
        _pipeline().set_heading('sideways')


def test_heading_off_returns_the_offsets_to_the_command():
    pipe = _pipeline()
    pipe.set_heading('heading', target=0.5)
    for k in range(300):
        pipe.add_gyro(k * 10 * MS, 0.3)
        pipe.step(k * 10 * MS)
    biased = [r.offset for r in pipe.step(300 * 10 * MS).refs]
    pipe.set_heading('off')
    for k in range(301, 500):
        last = pipe.step(k * 10 * MS).refs
    assert any(abs(b) > 1e-3 for b in biased)
    assert all(abs(r.offset) < 1e-6 for r in last) and math.isfinite(last[0].angle)
