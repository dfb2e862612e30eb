"""The gait pipeline: what turns ROS time into joint references, step by step, ROS-free.

    schedule -> CPG (tuna_cpg.cpg) -> heading loop (tuna_cpg.heading: gyro heading, PI on
    the zero offsets) -> swing corrector (tuna_cpg.swing_corrector) -> servo references

One :class:`GaitPipeline` is what the cpg node runs (the node only converts messages) and
what the sweep's control stack runs (tuna_sim.stack), so a sweep cell and a lockstep graph run
with the same gait, seed and dt compute the same references.

Time is integer nanoseconds of ROS time. At each step t_k (the first one starts the CPG from
rest and the schedule's clock):

1. schedule entries due by the previous step t_{k-1} apply (from t_{k-1} on, as a command
   that arrived then would);
2. the CPG advances by dt = t_k - t_{k-1};
3. gyro samples stamped at least ``estimate_delay_s`` before t_k feed the heading (in stamp
   order), and one PI step of the heading loop biases the offsets (if a heading mode is on);
4. swing estimates stamped at least ``estimate_delay_s`` before t_k go to the corrector, in
   (stamp, joint) order; the corrector updates at t_k and smooths by dt;
5. the references of t_k are the CPG samples with angle and velocity corrected.

Inputs wait ``estimate_delay_s`` so that when DDS delivers them does not change the result.
References are handed out at most once per period of ``rate_hz`` (a faster clock is
subsampled).
"""

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

from tuna_common.constants import CONTROL_RATE_HZ

from . import schedule as schedule_mod
from .cpg import Cpg, CpgConfig, GaitCommand, JointReferenceSample
from .heading import GyroHeading, HeadingController, HeadingControllerConfig
from .swing_corrector import SwingCorrector, SwingCorrectorConfig

HEADING_MODES = ('off', 'heading', 'yaw_rate')


@dataclass
class PipelineConfig:
    """cpg: the oscillators; rate_hz: references per second at most; swing_correction: the
    corrector on; corrector: its configuration; estimate_delay_s (s): age at which a swing
    estimate or gyro sample is used; turn_sign: +1 or -1 (heading loop sign); heading_mode,
    heading_target (rad), yaw_rate_target (rad/s): the heading loop at the start;
    schedule: tuna_cpg.schedule entries (times since the first step)."""

    cpg: CpgConfig = field(default_factory=CpgConfig)
    rate_hz: float = CONTROL_RATE_HZ
    swing_correction: bool = False
    corrector: Optional[SwingCorrectorConfig] = None
    estimate_delay_s: float = 0.05
    turn_sign: float = 1.0
    heading_mode: str = 'off'
    heading_target: float = 0.0
    yaw_rate_target: float = 0.0
    schedule: Sequence[schedule_mod.Entry] = ()

    def problems(self) -> List[str]:
        out = []
        if not self.rate_hz > 0.0:
            out.append(f'rate_hz must be > 0, got {self.rate_hz}')
        if not self.estimate_delay_s >= 0.0:
            out.append(f'estimate_delay_s must be >= 0, got {self.estimate_delay_s}')
        if abs(self.turn_sign) != 1.0:
            out.append('turn_sign must be -1 or +1')
        if self.heading_mode not in HEADING_MODES:
            out.append(f'heading_mode must be one of {HEADING_MODES}, got '
                       f'{self.heading_mode!r}')
        return out


@dataclass
class ScheduleEvent:
    """A schedule entry applied: 1-based index, the entry, the step (ns) it applies from and
    whether it changed the gait command (a heading-only entry does not)."""

    index: int
    entry: schedule_mod.Entry
    t_ns: int
    changed: bool


@dataclass
class PipelineStep:
    """One step's output: refs, the servo references of t_ns (None when this step falls
    between two reference periods), and the schedule entries applied on the way."""

    t_ns: int
    refs: Optional[List[JointReferenceSample]]
    events: List[ScheduleEvent]


