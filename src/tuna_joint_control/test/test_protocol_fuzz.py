"""Property-based tests of the frame parser: 10,000 random and mutated byte streams.

Properties: no exception escapes; every accepted frame carries a correct CRC; every valid
frame embedded in noise is found, in order, unless a false frame (a noise header whose CRC
matches by chance, p = 2^-16) swallowed it.
"""

from hypothesis import example, given, HealthCheck, settings, strategies as st
from tuna_joint_control import protocol as p

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow],
                derandomize=False, database=None)


def _check_accepted(frames):
    for f in frames:
        assert p.crc16(f.raw[2:-2]) == int.from_bytes(f.raw[-2:], 'little')
        assert f.raw[:2] == p.START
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
)
# Noise biased towards the start bytes and plausible headers, so false starts are common.
noise = st.lists(st.one_of(st.binary(max_size=40), st.just(p.START),
                           st.just(p.START + bytes([p.VERSION])),
                           st.sampled_from([p.START + bytes([p.VERSION, m, n])
                                            for m, n in p.PAYLOAD_LEN.items()])),
                 max_size=4).map(b''.join)


@settings(max_examples=5000, **SETTINGS)
@given(st.lists(st.tuples(noise, messages, st.integers(0, 65535)), max_size=6), noise,
       st.integers(1, 64))
def test_valid_frames_in_noise_are_all_found(parts, tail, chunk):
    """Every embedded frame is found, in order, except one that a false frame swallowed.

    The noise is biased to plausible headers, so a false header followed by the bytes of a
    real frame passes the 16-bit CRC with probability 2^-16 per false header (hypothesis
    found such a stream in one CI run of 5,000 examples). A parser cannot tell that frame
    from a real one; what must hold is that a sent frame is missing only where an accepted
    frame that was not sent overlaps it, and that such false frames stay rare."""
    stream = bytearray()
    sent = []
    for pre, msg, seq in parts:
        frame = p.encode(msg, seq)
        stream += pre
        sent.append((len(stream), frame))
        stream += frame
    # A stream goes on: padding longer than a frame lets a false start near the end resolve.
    stream += tail + bytes(p.MAX_FRAME)
    parser = p.FrameParser()
    got = []
    for i in range(0, len(stream), chunk):
        got += parser.feed(bytes(stream[i:i + chunk]))
    _check_accepted(got)
    # Where each accepted frame lies: the parser moves forward, so search from the last end.
    spans, pos = [], 0
    for f in got:
        start = bytes(stream).find(f.raw, pos)
        assert start >= 0
        spans.append((start, start + len(f.raw), f.raw))
        pos = start + 1
    found = {(a, raw) for a, _, raw in spans}
    sent_set = set(sent)
    false = [(a, b) for a, b, raw in spans if (a, raw) not in sent_set]
    assert len(false) <= 1, false  # at 2^-16 per false header, two in one stream is a bug
    for start, frame in sent:
        if (start, frame) in found:
            continue
        end = start + len(frame)
        assert any(a < end and start < b for a, b in false), (sent, [raw for *_, raw in spans])


def _occurrences(stream: bytes, f: bytes) -> list:
    """Start of every occurrence of ``f`` in ``stream``, overlapping ones included."""
    out, i = [], stream.find(f)
    while i >= 0:
        out.append(i)
        i = stream.find(f, i + 1)
    return out


@st.composite
def mutated(draw):
    frames = [p.encode(draw(messages), draw(st.integers(0, 65535)))
              for _ in range(draw(st.integers(1, 5)))]
    stream = bytearray(b''.join(frames))
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(['flip', 'insert', 'delete', 'dup']))
        i = draw(st.integers(0, max(0, len(stream) - 1)))
        if kind == 'flip' and stream:
            stream[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == 'insert':
            stream[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif kind == 'delete' and stream:
            del stream[i:i + draw(st.integers(1, 4))]
        elif kind == 'dup':
            stream[i:i] = stream[i:i + draw(st.integers(1, 12))]
    return frames, bytes(stream)


# A CI run's case: a deletion left the third frame's last CRC byte as the fourth's header.
_SHARED = [b'\xa5Z\x01\x04\x05\x00\x00\x00\x00\x00\x00\x00-Z',
           b'\xa5Z\x01\x07\x05\x00\x00\x7f{\xef*\x18h\xa5',
           b'\xa5Z\x01\x04\x05\x01\x00\x00\x00\x00\x00\x00L\xe2']


@settings(max_examples=5000, **SETTINGS)
@given(mutated(), st.integers(1, 64))
@example(case=([_SHARED[0], _SHARED[0], _SHARED[1], _SHARED[2], _SHARED[0]],
               _SHARED[0] * 2 + _SHARED[1] + _SHARED[2][1:] + _SHARED[0]), chunk=4)
def test_mutated_streams_never_raise_nor_pass_a_bad_crc(case, chunk):
    frames, stream = case
    parser = p.FrameParser()
    got = []
    for i in range(0, len(stream), chunk):
        got += parser.feed(stream[i:i + chunk])
    # A mutated frame may still be accepted when its CRC happens to match (a 16-bit CRC lets
    # about 1 in 65536 damaged candidates through); a frame whose CRC is wrong never is.
    _check_accepted(got)
    # Frames that survived untouched and stand alone are found. A frame that shares bytes
    # with another intact one does not stand alone (e.g. a deletion made one frame's last
    # CRC byte the next one's header byte: the parser takes the first, the second is cut).
    intact = [(s, s + len(g)) for g in set(frames) for s in _occurrences(stream, g)]
    for f in frames:
        alone = any(not any(a < s + len(f) and s < b for a, b in intact
                            if (a, b) != (s, s + len(f)))
                    for s in _occurrences(stream, f))
        if alone and f not in [g.raw for g in got]:
            # Only possible if a corrupted frame right before it still waits for bytes.
            rest = parser.feed(bytes(p.MAX_FRAME))
            assert f in [g.raw for g in rest], f
