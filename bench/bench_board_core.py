"""CPU time per second of board time: the emulator's board on the firmware core (ctypes) vs
the Python board it replaced (the test oracle, src/tuna_sim/test/board_oracle.py).

    scripts/with-env python bench/bench_board_core.py [--seconds S] [--rounds N]
        [--telemetry-hz HZ]

Each case drives one board over its own FishSimulator (em joints, dt 1 ms) as the bridge
does: HELLO, CONFIG at the telemetry rate, then for every telemetry frame one COIL_COMMAND per
joint (a servo on the telemetry's Hall counts, three frames), heartbeats at 10 Hz. Real time:
``advance_to`` tick by tick, the host's frames handed in after each telemetry. Lockstep: one
STEP per telemetry (command delay 2 ms). A third case, ``physics``, steps the same simulator
with the same voltages and samples its sensors at the same rate with no board at all: the
board's own cost is a case minus it. The cases alternate, ``--rounds`` times each, in one run
(so the machine's load falls on all alike), and the CPU time (time.process_time) of each
round is divided by the board seconds it ran; the median per case and the ratios are printed.
"""

import argparse
import math
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'src', 'tuna_sim', 'test'))

from board_oracle import PythonBoardOracle  # noqa: E402
from tuna_joint_control import protocol as p  # noqa: E402
from tuna_sim.board import Board  # noqa: E402
from tuna_sim.simulator import FishSimulator  # noqa: E402

RES = 2.0 * math.pi / p.HALL_COUNTS


def _servo(tel, k):
    """Three joint voltages (V) from the telemetry's Hall counts: a PD-free swing servo."""
    return [-20.0 * (h - p.HALL_ZERO) * RES + 6.0 * math.sin(0.19 * k + j)
            for j, h in enumerate(tel.hall)]


def run_board(cls, timing: str, seconds: float, hz: int) -> float:
    """CPU seconds per board second of one board session."""
    b = cls(FishSimulator(seed=1), bus_voltage=13.5, timing=timing,
            command_delay=0.002 if timing == 'lockstep' else 0.0)
    host, seq = p.FrameParser(), p.Sequencer()
    t0 = time.process_time()
    b.boot()
    b.receive(seq.frame(p.Hello(1, p.ROLE_HOST)))
    b.receive(seq.frame(p.Config(telemetry_hz=hz, lockstep=timing == 'lockstep')))
    n = int(round(seconds * hz))
    k = 0
    if timing == 'lockstep':
        while k < n:
            tel = [f.message() for f in host.feed(b.take_output())
                   if f.msg_id == p.MSG_TELEMETRY]
            if not tel:
                raise RuntimeError('the lockstep board sent no telemetry')
            v = _servo(tel[-1], k)
            b.receive(seq.frame(p.StepCommand(tel[-1].t_us, p.CoilCommand(v, (True,) * 3))))
            if k % (hz // 10) == 0:
                b.receive(seq.frame(p.Heartbeat(tel[-1].t_us, 1)))
            k += 1
    else:
        dt = b.sim.dt
        while b.t < seconds - 0.5 * dt:
            b.tick()
            for f in host.feed(b.take_output()):
                if f.msg_id != p.MSG_TELEMETRY:
                    continue
                tel = f.message()
                v = _servo(tel, k)
                for j in range(p.N_JOINTS):   # one frame per joint command, as the bridge
                    en = tuple(i <= j for i in range(p.N_JOINTS))
                    b.receive(seq.frame(p.CoilCommand(v, en)))
                if k % (hz // 10) == 0:
                    b.receive(seq.frame(p.Heartbeat(tel.t_us, 1)))
                k += 1
    return (time.process_time() - t0) / b.t


def run_physics(seconds: float, hz: int) -> float:
    """CPU seconds per simulated second of the fish alone: its steps and its sensor samples
    at the telemetry rate, the same servo on its angles."""
    sim = FishSimulator(seed=1)
    per = int(round(1.0 / (hz * sim.dt)))
    t0 = time.process_time()
    v = [0.0] * 3
    steps = int(round(seconds / sim.dt))
    for i in range(steps):
        sim.step(sim.dt, voltages=v, drive_mode='cruise')
        if i % per == per - 1:
            r = sim.read_sensors()
            sim.currents()
            v = [max(-13.5, min(13.5, -20.0 * a + 6.0 * math.sin(0.19 * i + j)))
                 for j, a in enumerate(r.joint_angles)]
    return (time.process_time() - t0) / sim.t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0, help='board seconds per round')
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--telemetry-hz', type=int, default=100, choices=(50, 100, 200, 500))
    a = ap.parse_args()
    cases = {
        ('firmware core', 'realtime'): lambda: run_board(Board, 'realtime', a.seconds,
                                                         a.telemetry_hz),
        ('python board', 'realtime'): lambda: run_board(PythonBoardOracle, 'realtime',
                                                        a.seconds, a.telemetry_hz),
        ('firmware core', 'lockstep'): lambda: run_board(Board, 'lockstep', a.seconds,
                                                         a.telemetry_hz),
        ('python board', 'lockstep'): lambda: run_board(PythonBoardOracle, 'lockstep',
                                                        a.seconds, a.telemetry_hz),
        ('physics', 'alone'): lambda: run_physics(a.seconds, a.telemetry_hz),
    }
    run_board(Board, 'realtime', 0.1, a.telemetry_hz)   # warm-up: kernels, shared library
    run_board(PythonBoardOracle, 'realtime', 0.1, a.telemetry_hz)
    got = {c: [] for c in cases}
    load0 = os.getloadavg()
    for _ in range(a.rounds):
        for c, fn in cases.items():
            got[c].append(fn())
    load1 = os.getloadavg()
    med = {c: statistics.median(v) for c, v in got.items()}
    phys = med[('physics', 'alone')]
    print(f'CPU time per second of board time (median of {a.rounds} rounds of {a.seconds} s, '
          f'telemetry {a.telemetry_hz} Hz, 3 commands per period; load average '
          f'{load0[0]:.1f} -> {load1[0]:.1f}):')
    for c, m in med.items():
        own = '' if c[0] == 'physics' else f'  board alone {1e3 * (m - phys):7.1f} ms/s'
        spread = f'[{1e3 * min(got[c]):.1f} .. {1e3 * max(got[c]):.1f}]'
        print(f'  {c[0]:14s} {c[1]:9s} {1e3 * m:7.1f} ms/s {spread:>18s}{own}')
    for timing in ('realtime', 'lockstep'):
        fw, py = med[('firmware core', timing)], med[('python board', timing)]
        print(f'  {timing}: firmware core / python board = {fw / py:.3f} with the physics, '
              f'{(fw - phys) / (py - phys):.3f} board alone')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
