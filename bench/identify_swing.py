"""Identify the swing Jacobian of the chain on the simulator (prior for the swing corrector).

For each frequency f it runs the bench chain (CPG core -> controller cores, closed_loop with
swing_loop 'gait' -> FishSimulator) with the Fig. 17 amplitudes and the phase lag 0.3 pi,
first with no correction, then with each of the 2n real components of the correction c
moved by +-delta (central differences), and fits the complex swing amplitude y_i of every
joint over the last ``fit_s`` seconds. Column k of J is (v(y+) - v(y-)) / (2 delta):

  J[:, k] ~ d v(y) / d v(r)_k,   v(z) = (Re z_1, Im z_1, ..., Re z_n, Im z_n).

  TUNA_DEV=1 scripts/with-env python bench/identify_swing.py [--frequencies 1,2,3,4,5]
      [--env water|air-pivot] [--corrections]

prints a Python dict {f: J} for tuna_cpg/swing_prior.py. This is an offline model prior: the
corrector refines J online (Broyden) on the real fish.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import List, Optional

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_motion as bm  # noqa: E402
from tuna_common import constants  # noqa: E402
from tuna_cpg.cpg import GaitCommand  # noqa: E402
from tuna_cpg.swing_corrector import (complex_to_real, SwingCorrector,  # noqa: E402
                                      SwingCorrectorConfig)
from tuna_joint_control.controller import JointControllerConfig  # noqa: E402

AMPLITUDES = constants.FIG17_AMPLITUDES_RAD


def measure(frequency: float, c: np.ndarray, duration: float = 5.0, fit_s: float = 2.0,
            bus: float = constants.BUS_VOLTAGE_V, env: str = 'water') -> np.ndarray:
    """v(y) (rad) with the correction c held (gain 0)."""
    n = len(AMPLITUDES)
    corr = SwingCorrector(SwingCorrectorConfig(n_joints=n, gain=0.0))
    # The command first: a new frequency clears the correction, so one set after it is the
    # one held (the stack gives the corrector the same command again, which keeps it).
    corr.set_command(0.0, frequency, AMPLITUDES)
    corr.set_correction(c)
    cmd = GaitCommand(frequency, 0.3 * math.pi, AMPLITUDES, (0.0,) * n)

    def config(i: int) -> JointControllerConfig:
        return JointControllerConfig(mode='closed_loop', swing_loop='gait', bus_voltage=bus)

    tr = bm.run_motion([(0.0, cmd)], duration, config=config, bus=bus, corrector=corr,
                       env=env)
    mask = tr.t >= duration - fit_s
    y = []
    for i in range(n):
        a, _, d = bm._fit(tr.angle[mask, i], tr.phase[mask, i])
        y.append(a * complex(math.cos(d), math.sin(d)))
    return complex_to_real(y)


def jacobian(frequency: float, delta: float = 0.02, bus: float = constants.BUS_VOLTAGE_V,
             env: str = 'water') -> np.ndarray:
    """Central-difference Jacobian (2n x 2n) around c = 0."""
    n = len(AMPLITUDES)
    jac = np.zeros((2 * n, 2 * n))
    for k in range(2 * n):
        cols = []
        for sign in (1.0, -1.0):
            c = np.zeros(n, dtype=complex)
            c[k // 2] = sign * delta * (1.0 if k % 2 == 0 else 1j)
            cols.append(measure(frequency, c, bus=bus, env=env))
        jac[:, k] = (cols[0] - cols[1]) / (2.0 * delta)
    return jac


def converged_correction(frequency: float, duration: float = 12.0,
                         bus: float = constants.BUS_VOLTAGE_V, env: str = 'water') -> np.ndarray:
    """Correction c (complex, rad) the corrector reaches at the Fig. 17 amplitudes, with the
    Jacobian prior of ``env`` and no correction prior (``correction_prior`` empty)."""
    from tuna_cpg.swing_prior import priors
    n = len(AMPLITUDES)
    corr = SwingCorrector(SwingCorrectorConfig(n_joints=n, prior=priors(env)[0]))
    cmd = GaitCommand(frequency, 0.3 * math.pi, AMPLITUDES, (0.0,) * n)

    def config(i: int) -> JointControllerConfig:
        return JointControllerConfig(mode='closed_loop', swing_loop='gait', bus_voltage=bus)

    bm.run_motion([(0.0, cmd)], duration, config=config, bus=bus, corrector=corr, env=env)
    return corr.correction


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--frequencies', default='1,2,3,4,5')
    ap.add_argument('--bus', type=float, default=constants.BUS_VOLTAGE_V)
    ap.add_argument('--env', default='water', choices=('water', 'air-pivot'))
    ap.add_argument('--corrections', action='store_true',
                    help='print the converged corrections (CORRECTION_PRIOR) instead')
    args = ap.parse_args(argv)
    if args.corrections:
        print('CORRECTION_PRIOR = {')
        for f in (float(x) for x in args.frequencies.split(',')):
            c = converged_correction(f, bus=args.bus, env=args.env)
            text = ', '.join('complex(%.4f, %.4f)' % (z.real, z.imag) for z in c)
            print('    %.1f: [%s],' % (f, text))
            sys.stdout.flush()
        print('}')
        return 0
    print('PRIOR = {')
    for f in (float(x) for x in args.frequencies.split(',')):
        jac = jacobian(f, bus=args.bus, env=args.env)
        rows = ',\n'.join('        [' + ', '.join('%.4f' % v for v in row) + ']' for row in jac)
        print('    %.1f: [\n%s],' % (f, rows))
        sys.stdout.flush()
    print('}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
