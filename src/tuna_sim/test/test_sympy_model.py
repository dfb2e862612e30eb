"""The whole right-hand side against an independent symbolic derivation (issue 12 item 1).

tuna_sim.kane_sympy.derive_fish derives the fish from the laws of the parameter classes
(Lagrange's equations on the kinetic energy with strip-theory added mass; drag, fin lift and
drag, the passive fin's spring-damper-stop and the EM joint law as loads; the base momenta
differentiated along the motion, so the yaw equation's -(v_head x P) term is not written
there). Here the numba kernel (fastmodel.deriv, chain_dynamics) and the numpy model
(FishSimulator._deriv on ChainModel, ChainModel.dynamics) are compared with it at random
states (nonzero momentum, joints and fin in their stops, currents over the limit, hot coils)
and random gaits (EM voltages in either drive mode; ideal joints on a travelling wave at a
random time, frequency, lag and amplitudes). One derivation per (environment, fin) per module.
"""

from dataclasses import replace
import functools
from typing import Tuple

import numpy as np
import pytest
from test_fastmodel import DIST, random_state
from tuna_sim import fastmodel
from tuna_sim.joints import travelling_wave
from tuna_sim.kane_sympy import derive, derive_fish, state_derivative, SymbolicFish
from tuna_sim.model import ChainModel
from tuna_sim.params import DisturbanceParams, FishParams, PivotParams
from tuna_sim.simulator import FishSimulator

PARAMS = FishParams(disturbance=DIST, pivot=PivotParams(damping=0.01, inertia=0.005))
# Five joints: the disturbances as scalars (DIST has three per-joint values).
DIST5 = DisturbanceParams(offset_torque=-0.015, extra_viscous=0.003, extra_coulomb=0.002,
                          heating=True, speedup=10.0)


def _fish(fin: str, env: str, n: int = 3) -> Tuple[FishParams, SymbolicFish]:
    """The parameters and their derivation, one per (fin, env, n) per module."""
    return _derived(fin, env, n)


@functools.lru_cache(maxsize=None)
def _derived(fin: str, env: str, n: int) -> Tuple[FishParams, SymbolicFish]:
    params = PARAMS.with_fin_joint(fin)
    if n != 3:
        params = replace(params, disturbance=DIST5).with_n_joints(n)
    return params, derive_fish(params, env)


def _blocks(sim: FishSimulator) -> list:
    """Index ranges of the state derivative with one physical unit each: coordinate rates,
    momentum rates, joint accelerations, current rates, temperature rates."""
    nr, nb = sim._nr, sim._nb
    out = [np.arange(0, nr), np.arange(nr, nr + nb), np.arange(nr + nb, 2 * nr)]
    if not sim._ideal:
        out += [np.arange(2 * nr, 2 * nr + sim.n), np.arange(2 * nr + sim.n, sim._size)]
    return [b for b in out if b.size]


def _err(got: np.ndarray, ref: np.ndarray, scale: np.ndarray, blocks: list) -> float:
    """Largest difference in a block over the block's largest ``scale`` (the size of what
    the symbolic model summed for each entry)."""
    worst = 0.0
    for b in blocks:
        size = max(1e-300, float(np.max(scale[b])))
        worst = max(worst, float(np.max(np.abs(got[b] - ref[b]))) / size)
    return worst


# Measured (20 states per case, 12 cases, n = 3 and 5): the numpy simulator and the kernel
# agree with the symbolic derivation to 4.2e-14 at worst of each block's largest term (the
# joint accelerations, where M's condition number ~2e4 amplifies round-off; the momentum
# rates 1e-15 .. 1.5e-14 of their summed terms); the bound is 3.6x that. A law off by 1e-12
# relative, or a sign, fails.
RHS_TOL = 1.5e-13


CASES = [(env, joints, mode, fin, 3) for env in ('water', 'air-pivot')
         for joints, mode, fin in (('em', 'cruise', 'rigid'), ('em', 'burst', 'rigid'),
                                   ('em', 'cruise', 'passive'), ('ideal', 'cruise', 'rigid'),
                                   ('ideal', 'cruise', 'passive'))]
CASES += [('water', 'em', 'burst', 'passive', 5), ('water', 'ideal', 'cruise', 'passive', 5)]


