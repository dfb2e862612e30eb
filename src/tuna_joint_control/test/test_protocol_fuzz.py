"""Property-based tests of the frame parser: 10,000 random and mutated byte streams, and its
false acceptance measured at reduced check width.

Properties: no exception escapes; every accepted frame was sent; every valid frame embedded in
noise is found, in order, and nothing else; in a mutated stream every frame that survived
intact is found unless the sequence rules drop it (a copy of a frame already delivered). A
false frame (a noise header whose 32-bit CRC matches by chance) has probability 2^-32 per false
candidate: this test examines about 10^5 of them per run. Cut to 8 bits, the same property
fails at once (test_the_noise_property_fails_at_8_bits): it can tell.

Failing examples are kept: hypothesis' example database is the folder ``hypothesis-db`` next to
this file, inside the repository, so a failing stream found by any run is replayed first by
every later run here until it passes (and can be committed for CI). Its entries are keyed by
the test's source, so every failure found (in CI, ``print_blob`` prints its blob and the
falsifying example is printed) also becomes an explicit ``@example`` below, which a clean
clone replays whatever is edited.
"""

import os
import random

from hypothesis import example, given, HealthCheck, Phase, settings, strategies as st
from hypothesis.database import DirectoryBasedExampleDatabase
import pytest
from tuna_joint_control import protocol as p

DB = DirectoryBasedExampleDatabase(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                'hypothesis-db'))
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow],
                derandomize=False, database=DB, print_blob=True)
CHECK8 = p.CHECK.truncated(1)


def _check_accepted(frames, check=p.CHECK):
    for f in frames:
        assert check.func(f.raw[2:-check.size]) == int.from_bytes(f.raw[-check.size:],
                                                                  'little')
        assert f.raw[:2] == p.START and f.raw[2] == p.VERSION
        assert len(f.payload) == p.PAYLOAD_LEN[f.msg_id]
        f.message()  # decodes


messages = st.one_of(
    st.builds(p.Heartbeat, st.integers(0, 2 ** 32 - 1), st.integers(0, 255)),
    st.builds(p.ErrorReport, st.integers(0, 255), st.integers(0, 65535), st.integers(0, 65535)),
    st.builds(p.Telemetry, st.integers(0, 2 ** 32 - 1),
              st.tuples(*[st.integers(0, 4095)] * 3),
              st.tuples(*[st.integers(-32768, 32767)] * 3),
              st.tuples(*[st.integers(-32768, 32767)] * 3),
              st.tuples(*[st.integers(-32768, 32767)] * 3),
              st.integers(0, 65535), st.integers(0, 65535), st.integers(0, 65535)),
    st.builds(p.CoilCommand, st.tuples(*[st.floats(-32.0, 32.0)] * 3),
              st.tuples(*[st.booleans()] * 3), st.integers(0, 1)),
    st.builds(p.StepCommand, st.integers(0, 2 ** 32 - 1),
              st.builds(p.CoilCommand, st.tuples(*[st.floats(-32.0, 32.0)] * 3),
                        st.tuples(*[st.booleans()] * 3), st.integers(0, 1))),
    # Few sessions, so a HELLO sometimes continues its session and sometimes starts a new one.
    st.builds(p.Hello, st.integers(0, 2), st.integers(0, 1)),
)
# Noise biased towards the start bytes and plausible headers, so false starts are common.
noise = st.lists(st.one_of(st.binary(max_size=40), st.just(p.START),
                           st.just(p.START + bytes([p.VERSION])),
                           st.sampled_from([p.START + bytes([p.VERSION, m, n])
                                            for m, n in p.PAYLOAD_LEN.items()])),
                 max_size=4).map(b''.join)


def _numbered(msgs, first, steps, check=p.CHECK):
    """Frames of msgs numbered as a sender does: per id from ``first``, +step (gaps when
    step > 1); also the number of lost frames a receiver should count (a HELLO of a new
    session restarts the count, as in the protocol)."""
    last, frames, lost, session, seen = {}, [], 0, None, set()
    for msg, step in zip(msgs, steps):
        mid, payload = p.encode_payload(msg)
        if mid == p.MSG_HELLO and msg.session != session:
            session, seen = msg.session, set()   # the receiver forgets the numbering
        seq = (last[mid] + step) % 65536 if mid in last else first
        if mid in seen:
            lost += step - 1
        seen.add(mid)
        last[mid] = seq
        frames.append(p.encode_frame(mid, seq, payload, check))
    return frames, lost


