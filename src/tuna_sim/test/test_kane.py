"""Fast numeric Kane form against the sympy KanesMethod derivation (fluid off)."""

import numpy as np
import pytest

from tuna_sim.kane_sympy import derive
from tuna_sim.model import ChainModel
from tuna_sim.params import FishParams


@pytest.mark.parametrize('n', [3, 2])
def test_mass_matrix_and_forcing_match_sympy(n: int) -> None:
    params = FishParams().with_n_joints(n).without_fluid()
    mass_f, force_f = derive(params)
    model = ChainModel(params)
    rng = np.random.default_rng(42 + n)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, n + 3)
        q[:2] = rng.uniform(-2.0, 2.0, 2)
        u = rng.uniform(-5.0, 5.0, n + 3)
        tau = rng.normal(size=n)
        wrench = rng.normal(size=(n + 2, 3))
        mass, force = model.dynamics(q, u, tau, wrench)
        mass_s = mass_f(q)
        force_s = force_f(q, u, tau, wrench)
        assert np.max(np.abs(mass - mass_s)) <= 1e-9 * np.max(np.abs(mass_s))
        assert np.max(np.abs(force - force_s)) <= 1e-9 * np.max(np.abs(force_s))
