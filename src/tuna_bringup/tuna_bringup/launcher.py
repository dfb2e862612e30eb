"""`tuna run`: starts the graph as real ROS 2 processes, runs it, stops it, summarises.

Every node runs in its own process with its log in runs/<name>/logs/. The launcher itself is an
rclpy node: it publishes the gait command, waits until every expected publisher and subscriber
of the graph has matched, starts the simulator's clock, follows /clock until the run's duration
of simulated time has passed (with duration 0 until it is stopped), then stops the graph and
summarises the recording.

A run ends in one way whatever ends it (its duration, Ctrl-C, or ``tuna stop``, which calls
the launcher's ``launcher/stop`` service): coils off first (every joint controller's
``coils_enabled`` parameter cleared, and the launcher waits until each joint has commanded
0 V with its coil disabled), then the nodes are stopped (SIGINT; the recorder last, so the
file is closed), then the summary is written.

The graph as data is :mod:`graph`'s; starting, watching and stopping the processes is
:mod:`supervisor`'s; this module is the run and the launcher node.
"""

import math
import os
import shutil
import signal
import sys
import threading
import time
from typing import Dict, List, Optional

import yaml

from . import config as config_mod
from .bagfile import bag_files
from .graph import (board_lockstep, COMPOSED, expected_graph, graph_nodes, process_groups,
                    simulated_time, write_params_file)
from .supervisor import executable_path, Processes, RunFailed  # noqa: F401 (the launcher's API)

WAIT_GRAPH_S = 60.0     # wall time allowed for the graph to come up
RECORDER_WRITE_FAILED = 3   # the recorder's exit code when its file cannot be written
#                             (recorder_node.EXIT_WRITE_FAILED; that module needs rclpy)
LIFECYCLE_S = 20.0      # wall time allowed for one lifecycle transition of the bridge
COILS_OFF_S = 2.0       # wall time allowed for the coils-off answers and commands


class Interrupted(Exception):
    """Ctrl-C or SIGTERM during the run (Run.check_interrupt)."""


class StoppedBeforeStart(Exception):
    """tuna stop while the graph was still coming up: it is stopped without being started."""