@pytest.mark.parametrize('env,joints,mode,fin,n', CASES)
def test_state_derivative_matches_the_symbolic_model(env: str, joints: str, mode: str,
                                                     fin: str, n: int) -> None:
    params, fish = _fish(fin, env, n)
    sim = FishSimulator(params, joints=joints, env=env, kernel=False)
    ker = FishSimulator(params, joints=joints, env=env, kernel=True)
    sim.em.set_mode(mode)
    ker.em.set_mode(mode)
    em, jt = ker._kernel_joint_tables()
    if env != "water":
        assert abs(fish.pivot_d - sim._pivot_d) < 1e-15
    blocks = _blocks(sim)
    rng = np.random.default_rng(len(env) + 3 * len(joints) + 5 * len(mode) + 7 * len(fin) + n)
    nr, nb = sim._nr, sim._nb
    assert sim.n == n
    worst_np = worst_k = 0.0
    yaw = []
    for _ in range(20):
        y = random_state(sim, rng)
        # Base momenta: P != 0 (|P| up to 1 kg m/s, the fish's ~1.9 kg with added mass at
        # ~0.5 m/s), p_psi up to 0.05 kg m^2/s (a few rad/s of yaw).
        y[nr:nr + nb] = rng.uniform(-1.0, 1.0, nb)
        y[nr + nb - 1] *= 0.05
        volts = rng.uniform(-13.5, 13.5, sim.n)
        t = float(rng.uniform(0.0, 3.0))
        gait = travelling_wave(float(rng.uniform(0.5, 5.0)), rng.uniform(0.0, 0.4, sim.n),
                               float(rng.uniform(0.0, 0.5 * np.pi)),
                               offsets=rng.uniform(-0.1, 0.1, sim.n))
        th, thd, thdd = (np.array(a, dtype=float) for a in gait(t))
        sim._volts = volts
        sim._presc = gait
        scale = np.empty(sim._size)
        ref = state_derivative(fish, params, y, joints, mode, volts, (th, thd, thdd), scale)
        got_np = sim._deriv(t, y)
        got_k = fastmodel.deriv(y, sim.n, env == 'water', joints == 'ideal', ker._k_bt,
                                ker._k_sc, em, jt, volts, th, thd, thdd)
        worst_np = max(worst_np, _err(got_np, ref, scale, blocks))
        worst_k = max(worst_k, _err(got_k, ref, scale, blocks))
        yaw.append(ref[nr + nb - 1])
    assert worst_np < RHS_TOL, worst_np
    assert worst_k < RHS_TOL, worst_k
    assert np.std(yaw) > 1e-3         # the yaw momentum rates are not all ~0


@pytest.mark.parametrize('fin', ['rigid', 'passive'])
def test_chain_dynamics_match_the_symbolic_model(fin: str) -> None:
    """In water the symbolic coordinates are ChainModel's, so M and Q compare directly."""
    params, fish = _fish(fin, 'water')
    model = ChainModel(params)
    bt, sc = fastmodel.pack_model(model)
    rng = np.random.default_rng(5 + len(fin))
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, model.nq)
        q[:2] = rng.uniform(-2.0, 2.0, 2)
        if fin == 'passive':
            q[-1] = rng.uniform(-0.8, 0.8)
        u = rng.uniform(-3.0, 3.0, model.nq)
        tau = rng.normal(size=model.n)
        mass_s = fish.mass_matrix(q)
        force_s = fish.forcing(q, u, tau)
        mass, force = model.dynamics(q, u, tau)
        mk, fk, _ = fastmodel.chain_dynamics(q, u, tau, model.n, bt, sc)
        for m, f in ((mass, force), (mk, fk)):
            worst = max(worst, float(np.max(np.abs(m - mass_s)) / np.max(np.abs(mass_s))),
                        float(np.max(np.abs(f - force_s)) / np.max(np.abs(force_s))))
    # Measured 2.2e-15 at worst (round-off); bound about 4x.
    assert worst < 1e-14, worst


def test_lagrange_derivation_agrees_with_kanes_method_without_fluid() -> None:
    """The two symbolic derivations (this module's Lagrange form, KanesMethod of derive())
    on the rigid chain: the geometry and inertia are written twice, independently."""
    params = PARAMS.without_fluid()
    fish = derive_fish(params, 'water')
    mass_f, force_f = derive(params)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, fish.nq)
        u = rng.uniform(-5.0, 5.0, fish.nq)
        tau = rng.normal(size=fish.n)
        m = mass_f(q)
        f = force_f(q, u, tau, np.zeros((fish.n + 2, 3)))
        # Measured 1.1e-15 at worst.
        assert np.max(np.abs(fish.mass_matrix(q) - m)) < 5e-15 * np.max(np.abs(m))
        assert np.max(np.abs(fish.forcing(q, u, tau) - f)) < 5e-15 * np.max(np.abs(f))
