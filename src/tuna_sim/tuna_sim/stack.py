"""The graph's control cores composed in one process, without ROS in between.

    gait pipeline (tuna_cpg.pipeline: schedule, CPG, heading loop, swing corrector)
      -> one JointControllerCore (tuna_joint_control.controller) per joint -> coil voltages

stepped as the lockstep graph steps them, with the same objects the nodes run: at t_k (integer
ns) the pipeline advances to t_k and gives the references of t_k; each controller gets its
joint reading and reference of t_k and answers with a voltage held over [t_k, t_k + h]; a
controller's new swing estimate goes back to the pipeline stamped t_k (used estimate_delay
later, as the cpg node uses the estimate messages). The pipeline is built from the cpg node's
own parameter table (tuna_cpg.node_params.pipeline_config), so a sweep cell and `tuna run`
with the same gait, seed and dt compute the same voltages (tests/test_sweep_graph.py). The
sweep (``--joints em``) and bench/bench_motion.py drive the simulator with it. The controller
and CPG packages are imported lazily, so the simulator core itself does not depend on them.
"""

from dataclasses import dataclass
import math
from typing import Any, Callable, List, Optional, Sequence

import numpy as np
from tuna_common.constants import BUS_VOLTAGE_V, CONTROL_RATE_HZ


@dataclass
class StackStep:
    """One control step: volts (n,) (V), drive_mode, refs (the references of t as the cpg
    node publishes them: corrected by the swing corrector when it is on), servo (the same
    list: what the controllers servoed on), outputs (each controller's ControlOutput)."""

    volts: np.ndarray
    drive_mode: str
    refs: Sequence[Any]
    servo: Sequence[Any]
    outputs: List[Any]


class ControlStack:
    """A gait pipeline and per-joint controllers, advanced in lockstep on integer ns."""

    def __init__(self, pipeline: Any, controllers: Sequence[Any]) -> None:
        self.pipeline = pipeline
        self.controllers = list(controllers)
        self._estimate_t: List[Optional[float]] = [None] * len(self.controllers)
        self.refs: Optional[List[Any]] = None

    @property
    def corrector(self) -> Optional[Any]:
        """The pipeline's swing corrector, None when it is off."""
        return self.pipeline.corrector if self.pipeline.correct else None

    @classmethod
    def build(cls, command: Any, controller_mode: str = 'open_loop', estimator: str = 'fast',
              bus_voltage: float = BUS_VOLTAGE_V, n_joints: int = 3,
              convergence_time_s: float = 0.5,
              config: Optional[Callable[[int], Any]] = None,
              corrector: Any = 'auto', env: str = 'water',
              rate_hz: float = CONTROL_RATE_HZ) -> 'ControlStack':
        """The graph's composition: closed_loop runs the cpg node's gait corrector (with the
        simulator-identified prior of ``env`` for 3 joints) and controllers with only their
        offset loops (swing_loop 'gait'); open_loop runs the servos alone. ``config(i)``
        overrides the controller configuration of joint i; ``corrector`` None turns the
        corrector off, a SwingCorrectorConfig replaces the default configuration, and a
        SwingCorrector the corrector itself, state and all (not reset at the start:
        bench/identify_swing.py holds a correction so)."""
        from tuna_cpg.node_params import pipeline_config
        from tuna_cpg.pipeline import GaitPipeline
        from tuna_joint_control.controller import JointControllerConfig, JointControllerCore
        if isinstance(corrector, str):
            if corrector != 'auto':
                raise ValueError(f"corrector must be 'auto', None or a configuration, got "
                                 f'{corrector!r}')
            correct = controller_mode == 'closed_loop'
        else:
            correct = corrector is not None
        pcfg, cmd = pipeline_config({
            'n_joints': n_joints, 'rate': rate_hz, 'convergence_time': convergence_time_s,
            'frequency': command.frequency_hz, 'phase_lag': command.phase_lag_rad,
            'amplitudes': list(command.amplitudes), 'offsets': list(command.offsets),
            'drive_mode': command.drive_mode, 'swing_correction': correct,
            'correction_prior_env': env})
        instance = None
        if correct and not isinstance(corrector, str):
            if hasattr(corrector, 'corrected'):
                instance = corrector   # a corrector whose state the caller set
            pcfg.corrector = getattr(corrector, 'config', corrector)
        swing_loop = 'gait' if correct else 'joint'
        if config is None:
            def config(i: int) -> Any:
                return JointControllerConfig(mode=controller_mode, estimator=estimator,
                                             bus_voltage=bus_voltage, swing_loop=swing_loop)
        return cls(GaitPipeline(pcfg, cmd, corrector=instance),
                   [JointControllerCore(config(i)) for i in range(n_joints)])

    @staticmethod
    def default_corrector(n_joints: int = 3, env: str = 'water') -> Any:
        """The cpg node's gait-level swing corrector with its default configuration and the
        prior of ``env`` ('water' or 'air-pivot')."""
        from tuna_cpg.node_params import pipeline_config
        from tuna_cpg.swing_corrector import SwingCorrector
        pcfg, _ = pipeline_config({'n_joints': n_joints, 'correction_prior_env': env,
                                   'amplitudes': [0.1] * n_joints,
                                   'offsets': [0.0] * n_joints})
        return SwingCorrector(pcfg.corrector)

    def set_command(self, command: Any) -> None:
        """A new gait command from the current step on (as a gait command message or a
        parameter set reaching the cpg node then)."""
        self.pipeline.adopt(command)

    def control(self, t_ns: int, angles: Sequence[Optional[float]]) -> StackStep:
        """The controllers' answer at t_ns (integer ns) to the joint readings ``angles`` (rad;
        None for a joint without feedback, e.g. a lost link: its controller commands 0 V)."""
        if int(t_ns) != t_ns:
            raise ValueError(f't_ns must be an integer number of ns, got {t_ns!r}')
        t_ns = int(t_ns)
        step = self.pipeline.step(t_ns)
        if step is not None and step.refs is not None:
            self.refs = step.refs
        if self.refs is None:
            raise ValueError(f'no reference at t_ns = {t_ns}: the pipeline has not started')
        refs = self.refs
        t = t_ns * 1e-9
        n = len(self.controllers)
        volts = np.zeros(n)
        outputs = []
        for j, ctrl in enumerate(self.controllers):
            a = angles[j]
            ok = a is not None and math.isfinite(a)
            out = ctrl.update(t, float(a) if ok else None, refs[j],
                              measured_stamp=t if ok else None)
            volts[j] = out.voltage
            outputs.append(out)
            est = out.estimate
            # Each estimate once, stamped with the step, as the controller node publishes it.
            if est is not None and est.t != self._estimate_t[j]:
                self._estimate_t[j] = est.t
                self.pipeline.add_estimate(j + 1, t_ns, est.amplitude, est.phase,
                                           bool(est.valid))
        mode = outputs[0].drive_mode if outputs else 'cruise'
        return StackStep(volts, mode, refs, refs, outputs)
