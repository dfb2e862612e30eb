"""The covariance of the calibrated parameters (issue 16 item 5): written by
``scripts/calibrate_sim.py --uncertainty --write`` (pivot runs of 4 s); do not edit.

Each stage's block is s^2 (J^T J)^-1 of its Jacobian at the stored values of
tuna_sim/params.py (AT; tuna_sim.uncertainty), the held parameters held: Table II
(pivot.inertia; damping held), Fig. 17 (fluid.cd_axial; residuals divided by their
tolerances 0.005 m/s and 0.25 s, k_lift on its bound pi held), Table III
(joint.viscous N m s/rad; k0 and coulomb held: not determined). The stages are
fitted apart: no covariance between blocks. Units: the parameters' own, squared.
"""

NAMES = ('pivot.inertia', 'fluid.cd_axial', 'joint.viscous')
AT = (0.009, 1.3816, 0.0734)
COVARIANCE = (
    (4.163888e-07, 0.000000e+00, 0.000000e+00),
    (0.000000e+00, 2.860889e-03, 0.000000e+00),
    (0.000000e+00, 0.000000e+00, 1.281972e-04),
)