def _noise_property(parts, tail, chunk, first, check):
    stream = bytearray()
    sent = []
    frames, lost = _numbered([m for _, m, _ in parts], first, [s for *_, s in parts], check)
    for (pre, _, _), frame in zip(parts, frames):
        stream += pre
        sent.append((len(stream), frame))
        stream += frame
    # A stream goes on: padding longer than a frame lets a false start near the end resolve.
    stream += tail + bytes(p.MAX_FRAME)
    parser = p.FrameParser(check=check)
    got = []
    for i in range(0, len(stream), chunk):
        got += parser.feed(bytes(stream[i:i + chunk]))
    _check_accepted(got, check)
    # Where each accepted frame lies: the parser moves forward, so search from the last end.
    spans, pos = [], 0
    for f in got:
        start = bytes(stream).find(f.raw, pos)
        assert start >= 0
        spans.append((start, f.raw))
        pos = start + 1
    false = [s for s in spans if s not in sent]
    assert not false, f'false frames accepted: {false}'
    assert spans == sent, 'a sent frame was not found'
    s = parser.stats
    assert s.seq_duplicates == s.seq_stale == s.seq_resyncs == 0, 'sequence counters'
    assert s.lost_frames == lost, 'sequence counters'


@settings(max_examples=5000, **SETTINGS)
@given(st.lists(st.tuples(noise, messages, st.integers(1, 3)), max_size=6), noise,
       st.integers(1, 64), st.integers(0, 65535))
def test_valid_frames_in_noise_are_all_found_and_nothing_else(parts, tail, chunk, first):
    """Every embedded frame is found, in order, and no other: every accepted frame was sent.

    The noise is biased to plausible headers; a false header whose candidate passes the check
    has probability 2^-32 (CRC-32C), so none is allowed. Sequence gaps (step > 1) are counted
    exactly; nothing here is a duplicate or stale."""
    _noise_property(parts, tail, chunk, first, p.CHECK)


def test_the_noise_property_fails_at_8_bits():
    """The same property with the check cut to 8 bits: hypothesis finds a false frame (or a
    real one swallowed by one) within its examples, so the property can fail."""

    @settings(max_examples=3000, deadline=None, derandomize=True, database=None,
              phases=[Phase.generate], suppress_health_check=[HealthCheck.too_slow])
    @given(st.lists(st.tuples(noise, messages, st.integers(1, 3)), max_size=6), noise,
           st.integers(1, 64), st.integers(0, 65535))
    def at_8_bits(parts, tail, chunk, first):
        _noise_property(parts, tail, chunk, first, CHECK8)

    with pytest.raises(AssertionError,
                       match='false frames accepted|was not found|sequence counters'):
        at_8_bits()


def _occurrences(stream: bytes, f: bytes) -> list:
    """Start of every occurrence of ``f`` in ``stream``, overlapping ones included."""
    out, i = [], stream.find(f)
    while i >= 0:
        out.append(i)
        i = stream.find(f, i + 1)
    return out


