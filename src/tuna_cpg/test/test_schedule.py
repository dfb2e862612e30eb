"""Gait changes and schedules (tuna_cpg.schedule), ROS-free."""

import math

import pytest
from tuna_cpg import node_params, schedule
from tuna_cpg.cpg import CpgConfig, GaitCommand

FIG17 = GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0), 'cruise')


def test_merge_changes_only_the_keys_given():
    got = schedule.merge(FIG17, {'frequency': 2.0})
    assert got == GaitCommand(2.0, FIG17.phase_lag_rad, FIG17.amplitudes, FIG17.offsets,
                              'cruise')
    got = schedule.merge(got, {'offsets': [0.1, 0.0, -0.1], 'drive_mode': 'burst'})
    assert got.frequency_hz == 2.0 and got.amplitudes == FIG17.amplitudes
    assert got.offsets == (0.1, 0.0, -0.1) and got.drive_mode == 'burst'
    assert schedule.merge(FIG17, {}) == FIG17
    assert schedule.command_values(FIG17)['phase_lag'] == FIG17.phase_lag_rad


@pytest.mark.parametrize('changes,needle', [
    ({'speed': 1.0}, "unknown gait key 'speed'"),
    ({'frequency': float('nan')}, 'frequency must be a finite number'),
    ({'amplitudes': 0.2}, 'amplitudes must be a list'),
    ({'offsets': []}, 'offsets must be a list'),
    ({'drive_mode': 'turbo'}, 'drive_mode must be one of cruise, burst'),
])
def test_a_change_that_cannot_be_merged_says_why(changes, needle):
    with pytest.raises(ValueError, match=needle):
        schedule.merge(FIG17, changes)


def _entries(items):
    entries, why = schedule.parse(items)
    assert why == []
    return entries


def test_a_valid_schedule_has_no_problems_and_its_segments():
    entries = _entries([{'at': 6.0, 'gait': {'frequency': 2.0}},
                        {'at': 12.0, 'heading': 0.5},
                        {'at': 15.0, 'gait': {'amplitudes': [0.2, 0.2, 0.1]},
                         'heading': 'off'}])
    assert schedule.problems(entries, FIG17, CpgConfig(), end=20.0) == []
    segs = schedule.segments(entries, FIG17, end=20.0)
    assert [(s.start, s.end, s.entry) for s in segs] == [
        (0.0, 6.0, 0), (6.0, 12.0, 1), (12.0, 15.0, 2), (15.0, 20.0, 3)]
    assert segs[1].gait.frequency_hz == 2.0 and segs[1].heading.mode == 'off'
    assert segs[2].gait.frequency_hz == 2.0 and segs[2].heading == schedule.Heading(
        'heading', 0.5)
    assert segs[3].gait.amplitudes == (0.2, 0.2, 0.1) and segs[3].heading.mode == 'off'
    assert segs[3].gait.frequency_hz == 2.0   # the earlier change stays


def test_problems_name_the_entry_and_the_reason():
    entries = _entries([{'at': 6.0, 'gait': {'frequency': 2.0}},
                        {'at': 6.0, 'heading': 0.1},
                        {'at': 4.0, 'gait': {'offsets': [0.4, 0.0, 0.0]}},
                        {'at': 30.0, 'gait': {'frequency': 8.5}}])
    why = schedule.problems(entries, FIG17, CpgConfig(), end=20.0)
    assert 'schedule entry 2 (at 6 s): times must increase (the entry before is at 6 s)' in why
    assert any(w.startswith('schedule entry 3 (at 4 s): times must increase') for w in why)
    # The merged gait, with the cpg's own check: the offset alone is fine, not with 0.26 rad.
    assert any(w.startswith('schedule entry 3 (at 4 s): the cpg would refuse the gait: joint 1')
               for w in why)
    assert 'schedule entry 4 (at 30 s): not before the end of the run (20 s)' in why
    assert any(w.startswith('schedule entry 4') and 'frequency' in w for w in why)
    # An open-ended run (no end) has no last time.
    assert not any('end of the run' in w for w in schedule.problems(entries, FIG17))


def test_a_refused_gait_stays_refused_for_the_entries_after_it():
    # Each entry is checked on the gait the ones before it lead to.
    entries = _entries([{'at': 1.0, 'gait': {'amplitudes': [0.1, 0.1, 0.1]}},
                        {'at': 2.0, 'gait': {'offsets': [0.45, 0.0, 0.0]}},
                        {'at': 3.0, 'gait': {'amplitudes': [0.26, 0.26, 0.12]}}])
    why = schedule.problems(entries, FIG17, CpgConfig())
    assert len(why) == 1 and why[0].startswith('schedule entry 3 (at 3 s)'), why


@pytest.mark.parametrize('items,needle', [
    ({'at': 1.0}, 'must be a list'),
    ([3.0], 'schedule entry 1 must be a mapping'),
    ([{'at': 'soon', 'heading': 0.1}], 'at must be a time'),
    ([{'at': 1.0, 'heading': 'left'}], 'heading must be a number'),
    ([{'at': 1.0, 'heading': -3.5}], 'heading must be a number'),
    ([{'at': 1.0, 'gait': [2.0]}], 'gait must be a mapping'),
    ([{'at': 1.0}], 'changes nothing'),
    ([{'at': 1.0, 'heading': 0.1, 'when': 2}], "unknown key(s) 'when'"),
])
def test_malformed_entries_are_named(items, needle):
    _, why = schedule.parse(items)
    assert any(needle in w for w in why), why


def test_json_round_trip_and_the_nodes_check():
    items = [{'at': 0.5, 'gait': {'frequency': 2.0, 'drive_mode': 'burst'}},
             {'at': 1.5, 'heading': 'off'}, {'at': 2.0, 'heading': -0.25}]
    text = schedule.to_json(_entries(items))
    assert schedule.from_json(text) == (_entries(items), [])
    assert schedule.to_json([]) == '' and schedule.from_json('') == ([], [])
    assert schedule.from_json('[{')[1][0].startswith('the schedule is not valid JSON')
    # The cpg node's check of its parameter (what tuna run asks before a start).
    assert node_params.problems({'schedule': text}) == []
    bad = schedule.to_json(_entries([{'at': 1.0, 'gait': {'frequency': 8.5}}]))
    assert any('schedule entry 1' in w for w in node_params.problems({'schedule': bad}))
    assert node_params.CPG['schedule'].problem(text) == ''


def test_due_hands_out_each_entry_once_at_its_time_in_integer_ns():
    # 0.1 + 0.2 s as a sum of control periods is not 0.3 in floats; in ns it is.
    s = schedule.Schedule(_entries([{'at': 0.0, 'heading': 0.1}, {'at': 0.3, 'heading': 0.2},
                                    {'at': 0.3 + 1e-3, 'heading': 0.3}]))
    assert [i for i, _ in s.due(0)] == [1]
    assert s.due(0) == [] and len(s) == 2
    assert s.due(299_999_999) == []
    assert [i for i, _ in s.due(300_000_000)] == [2]
    assert [i for i, _ in s.due(10_000_000_000)] == [3] and len(s) == 0