class Run:
    """One run: processes, the launcher node, the monitoring loop."""

    def __init__(self, cfg: Dict, run_dir: str, status: bool = True) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        self.status = status
        self.ns = cfg['namespace']
        self.name = os.path.basename(run_dir)
        self.mcap = os.path.join(run_dir, f'{self.name}.mcap')
        self.logs = os.path.join(run_dir, 'logs')
        self.procs = Processes(self.logs)
        self.sim_time = 0.0
        self.speed = 0.0
        self.msg_rate = 0
        self.interrupted = False
        self.stop_requested = False   # launcher/stop was called
        self.signal: Optional[int] = None   # SIGINT or SIGTERM received
        self.recorder_error = ''      # the recorder's last ERROR status (e.g. a full disk)
        self.started = False          # the graph was started (the simulator or the link)
        self.bridge_armed = False     # hbridge: the launcher activated the bridge
        self.ended = ''               # '', duration, stop, interrupted
        self.node = None
        self.rclpy = None
        self._executor = None
        self._spinner = None

    # ------------------------------------------------------------------ processes
    def start_processes(self, env: Dict[str, str]) -> None:
        os.makedirs(self.logs, exist_ok=True)
        nodes = graph_nodes(self.cfg, self.mcap)
        params = os.path.join(self.run_dir, 'params.yaml')
        write_params_file(params, self.ns, nodes)
        self.procs.start(process_groups(self.cfg, nodes), self.ns, params, env)

    def check_processes(self) -> None:
        if self.stop_requested and not self.started and not self.ended:
            raise StoppedBeforeStart()
        self.check_interrupt()
        gone = self.procs.exited()
        if gone is None:
            return
        name, code = gone
        if name == 'recorder' and code == RECORDER_WRITE_FAILED:
            # Its log may be on the same full disk: its last status says why.
            if self.node is not None:
                self.rclpy.spin_once(self.node, timeout_sec=0.2)
            why = self.recorder_error or 'no reason received'
            raise RunFailed(f'the recorder could not write the recording: {why} '
                            f'({disk_free(self.run_dir)})')
        raise RunFailed(f'{self.procs.what(name)} exited with code {code} during the run; '
                        f'log: {self.procs.log_files[name]}\n{self.procs.tail(name)}')

    def stop_processes(self) -> Dict[str, Optional[int]]:
        """SIGINT every node but the recorder, then the recorder; SIGKILL what hangs."""
        return self.procs.stop(last=('recorder',))

    # ------------------------------------------------------------------ the run
    def execute(self) -> None:
        """Bring the graph up, start it, follow it until its end (its duration, a stop request
        or Ctrl-C). The launcher node stays up for :meth:`coils_off` and :meth:`close`."""
        import rclpy
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from std_srvs.srv import Trigger
        from tuna_common import names, qos
        from tuna_msgs.msg import GaitCommand

        # No rclpy signal handler, so the context stays usable to switch the coils off before
        # the graph stops; and no KeyboardInterrupt either: raised inside an rclpy call it
        # comes out as a RuntimeError (a CI run: 'Unable to convert call argument'). Ctrl-C
        # and SIGTERM only set a flag, which the waits below check.
        rclpy.init(args=['--ros-args', '-r', f'__ns:={self.ns}'],
                   signal_handler_options=SignalHandlerOptions.NO)
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)
        self.rclpy = rclpy
        self.node = node = Node('launcher')
        node.create_service(Trigger, 'launcher/stop', self._on_stop)
        try:
            g = self.cfg['gait']
            gp = node.create_publisher(GaitCommand, names.GAIT_COMMAND, qos.LATCHED)
            msg = GaitCommand(frequency=float(g['frequency']),
                              phase_lag=float(g['phase_lag_pi']) * math.pi,
                              amplitude=[float(a) for a in g['amplitudes']],
                              offset=[float(o) for o in g['offsets']],
                              drive_mode=names.drive_mode_code(g['drive_mode']))
            gp.publish(msg)

            def on_clock(m):
                self.sim_time = m.clock.sec + m.clock.nanosec * 1e-9

            def on_odom(m):
                self.speed = m.twist.twist.linear.x

            def on_diag(m):
                for st in m.status:
                    if st.name == 'recorder':
                        if st.level == DiagnosticStatus.ERROR:
                            self.recorder_error = st.message
                        for kv in st.values:
                            if kv.key == 'messages_per_second':
                                self.msg_rate = int(kv.value)
                    elif st.name == f'{self.ns.rstrip("/")}/hbridge':
                        self.link = (st.level, st.message)

            node.create_subscription(Clock, names.CLOCK, on_clock, qos.STREAM)
            node.create_subscription(Odometry, names.ODOM, on_odom,
                                     qos.sensor_data(simulated_time(self.cfg)))
            node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, qos.STATUS)
            start = node.create_client(Trigger, 'sim/start')
            ready = [node.create_client(Trigger, f'{name}/ready')
                     for name in ('recorder', 'state_publisher')]

            self._wait_for_graph(node, rclpy)
            self.apply_realtime()
            for client in ready:
                self._wait_until_ready(node, rclpy, client)
            if self.cfg['backend'] == 'hbridge':
                self._arm_bridge(node, rclpy)
                # A lockstep board: the bridge publishes its steps from hbridge/start on.
                start = node.create_client(Trigger, 'hbridge/start') \
                    if board_lockstep(self.cfg) else None
            if start is not None:
                if not start.wait_for_service(timeout_sec=10.0):
                    raise RunFailed(f'the {start.srv_name} service is not offered')
                # The simulator starts once DDS has matched all its endpoints; until then it
                # answers with what it still waits for.
                deadline = time.monotonic() + 20.0
                while True:
                    fut = start.call_async(Trigger.Request())
                    rclpy.spin_until_future_complete(node, fut, timeout_sec=10.0)
                    if fut.done() and fut.result().success:
                        break
                    why = fut.result().message if fut.done() else 'no answer'
                    if time.monotonic() > deadline or not why.startswith('not yet matched'):
                        raise RunFailed(f'{start.srv_name} refused to start: ' + why)
                    self.check_processes()
                    time.sleep(0.05)
            self.started = True
            self._follow(node, rclpy)
            if self.ended == 'stop':
                print('stop requested (tuna stop): stopping the graph', file=sys.stderr)
            # Let the last samples reach the recorder before the nodes go.
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.05)
        except StoppedBeforeStart:
            self.ended = 'stop'
            print('stop requested (tuna stop) before the run started: stopping the graph',
                  file=sys.stderr)
        except Interrupted:
            self.interrupted = True
            self.ended = 'interrupted'
            name = signal.Signals(self.signal).name
            print(f'\ninterrupted ({name}): stopping the graph', file=sys.stderr)

    def _on_signal(self, signum, frame) -> None:
        if self.signal is None:
            self.signal = signum

    def check_interrupt(self) -> None:
        """Raise Interrupted once Ctrl-C or SIGTERM has come (checked where the run waits)."""
        if self.signal is not None and not self.ended:
            raise Interrupted()

    def _on_stop(self, request, response):
        """launcher/stop (tuna stop): end the run as Ctrl-C does."""
        response.success = True
        if self.ended:
            response.message = f'run {self.name} is already stopping ({self.ended})'
        else:
            self.stop_requested = True
            response.message = (f'stopping run {self.name}: coils off, then the graph; '
                                f'summary in {os.path.join(self.run_dir, "summary.txt")}')
        return response

    def coils_off(self) -> None:
        """Every joint controller commands 0 V with its coil disabled: their coils_enabled
        parameter is cleared, then (while the graph still steps) the launcher waits until each
        joint's coil command says so. The launcher node spins in a thread from here on, so a
        second ``tuna stop`` gets its answer while the graph stops."""
        if self.node is None:
            return
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from tuna_common import names
        from tuna_msgs.msg import CoilCommand
        node = self.node
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(node)
        self._spinner = threading.Thread(target=self._executor.spin, name='launcher-spin',
                                         daemon=True)
        self._spinner.start()
        if not self.started:
            return   # nothing was driven yet
        n = config_mod.n_joints(self.cfg)
        off = set()

        def on_command(m):
            if not m.enable and m.voltage == 0.0:
                off.add(m.joint_index)

        volatile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        subs = [node.create_subscription(CoilCommand, names.coil_command(i), on_command,
                                         volatile) for i in range(1, n + 1)]
        request = SetParameters.Request(
            parameters=[Parameter('coils_enabled', value=False).to_parameter_msg()])
        deadline = time.monotonic() + COILS_OFF_S
        futures = {}
        for i in range(1, n + 1):
            if not self.node_alive(f'joint{i}_controller'):
                continue   # gone (it ended the run): its joint is the bridge's or the sim's
            client = node.create_client(SetParameters, f'joint{i}_controller/set_parameters')
            if client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                futures[i] = client.call_async(request)
        while time.monotonic() < deadline and not all(f.done() for f in futures.values()):
            time.sleep(0.01)
        told = sorted(i for i, f in futures.items()
                      if f.done() and f.result().results and f.result().results[0].successful)
        # A lockstep run (simulator or board) that reached its end steps no more, so no
        # command comes; nor does one once the node standing for the fish is gone (no joint
        # state, so no controller answers; the board's watchdog cuts its coils).
        fish = 'hbridge' if self.cfg['backend'] == 'hbridge' else 'sim'
        stepping = (not simulated_time(self.cfg) or self.ended != 'duration') \
            and self.node_alive(fish)
        while stepping and time.monotonic() < deadline and not off >= set(told):
            time.sleep(0.01)
        missing = [i for i in range(1, n + 1) if i not in told
                   and self.node_alive(f'joint{i}_controller')]
        if missing:
            print(f'warning: joint controller(s) {missing} did not answer the coils-off '
                  'request', file=sys.stderr)
        elif stepping and not off >= set(told):
            print(f'warning: no 0 V command seen from joint(s) {sorted(set(told) - off)} '
                  f'within {COILS_OFF_S:g} s', file=sys.stderr)
        for sub in subs:
            node.destroy_subscription(sub)

    def node_alive(self, name: str) -> bool:
        """The node's process (or the composed one holding it) is running."""
        return self.procs.alive(name)

    def close(self) -> None:
        """The launcher node leaves the graph (``tuna stop`` waits for that)."""
        if self.node is None:
            return
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=1.0)
            self._spinner.join(timeout=2.0)
        self.node.destroy_node()
        self.node = None
        self.rclpy.try_shutdown()

    def _wait_for_graph(self, node, rclpy) -> None:
        expected = expected_graph(self.cfg)
        deadline = time.monotonic() + WAIT_GRAPH_S
        missing: List[str] = []
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            self.check_processes()
            missing = []
            for topic, (pubs, subs) in expected.items():
                full = topic if topic.startswith('/') else f'{self.ns}/{topic}'
                have_p = {i.node_name for i in node.get_publishers_info_by_topic(full)}
                have_s = {i.node_name for i in node.get_subscriptions_info_by_topic(full)}
                for p in pubs - have_p:
                    missing.append(f'{p} publishing {full}')
                for s in subs - have_s:
                    missing.append(f'{s} subscribing {full}')
            if not missing:
                return
        raise RunFailed(f'the graph did not come up within {WAIT_GRAPH_S} s; missing: '
                        + ', '.join(missing[:8]) + (' ...' if len(missing) > 8 else ''))

    def _wait_until_ready(self, node, rclpy, ready) -> None:
        """Until a node's ready service answers success: the recorder once it has matched
        every publisher (what is published before is missing from the recording), the state
        publisher once it has the cpg's active gait (for its first caption). Else two lockstep
        runs would not record the same."""
        who = ready.srv_name.rsplit('/', 2)[-2]
        if not ready.wait_for_service(timeout_sec=10.0):
            raise RunFailed(f'the {who} offers no ready service')
        deadline = time.monotonic() + 20.0
        while True:
            fut = ready.call_async(ready.srv_type.Request())
            rclpy.spin_until_future_complete(node, fut, timeout_sec=10.0)
            if fut.done() and fut.result().success:
                return
            why = fut.result().message if fut.done() else 'no answer'
            if time.monotonic() > deadline:
                raise RunFailed(f'the {who} is not ready: ' + why)
            self.check_processes()
            time.sleep(0.05)

    def apply_realtime(self) -> None:
        """The config's ``realtime``: SCHED_FIFO at its priority and/or CPU affinity for every
        thread of the latency-critical processes (the node standing for the fish, the joint
        controllers). Threads started later inherit both from the thread that starts them.
        Where the system refuses, a warning and normal scheduling."""
        rt = self.cfg.get('realtime') or {}
        prio, cpus = int(rt.get('priority', 0)), list(rt.get('cpus') or [])
        if not prio and not cpus:
            return
        hot = [n for n in self.procs.procs if n in ('hbridge', 'sim', COMPOSED)
               or n.endswith('_controller')]
        try:
            done = self.procs.set_scheduling(hot, prio, cpus)
        except PermissionError as exc:
            print(f'warning: real-time scheduling refused by the system ({exc.strerror}; '
                  'SCHED_FIFO needs root or CAP_SYS_NICE): normal scheduling',
                  file=sys.stderr)
            return
        what = ', '.join(filter(None, [f'SCHED_FIFO {prio}' if prio else '',
                                       f'CPUs {cpus}' if cpus else '']))
        print(f'real-time scheduling: {what} for ' + ', '.join(done), file=sys.stderr)

    def _arm_bridge(self, node, rclpy) -> None:
        """hbridge: configure the bridge (port, handshake, the board's configuration), then
        activate it (armed): a manager's transitions, as ros2_control's for its hardware."""
        from .lifecycle import BRIDGE, PATHS, Lifecycle

        def spin(dt: float) -> None:
            rclpy.spin_once(node, timeout_sec=dt)
            self.check_processes()
        self.link = getattr(self, 'link', None)
        lc = Lifecycle(node, BRIDGE, spin)
        try:
            if not lc.ready(WAIT_GRAPH_S):
                raise RunFailed('the bridge offers no lifecycle services')
            for label in PATHS[('unconfigured', 'active')]:
                ok = lc.change(label, LIFECYCLE_S)
                if not ok:
                    spin(0.5)
                    self.check_processes()   # a refused board ends the bridge: its line
                    why = self.link[1] if self.link else 'no status from the bridge'
                    raise RunFailed(f'the bridge did not {label} (board on '
                                    f'{self.cfg["port"]}): ' + (why if ok is False else
                                                                'no answer'))
            self.bridge_armed = True
        finally:
            lc.close()

    def disarm_bridge(self) -> None:
        """hbridge: deactivate the bridge (every coil off at the board) before the graph
        stops; the launcher node's executor spins from :meth:`coils_off` on."""
        if self.node is None or not self.bridge_armed:
            return
        from .lifecycle import BRIDGE, Lifecycle
        if not self.node_alive(BRIDGE):
            # Nothing to ask (and waiting LIFECYCLE_S for it would hold the rest up): the
            # board's watchdog cuts the coils once the commands stop.
            print('warning: the bridge is gone: the board\'s watchdog cuts the coils',
                  file=sys.stderr)
            return
        lc = Lifecycle(self.node, BRIDGE, None)
        try:
            done, what = lc.disarm(LIFECYCLE_S)
        finally:
            lc.close()
        if not done:
            print(f'warning: disarming the bridge failed: {what}', file=sys.stderr)

    def _follow(self, node, rclpy) -> None:
        duration = float(self.cfg['duration'])
        period = 1.0 / float(self.cfg['sim']['control_rate'])
        last_print = 0.0
        tty = self.status and sys.stderr.isatty()
        # With the fish's board there is no /clock: the run lasts `duration` of wall time.
        wall0 = None if simulated_time(self.cfg) else time.monotonic()
        last_progress = (time.monotonic(), self.sim_time)
        open_ended = duration <= 0.0
        while open_ended or self.sim_time < duration - 0.5 * period:
            if self.stop_requested:
                self.ended = 'stop'
                break
            rclpy.spin_once(node, timeout_sec=0.05)
            self.check_processes()
            now = time.monotonic()
            if wall0 is not None:
                self.sim_time = now - wall0
            if self.sim_time != last_progress[1]:
                last_progress = (now, self.sim_time)
            elif now - last_progress[0] > 30.0:
                raise RunFailed(f'simulated time stalled at {self.sim_time:.3f} s for 30 s')
            if self.status and now - last_print > (0.2 if tty else 2.0):
                last_print = now
                end = 'until stopped' if open_ended else f'/ {duration:.2f} s'
                line = (f't = {self.sim_time:6.2f} {end}   speed '
                        f'{self.speed:+.3f} m/s   {self.msg_rate:5d} msg/s')
                if tty:
                    sys.stderr.write('\r' + line + '   ')
                else:
                    sys.stderr.write(line + '\n')
                sys.stderr.flush()
        else:
            self.ended = 'duration'
        if tty:
            sys.stderr.write('\n')


