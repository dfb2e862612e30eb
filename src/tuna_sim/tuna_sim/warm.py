"""Compile the numba kernels into their on-disk caches (``python -m tuna_sim.warm``).

numba compiles a kernel on its first call in a process unless its cache (``__pycache__``
beside the installed module, keyed by the source file) already holds it. A fresh set-up
therefore made the first emulator, simulator node or CPG of each kind compile for 10-30 s
(29 s for an emulator at a load average of 5), longer than a test waits for one to come up.
``scripts/setup.sh`` runs this once after each build: the simulator's step paths (EM joints
by voltage and by command, ideal joints), the CPG's compiled step and the sweep's batched
loops.
"""

import sys
import time


def warm() -> float:
    """Call every cached kernel once; the wall time it took (s)."""
    t0 = time.monotonic()
    from tuna_cpg import cpg_kernel
    from tuna_sim import batch, sweep
    from tuna_sim.params import FishParams
    from tuna_sim.simulator import FishSimulator

    cpg_kernel.warm_up()
    dt = 0.001
    for env in ('water', 'air-pivot'):
        em = FishSimulator(FishParams(), joints='em', env=env, dt=dt)
        em.step(dt, voltages=[0.0] * em.n)
        em.step_command(0.01, [0.0] * em.n, 'cruise', 0.002)
        ideal = FishSimulator(FishParams(), joints='ideal', env=env, dt=dt)
        ideal.step(dt, prescribed=lambda t, n=ideal.n: ([0.0] * n, [0.0] * n, [0.0] * n))
    for joints in ('ideal', 'em'):
        cfg = sweep.SweepConfig(joints=joints)
        sweep.warm_up(cfg)
        batch.run_cells_batch([(3.0, 0.3)], sweep.replace(cfg, duration=0.04))
    return time.monotonic() - t0


def main() -> int:
    print(f'numba kernels ready in {warm():.1f} s', file=sys.stderr)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
