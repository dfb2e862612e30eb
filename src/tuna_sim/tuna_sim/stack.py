"""The graph's control cores composed in one process, without ROS in between.

    CPG (tuna_cpg.cpg.Cpg) -> [gait corrector (tuna_cpg.swing_corrector)] -> one
    JointControllerCore (tuna_joint_control.controller) per joint -> coil voltages

stepped the way the lockstep graph steps them: at t_k the joint readings and the CPG samples
of t_k go to the controllers, whose voltages are held over [t_k, t_k + h]; then the CPG
advances by h. The sweep (``--joints em``) and bench/bench_motion.py drive the simulator with
it. The controller and CPG packages are imported lazily, so the simulator core itself does not
depend on them.
"""

from dataclasses import dataclass
import math
from typing import Any, Callable, List, Optional, Sequence

import numpy as np
from tuna_common.constants import BUS_VOLTAGE_V


@dataclass
class StackStep:
    """One control step: volts (n,) (V), drive_mode, refs (the CPG samples of t), servo (the
    references the controllers servoed on: refs corrected by the gait corrector, if any),
    outputs (the controllers' ControlOutput per joint)."""

    volts: np.ndarray
    drive_mode: str
    refs: Sequence[Any]
    servo: Sequence[Any]
    outputs: List[Any]


class ControlStack:
    """CPG, optional gait corrector and per-joint controllers, advanced in lockstep."""

    def __init__(self, cpg: Any, controllers: Sequence[Any], corrector: Optional[Any] = None
                 ) -> None:
        self.cpg = cpg
        self.controllers = list(controllers)
        self.corrector = corrector
        self.refs = cpg.sample()
        self._fed: List[Any] = [None] * len(self.controllers)

    @classmethod
    def build(cls, command: Any, controller_mode: str = 'open_loop', estimator: str = 'fast',
              bus_voltage: float = BUS_VOLTAGE_V, n_joints: int = 3,
              convergence_time_s: float = 0.5,
              config: Optional[Callable[[int], Any]] = None,
              corrector: Any = 'auto', env: str = 'water') -> 'ControlStack':
        """The graph's defaults: closed_loop uses the cpg node's gait corrector (with the
        simulator-identified prior of ``env`` for 3 joints) and controllers with only their
        offset loops (swing_loop 'gait'); open_loop runs the servos alone. ``config(i)``
        overrides the controller configuration of joint i; ``corrector`` None disables the
        corrector, an instance replaces the default one."""
        from tuna_cpg.cpg import Cpg, CpgConfig
        from tuna_joint_control.controller import JointControllerConfig, JointControllerCore
        cpg = Cpg(CpgConfig(n_joints=n_joints, convergence_time_s=convergence_time_s,
                            compiled=True))
        cpg.set_command(command)
        if isinstance(corrector, str):
            corrector = (cls.default_corrector(n_joints, env)
                         if controller_mode == 'closed_loop' else None)
        if corrector is not None:
            corrector.set_command(0.0, command.frequency_hz, tuple(command.amplitudes))
        swing_loop = 'gait' if corrector is not None else 'joint'
        if config is None:
            def config(i: int) -> Any:
                return JointControllerConfig(mode=controller_mode, estimator=estimator,
                                             bus_voltage=bus_voltage, swing_loop=swing_loop)
        return cls(cpg, [JointControllerCore(config(i)) for i in range(n_joints)], corrector)

    @staticmethod
    def default_corrector(n_joints: int = 3, env: str = 'water') -> Any:
        """The cpg node's gait-level swing corrector with its default configuration and the
        prior of ``env`` ('water' or 'air-pivot')."""
        from tuna_cpg.swing_corrector import SwingCorrector, SwingCorrectorConfig
        from tuna_cpg.swing_prior import priors
        jac, corr = priors(env) if n_joints == 3 else ({}, {})
        return SwingCorrector(SwingCorrectorConfig(n_joints=n_joints, prior=jac,
                                                   correction_prior=corr))

    def set_command(self, t: float, command: Any) -> None:
        """A new gait command at time t (s), to the CPG and the corrector."""
        self.cpg.set_command(command)
        if self.corrector is not None:
            self.corrector.set_command(t, command.frequency_hz, tuple(command.amplitudes))

    def control(self, t: float, angles: Sequence[float], h: float) -> StackStep:
        """The controllers' answer at t (s) to the joint readings ``angles`` (rad; None for a
        joint without feedback, e.g. a lost link: its controller commands 0 V); h (s) is the
        control period (the corrector's smoothing step)."""
        refs = self.refs
        servo = refs
        corr = self.corrector
        if corr is not None:
            corr.smooth(h)
            servo = corr.corrected_samples(refs)
        n = len(self.controllers)
        volts = np.zeros(n)
        outputs = []
        for j, ctrl in enumerate(self.controllers):
            a = angles[j]
            out = ctrl.update(t, None if a is None else float(a), servo[j], t)
            volts[j] = out.voltage
            outputs.append(out)
            if corr is not None and out.estimate is not self._fed[j]:
                # Each estimate once: a controller repeats its latest one every step, which
                # the corrector would ignore anyway (same window time).
                self._fed[j] = out.estimate
                corr.add_swing_estimate(j + 1, out.estimate)
        if corr is not None:
            corr.update(t)
        mode = outputs[0].drive_mode if outputs else 'cruise'
        return StackStep(volts, mode, refs, servo, outputs)

    def advance(self, h: float) -> None:
        """The CPG one period h (s) on."""
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError('h must be finite and > 0, got %r' % (h,))
        self.refs = self.cpg.step(h)