def disk_free(path: str) -> str:
    """'N bytes free on the disk of PATH', or why that is not known."""
    try:
        return f'{shutil.disk_usage(path).free} bytes free on the disk of {path}'
    except OSError as exc:
        return f'free space of {path} unknown: {exc.strerror}'


def run_env(cfg: Dict) -> Dict[str, str]:
    env = dict(os.environ)
    if cfg.get('domain_id') is not None:
        env['ROS_DOMAIN_ID'] = str(cfg['domain_id'])
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def launch(cfg: Dict, status: bool = True) -> int:
    """Run the graph for cfg; print and save the summary. Returns the exit code."""
    from .summary import format_summary, summarize
    name = cfg['name'] or time.strftime('%Y%m%d-%H%M%S')
    cfg = dict(cfg, name=name)
    run_dir = os.path.abspath(os.path.join(cfg['runs_dir'], name))
    if os.path.exists(bag_files(os.path.join(run_dir, f'{name}.mcap'))[0]):
        print(f'error: run folder {run_dir} already holds a recording; choose another --name',
              file=sys.stderr)
        return 1
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, 'config.yaml'), 'w', encoding='utf-8') as f:
        yaml.safe_dump(cfg, f, sort_keys=False)
    env = run_env(cfg)
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')
                       if k in env})
    run = Run(cfg, run_dir, status=status)
    code = 0
    wall0 = time.monotonic()
    try:
        run.start_processes(env)
        run.execute()
    except RunFailed as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 1
    finally:
        # From here on the graph stops in order whatever happens: a further Ctrl-C is
        # ignored (it would leave the recording open and the coils on).
        previous = {s: signal.signal(s, _still_stopping) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            try:
                run.coils_off()
                run.disarm_bridge()
            except Exception as exc:  # noqa: B902 - the nodes must be stopped regardless
                print(f'warning: coils off failed: {exc}', file=sys.stderr)
            codes = run.stop_processes()
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
    wall = time.monotonic() - wall0
    if code == 0 and codes.get('recorder') not in (0, None):
        print(f'error: the recorder exited with code {codes["recorder"]}; log: '
              f'{run.procs.log_files.get("recorder")}', file=sys.stderr)
        code = 1
    # The recording: <name>.mcap, or its split files <name>_<i>.mcap (bagfile.bag_files).
    if os.path.exists(bag_files(run.mcap)[0]):
        try:
            s = summarize(run.mcap, cfg)
            s['wall_time_s'] = wall
            s['interrupted'] = run.interrupted
            s['ended'] = run.ended or 'failed'
            text = format_summary(s, run_dir) + f'\nwall time {wall:.1f} s'
            print(text)
        except Exception as exc:  # noqa: B902 - a summary failure must not hide the run
            print(f'error: could not summarise {run.mcap}: {exc}', file=sys.stderr)
            code = code or 1
        else:
            try:
                with open(os.path.join(run_dir, 'summary.txt'), 'w', encoding='utf-8') as f:
                    f.write(text + '\n')
                with open(os.path.join(run_dir, 'summary.yaml'), 'w', encoding='utf-8') as f:
                    yaml.safe_dump(s, f, sort_keys=False)
            except OSError as exc:
                print(f'error: could not save the summary in {run_dir}: {exc.strerror}',
                      file=sys.stderr)
                code = code or 1
    run.close()
    if run.interrupted and code == 0:
        return 128 + run.signal   # 130 after Ctrl-C, 143 after SIGTERM, as a shell reports
    return code


def _still_stopping(signum, frame) -> None:
    print('\nstill stopping the graph (the recorder closes the file last)', file=sys.stderr)
