"""The frame check of the serial protocol, measured (docs/protocol.md, "Frame check").

1. False acceptance: the parser is fed N false candidates back to back (valid v2 headers,
   random payload and check bytes) with the check at full width (CRC-32C) and cut to its low
   16 and 8 bits (FrameCheck.truncated: the same parser logic, a weaker check). Prints the
   accepted fraction against 2^-width.
2. Cost (CPU time, best of five): CRC-32C per frame (pure Python) against the v1 CRC-16 and
   zlib's CRC-32 (C), and the parser's CPU per second of board output at 100 Hz and 1 kHz.
3. Error detection at our frame lengths: the smallest number of flipped bits a CRC misses
   (its Hamming distance), for CRC-32C and CRC-32/ISO-HDLC, over the longest frame (TELEMETRY:
   39 covered bytes + 4 check bytes), by counting the undetectable error patterns of 2 to 6
   bits exactly (numpy, the syndromes x^i mod g).

    scripts/with-env python bench/bench_protocol.py [--candidates N] [--seed S]
"""

import argparse
import random
import time
import timeit
import zlib

import numpy as np
from tuna_joint_control import protocol as p


def false_candidates(n: int, check: p.FrameCheck, seed: int) -> bytes:
    rng = random.Random(seed)
    ids = sorted(p.PAYLOAD_LEN)
    out = bytearray()
    for k in range(n):
        mid = rng.choice(ids)
        length = p.PAYLOAD_LEN[mid]
        out += p.START + bytes([p.VERSION, mid, length]) + (k % p.SEQ_MOD).to_bytes(2, 'little')
        out += rng.randbytes(length + check.size)
    return bytes(out)


def false_acceptance(n: int, check: p.FrameCheck, seed: int):
    parser = p.FrameParser(check=check)
    data = false_candidates(n, check, seed)
    t0 = time.process_time()
    accepted = 0
    for i in range(0, len(data), 65536):
        accepted += len(parser.feed(data[i:i + 65536]))
    accepted += len(parser.feed(bytes(p.MAX_FRAME)))
    cpu = time.process_time() - t0
    s = parser.stats
    passed = accepted + s.seq_duplicates + s.seq_stale
    return s.bad_crc + passed, passed, cpu


def per_call_us(f, data: bytes, number: int = 20000) -> float:
    """CPU time per call (process time: the machine is shared), best of 5."""
    t = timeit.Timer(lambda: f(data), timer=time.process_time)
    return min(t.repeat(number=number, repeat=5)) / number * 1e6


def board_second(hz: int) -> bytes:
    """One second of what the emulated board sends at hz telemetry (with ground truth)."""
    seq = p.Sequencer()
    out = bytearray()
    for k in range(hz):
        out += seq.frame(p.Telemetry(k * 1000, (2048,) * 3, (1, 2, 3), (4, 5, 16384),
                                     (100, 200, 300), 13500, 1, k))
        out += seq.frame(p.GroundTruth(k * 1000, (0.1, 0.2, 0.3), (0.01, 0.02, 0.03)))
    for k in range(10):
        out += seq.frame(p.Heartbeat(k * 100000, 1))
    return bytes(out)


def syndromes(poly: int, bits: int) -> np.ndarray:
    """x^i mod g(x) for i < bits, g = x^32 + poly (normal form)."""
    s, out = 1, []
    for _ in range(bits):
        out.append(s)
        s <<= 1
        if s >> 32:
            s ^= (1 << 32) | poly
    return np.array(out, dtype=np.uint32)


def undetected(poly: int, bits: int) -> dict:
    """Number of undetectable error patterns of weight 2..6 in a codeword of ``bits`` bits
    (exact up to the first weight that has any; the later ones are then not computed)."""
    s = syndromes(poly, bits)
    counts = {}
    dup2 = bits - len(np.unique(s))
    counts[2] = dup2
    if dup2:
        return counts
    iu, ju = np.triu_indices(bits, 1)
    pairs = s[iu] ^ s[ju]
    counts[3] = int(np.isin(pairs, s).sum()) // 3
    if counts[3]:
        return counts
    up, cnt = np.unique(pairs, return_counts=True)
    counts[4] = int((cnt * (cnt - 1) // 2).sum()) // 3   # a 4-pattern splits 3 ways in pairs
    if counts[4]:
        return counts
    triples = np.concatenate([s[b + 1:] ^ (s[a] ^ s[b]) for a in range(bits)
                              for b in range(a + 1, bits - 1)])
    counts[5] = int(np.isin(triples, up).sum()) // 10   # 10 ways: 3 + 2 of 5
    if counts[5]:
        return counts
    _, cnt = np.unique(triples, return_counts=True)
    counts[6] = int((cnt * (cnt - 1) // 2).sum()) // 10   # 10 ways: 3 + 3 of 6
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--candidates', type=int, default=2_000_000,
                    help='false candidates per width (8 bits: a tenth)')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--skip-hd', action='store_true', help='skip the Hamming distances')
    a = ap.parse_args()

    print('1. False acceptance (false candidates: valid headers, random payload and check)')
    for size, n in ((1, a.candidates // 10), (2, a.candidates), (4, a.candidates)):
        check = p.CHECK if size == p.CHECK.size else p.CHECK.truncated(size)
        checked, passed, cpu = false_acceptance(n, check, a.seed + size)
        w = 8 * size
        print(f'   {check.name:24s} {passed:7d} of {checked:9d} accepted = {passed / checked:.3e}'
              f'  (2^-{w} = {2.0 ** -w:.3e}, expected {checked * 2.0 ** -w:.4g}; '
              f'{cpu / checked * 1e6:.2f} us per candidate)')

    print('2. Cost, per frame (bytes covered by the check: TELEMETRY 39, HEARTBEAT 10)')
    for name, f in (('CRC-32C (pure Python)', p.crc32c), ('CRC-16 v1 (pure Python)', p.crc16),
                    ('CRC-32 zlib (C)', zlib.crc32)):
        print(f'   {name:26s} {per_call_us(f, bytes(range(39))):6.2f} us (39 B)  '
              f'{per_call_us(f, bytes(range(10))):6.2f} us (10 B)')
    for hz in (100, 1000):
        data = board_second(hz)
        t = timeit.Timer(lambda: p.FrameParser().feed(data), timer=time.process_time)
        cpu = min(t.repeat(number=3, repeat=5)) / 3
        print(f'   parser, one second of board output at {hz:4d} Hz ({len(data)} B, '
              f'{2 * hz + 10} frames): {cpu * 1e3:.1f} ms CPU = {cpu * 100:.2f} % of a core')

    if not a.skip_hd:
        bits = 8 * (p.HEADER_LEN - 2 + p.PAYLOAD_LEN[p.MSG_TELEMETRY] + p.CHECK_LEN)
        print(f'3. Undetectable error patterns of w flipped bits in a TELEMETRY frame '
              f'({bits} bits covered or check)')
        for name, poly in (('CRC-32C 0x1EDC6F41', p.CRC32C_POLY),
                           ('CRC-32 0x04C11DB7', 0x04C11DB7)):
            t0 = time.monotonic()
            c = undetected(poly, bits)
            hd = min([w for w, k in c.items() if k] or [7])
            print(f'   {name}: ' + ', '.join(f'w={w}: {k}' for w, k in c.items())
                  + f'  -> Hamming distance {hd if hd < 7 else ">6"} '
                  f'({time.monotonic() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