class GaitPipeline:
    """CPG, schedule, heading loop and swing corrector, advanced on integer ROS time."""

    def __init__(self, config: PipelineConfig, command: GaitCommand,
                 corrector: Optional[SwingCorrector] = None) -> None:
        """``corrector``: a swing corrector whose state the caller set (e.g. a correction held
        for identification, bench/identify_swing.py) used instead of a new one from
        config.corrector; it is not reset at the first step."""
        why = config.problems()
        if why:
            raise ValueError('; '.join(why))
        self.config = config
        n = config.cpg.n_joints
        self.cpg = Cpg(config.cpg)
        self.cpg.set_command(command)
        self.correct = bool(config.swing_correction)
        self._own_corrector = corrector is None
        self.corrector = corrector if corrector is not None else SwingCorrector(
            config.corrector or SwingCorrectorConfig(n_joints=n))
        self.heading_mode = config.heading_mode
        self.heading_target = float(config.heading_target)
        self.yaw_rate_target = float(config.yaw_rate_target)
        self.heading = HeadingController(HeadingControllerConfig(turn_sign=config.turn_sign))
        self.gyro = GyroHeading()
        self.schedule = schedule_mod.Schedule(config.schedule)
        self._delay_ns = int(round(config.estimate_delay_s * 1e9))
        self._period_ns = int(round(1e9 / config.rate_hz))
        self._estimates: List[Tuple[int, int, float, float, bool]] = []
        self._gyro: List[Tuple[int, float]] = []
        self.t0_ns: Optional[int] = None     # the first step
        self.last_ns: Optional[int] = None   # the last step taken
        self._next_ref_ns: Optional[int] = None
        self._command_corrector()

    # ------------------------------------------------------------------ inputs
    @property
    def command(self) -> GaitCommand:
        return self.cpg.command

    def adopt(self, command: GaitCommand) -> None:
        """Run ``command`` from now on (ValueError with the reasons if the CPG refuses it)."""
        self.cpg.set_command(command)
        self._command_corrector()

    def set_heading(self, mode: str, target: Optional[float] = None,
                    rate: Optional[float] = None) -> None:
        """Heading mode ('off', 'heading' to ``target`` rad, 'yaw_rate' at ``rate`` rad/s);
        a new mode restarts the PI loop, 'off' returns the offsets to the command's."""
        if mode not in HEADING_MODES:
            raise ValueError(f'heading mode must be one of {HEADING_MODES}, got {mode!r}')
        if target is not None:
            self.heading_target = float(target)
        if rate is not None:
            self.yaw_rate_target = float(rate)
        if mode != self.heading_mode:
            self.heading.reset()
            if mode == 'off':
                self.cpg.set_offset_bias(0.0)
            self.heading_mode = mode

    def add_estimate(self, joint: int, t_ns: int, amplitude: float, phase: float,
                     valid: bool) -> None:
        """A swing estimate of joint (1..n) stamped t_ns (used estimate_delay_s later; kept
        only with the swing corrector on)."""
        if self.correct and 1 <= joint <= self.config.cpg.n_joints:
            self._estimates.append((int(t_ns), int(joint), float(amplitude), float(phase),
                                    bool(valid)))

    def add_gyro(self, t_ns: int, yaw_rate: float) -> None:
        """A gyro z sample (rad/s) stamped t_ns (used estimate_delay_s later)."""
        self._gyro.append((int(t_ns), float(yaw_rate)))

    # ------------------------------------------------------------------ stepping
    def step(self, t_ns: int) -> Optional[PipelineStep]:
        """Advance to t_ns (see the module docstring); None if t_ns is not after the last
        step (an old or repeated time changes nothing)."""
        t_ns = int(t_ns)
        events: List[ScheduleEvent] = []
        if self.last_ns is None:
            self.t0_ns = t_ns
            events = self._apply_schedule(t_ns)   # entries at 0 s
            cmd = self.cpg.command
            self.cpg.reset(t_ns * 1e-9)   # from rest at the first instant
            self.cpg.set_command(cmd)
            self.last_ns = t_ns
            self._next_ref_ns = t_ns
            if self._own_corrector:
                self.corrector.reset()
            self._command_corrector()
            samples = self.cpg.sample()
        elif t_ns > self.last_ns:
            if len(self.schedule):
                events = self._apply_schedule(self.last_ns)
            dt = (t_ns - self.last_ns) * 1e-9
            samples = self.cpg.step(dt)
            self.last_ns = t_ns
            self._steer(t_ns, dt)
            if self.correct:
                self._apply_due_estimates(t_ns)
                self.corrector.update(t_ns * 1e-9)
                self.corrector.smooth(dt)
        else:
            return None
        if t_ns + self._period_ns // 2 < self._next_ref_ns:
            return PipelineStep(t_ns, None, events)
        self._next_ref_ns = max(self._next_ref_ns + self._period_ns, t_ns)
        refs = self.corrector.corrected_samples(samples) if self.correct else list(samples)
        return PipelineStep(t_ns, refs, events)

    def _command_corrector(self) -> None:
        cmd = self.cpg.command
        t = self.cpg.t if self.last_ns is not None else 0.0
        self.corrector.set_command(t, cmd.frequency_hz, cmd.amplitudes)

    def _apply_schedule(self, t_ns: int) -> List[ScheduleEvent]:
        out = []
        for index, e in self.schedule.due(t_ns - self.t0_ns):
            if e.heading is not None:
                self.set_heading(e.heading.mode, e.heading.target)
            cmd = schedule_mod.merge(self.cpg.command, e.gait)   # checked before the start
            changed = cmd != self.cpg.command
            if changed:
                self.adopt(cmd)
            out.append(ScheduleEvent(index, e, t_ns, changed))
        return out

    def _steer(self, t_ns: int, dt: float) -> None:
        due = sorted(e for e in self._gyro if e[0] + self._delay_ns <= t_ns)
        self._gyro = [e for e in self._gyro if e[0] + self._delay_ns > t_ns]
        f = self.cpg.command.frequency_hz
        self.gyro.window_s = 1.0 / f if f > 0.2 else 1.0
        for t_e, r in due:
            self.gyro.add(t_e * 1e-9, r)
        if not self.gyro.ready or self.heading_mode == 'off':
            return
        limits = self.cpg.bias_limits()
        if self.heading_mode == 'heading':
            bias = self.heading.update_heading(dt, self.gyro.mean_heading(),
                                               self.heading_target, limits)
        else:
            bias = self.heading.update_yaw_rate(dt, self.gyro.mean_yaw_rate(),
                                                self.yaw_rate_target, limits)
        self.cpg.set_offset_bias(bias)

    def _apply_due_estimates(self, t_ns: int) -> None:
        due = [e for e in self._estimates if e[0] + self._delay_ns <= t_ns]
        if not due:
            return
        self._estimates = [e for e in self._estimates if e[0] + self._delay_ns > t_ns]
        for t_e, joint, amplitude, phase, valid in sorted(due, key=lambda e: (e[0], e[1])):
            self.corrector.add_estimate(joint, t_e * 1e-9, amplitude, phase, valid)