@st.composite
def mutated(draw):
    n = draw(st.integers(1, 5))
    msgs = [draw(messages) for _ in range(n)]
    frames, _ = _numbered(msgs, draw(st.integers(0, 65535)),
                          [draw(st.integers(1, 3)) for _ in range(n)])
    stream = bytearray(b''.join(frames))
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(['flip', 'insert', 'delete', 'dup', 'repeat']))
        i = draw(st.integers(0, max(0, len(stream) - 1)))
        if kind == 'flip' and stream:
            stream[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == 'insert':
            stream[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif kind == 'delete' and stream:
            del stream[i:i + draw(st.integers(1, 4))]
        elif kind == 'dup':
            stream[i:i] = stream[i:i + draw(st.integers(1, 12))]
        elif kind == 'repeat':   # a whole frame again, somewhere (a replayed frame)
            stream[i:i] = draw(st.sampled_from(frames))
    return frames, bytes(stream)


def _shared_case():
    """A CI run's case (found with protocol v1), in v2 frames: a deletion left the third
    frame's last CRC byte (0xA5) as the fourth's first start byte; the first frame thrice."""
    hb0, hb1 = p.encode(p.Heartbeat(0), 0), p.encode(p.Heartbeat(0), 1)
    err = next(f for c in range(65536) for f in [p.encode(p.ErrorReport(0x7F, 0, c), 0)]
               if f[-1] == p.START[0])
    return [hb0, hb0, err, hb1, hb0], hb0 * 2 + err + hb1[1:] + hb0


def _replayed_case():
    """Found by this test (v2): frame 3 replayed before frames 0-3. 3 anchors, 0 and 1 are
    stale, 2 completes a run of three and re-anchors, so 3 is delivered again (allowed: the
    sender looks restarted; the run rule is what follows a board whose HELLO was lost)."""
    hb = [p.encode(p.Heartbeat(0), s) for s in range(4)]
    return hb, hb[3] + b''.join(hb)


def _newer(a: int, b: int) -> bool:
    """Sequence number a is newer than b (the protocol's window: half the circle ahead)."""
    return 0 < (a - b) % 65536 < 32768


@settings(max_examples=5000, **SETTINGS)
@given(mutated(), st.integers(1, 64))
@example(case=_shared_case(), chunk=4)
@example(case=_replayed_case(), chunk=1)
def test_mutated_streams_deliver_only_sent_frames_once(case, chunk):
    frames, stream = case
    parser = p.FrameParser()
    got = []
    for i in range(0, len(stream), chunk):
        got += parser.feed(stream[i:i + chunk])
    got += parser.feed(bytes(p.MAX_FRAME))   # resolve a candidate that waits for bytes
    _check_accepted(got)
    raws = [f.raw for f in got]
    assert set(raws) <= set(frames), 'a frame that was not sent was accepted'
    # Where each delivered frame lies (in order), and the HELLO sessions in between.
    where, pos = [], 0
    for r in raws:
        where.append(stream.find(r, pos))
        pos = where[-1] + 1
    # Delivered twice only across a HELLO that started a new session, or across a re-anchoring
    # of its id (RESYNC_RUN stale frames in a row: then a delivered frame is not newer than
    # the one of its id before it): the rules' two ways to follow a sender that restarted.
    session, since, last = None, {}, {}
    for f in got:
        if f.msg_id == p.MSG_HELLO and f.message().session != session:
            session, since, last = f.message().session, {}, {}
        if f.msg_id in last and not _newer(f.seq, last[f.msg_id]):
            since = {r: mid for r, mid in since.items() if mid != f.msg_id}
        assert f.raw not in since, 'a frame was delivered twice within one session'
        since[f.raw] = f.msg_id
        last[f.msg_id] = f.seq
    # Frames that survived untouched and stand alone are found, unless the sequence rules
    # drop them: a frame of the same id not older was delivered before it. A frame that
    # shares bytes with another intact one does not stand alone (e.g. a deletion made one
    # frame's last CRC byte the next one's header byte: the parser takes the first).
    intact = [(s, s + len(g)) for g in set(frames) for s in _occurrences(stream, g)]
    for f in frames:
        for s in _occurrences(stream, f):
            alone = not any(a < s + len(f) and s < b for a, b in intact
                            if (a, b) != (s, s + len(f)))
            if not alone or s in where:
                continue
            fid, fseq = f[3], f[5] | f[6] << 8
            assert any(g.msg_id == fid and not _newer(fseq, g.seq) and w < s
                       for g, w in zip(got, where)), (f, s)


def _false_candidates(n: int, check: p.FrameCheck, seed: int) -> bytes:
    """n false candidates back to back: a valid header (version, id, its length, sequence
    numbers increasing per id), then random payload and check bytes."""
    rng = random.Random(seed)
    ids = sorted(p.PAYLOAD_LEN)
    out = bytearray()
    for k in range(n):
        mid = rng.choice(ids)
        length = p.PAYLOAD_LEN[mid]
        out += p.START + bytes([p.VERSION, mid, length]) + (k % p.SEQ_MOD).to_bytes(2, 'little')
        out += rng.randbytes(length + check.size)
    return bytes(out)


def measure_false_acceptance(n: int, check: p.FrameCheck, seed: int = 1):
    """(candidates checked, accepted) by a parser fed n false candidates."""
    parser = p.FrameParser(check=check)
    data = _false_candidates(n, check, seed)
    accepted = 0
    for i in range(0, len(data), 4096):
        accepted += len(parser.feed(data[i:i + 4096]))
    accepted += len(parser.feed(bytes(p.MAX_FRAME)))
    s = parser.stats
    assert s.seq_duplicates == s.seq_stale == 0   # every check pass is delivered
    return s.bad_crc + accepted, accepted


def test_false_acceptance_at_8_bits_is_one_in_256():
    """The parser's logic at reduced width: a candidate passes with probability 2^-width.
    Measured at 8 bits (40,000 candidates: 156 expected); the same logic at 32 bits gives
    2^-32 per candidate (docs/protocol.md, bench/bench_protocol.py for 16 and 32 bits)."""
    checked, accepted = measure_false_acceptance(40_000, CHECK8)
    expected = checked / 256
    sd = (checked * (1 / 256) * (255 / 256)) ** 0.5
    print(f'\n8-bit check: {accepted} of {checked} false candidates accepted '
          f'({accepted / checked:.2e}; 2^-8 = {1 / 256:.2e})')
    assert checked >= 40_000
    assert abs(accepted - expected) < 5 * sd, (accepted, expected)


def test_no_false_candidate_passes_the_full_check():
    """100,000 false candidates at full width: 2.3e-5 acceptances expected, none seen (a
    fixed seed: the stream is the same on every run)."""
    checked, accepted = measure_false_acceptance(100_000, p.CHECK)
    assert checked >= 100_000 and accepted == 0
