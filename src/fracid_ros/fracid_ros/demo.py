"""
The main job: the whole graph on one plant, one service call, the four fractional models.

Starts the four nodes as separate processes under one namespace (what a launch file does on a
ROS 2 install: ``trms_sim``, ``relay_pid``, ``recorder``, ``identifier``), waits until the
loops have reached the experiment's start time, calls ``start_experiment`` once, waits for the
``model`` message and prints the four transfer functions in the paper's notation.  The recorder
leaves the experiment's bag in ``--bag-directory``; the model is written beside it as
``<bag>.model.json`` (the model JSON of the interface page, for ``fracid validate``).

The experiment settings are the shipped ones (``relay_pid/config/<plant>.yaml`` and
:data:`relay_pid.presets.PRESETS`): the start time is the preset's ``t0``, the recorder takes
the largest power of two of samples that fits the preset's window, and its pre-window reaches
back to the rest before the setpoint steps (for the TRMS: to the settled operating point before
the experiment's own probe steps, which the start takes, 70 s before its relays, so that the
swing from the rest stays out of the record).

Run it with ``tools/demo`` (sets up the workspace first) or, in the workspace environment,
``python -m fracid_ros.demo --plant trms``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import threading
import time

from fracid_ros.core.messages import models_from_values
from fracid_ros.core.models import FractionalModel

PLANT_NAMES = ('trms', 'g1', 'g2', 'or3')
SETTLE_RETRY = 1.0          # wall s between start_experiment calls refused as "not settled"
START_HOLD = 1.0            # wall s trms_sim's lockstep waits with the graph connected (lockstep_start_hold)
#: wall s the demo waits, after an abort, for the recorder's verdict.  In lockstep the controller
#: can reach safety.max_duration (sim time) while a loaded recorder still works through samples
#: published long before the abort: a record complete before it is published and identified.
ABORT_GRACE = 30.0


@dataclasses.dataclass(frozen=True)
class Experiment:
    """What the demo runs for one plant."""

    plant: str                  # trms_sim's plant parameter
    controller_config: str      # relay_pid parameter file (in relay_pid's share/config)
    start_at: float             # sim s: the start_experiment call
    window: float               # s of relay after t0 (the preset's)
    sample_time: float
    pre_window: float           # s before t0 the recorder keeps
    lag_pairs: tuple = ()       # the identifier's lag_pairs: elements known to hold a zero

    @property
    def samples(self) -> int:
        """The recorder's M: the largest power of two of samples in the window."""
        n = int(math.floor(self.window / self.sample_time + 1e-9))
        return 1 << (n.bit_length() - 1)


def shipped_experiment(name: str) -> Experiment:
    """The shipped experiment of ``trms``, ``g1``, ``g2`` or ``or3`` (relay_pid's preset)."""
    from relay_pid.presets import get_preset
    from relay_pid.presets import relays_in
    from relay_pid.presets import static_steps
    preset = get_preset(name.upper())
    t0 = float(preset['t0'])
    relays = relays_in(preset)
    probes = static_steps(preset)
    # From 3 s before the first probe step (the operating point is settled there), or from the
    # rest at t = 0 (with room for a call that comes a little after t0: the whole record); the
    # pre-window counts back from the relays, which join the relay delay after the start.
    pre_window = relays - (min(probes) - 3.0) if probes else relays + 60.0
    # The column's published g33 is a lead-lag, 0.87 (11.61 s + 1) e^-s / ((3.89 s + 1)(18.8 s + 1)):
    # neither pole structure holds its zero, two lags in parallel do (README, "Plants of n loops").
    lag_pairs = ('g33',) if name == 'or3' else ()
    return Experiment(plant=name, controller_config=f'{name}.yaml', start_at=t0,
                      window=float(preset['window']), sample_time=float(preset['sample_time']),
                      pre_window=pre_window, lag_pairs=lag_pairs)


def described_experiment(plant: pathlib.Path, controller: pathlib.Path, t0: float,
                         window: float) -> Experiment:
    """
    The experiment on a plant a user describes (a trms_sim YAML file) with a relay_pid file.

    The sample time is the controller file's ``sample_time``; the record reaches back to t = 0.
    """
    import yaml
    for path in (plant, controller):
        if not path.is_file():
            raise FileNotFoundError(f'{path}: no such file')
    doc = yaml.safe_load(controller.read_text()) or {}
    params = next((v.get('ros__parameters', {}) for v in doc.values() if isinstance(v, dict)), {})
    if 'sample_time' not in params:
        raise ValueError(f'{controller}: no ros__parameters.sample_time; expected a relay_pid '
                         'parameter file (see src/relay_pid/config/g1.yaml)')
    return Experiment(plant=str(plant.resolve()), controller_config=str(controller.resolve()),
                      start_at=t0, window=window, sample_time=float(params['sample_time']),
                      pre_window=t0 + 60.0)


def _stem(plant: str) -> str:
    """A name for the plant's bags: ``g1``, or the YAML file's stem."""
    return pathlib.Path(plant).stem if plant.endswith(('.yaml', '.yml')) else plant


def _share(package: str) -> pathlib.Path:
    from ament_index_python.packages import get_package_share_directory
    return pathlib.Path(get_package_share_directory(package))


def _executable(package: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix
    path = pathlib.Path(get_package_prefix(package)) / 'lib' / package / name
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'{path}: not installed (run tools/setup)')
    return str(path)


def node_commands(experiment: Experiment, args: argparse.Namespace) -> dict[str, list[str]]:
    """The four nodes' command lines (the simulator last: lockstep starts once it is matched)."""
    ros = ['--ros-args', '-r', f'__ns:={args.namespace}']
    identifier = [_executable('fracid_ros', 'identifier'), *ros,
                  '--params-file', str(_share('fracid_ros') / 'config' / 'identifier.yaml')]
    if args.structure:
        identifier += ['-p', f'structure:={args.structure}']
    if args.samples:
        identifier += ['-p', f'samples:={args.samples}']
    lag_pairs = experiment.lag_pairs if args.lag_pair is None else tuple(args.lag_pair)
    if lag_pairs:
        identifier += ['-p', f'lag_pairs:=[{",".join(lag_pairs)}]']
    recorder = [_executable('fracid_ros', 'recorder'), *ros,
                '--params-file', str(_share('fracid_ros') / 'config' / 'recorder.yaml'),
                '-p', f'samples:={experiment.samples}',
                '-p', f'pre_window:={experiment.pre_window!r}',
                '-p', f'bag_directory:={args.bag_directory.resolve()}',
                '-p', f'bag_prefix:={args.bag_prefix or _stem(experiment.plant)}']
    if experiment.plant == 'trms':      # the bag states the TRMS's units, for the reports' axes
        from trms_sim.trms import INPUT_UNITS
        from trms_sim.trms import OUTPUT_UNITS
        recorder += ['-p', f'output_units:=[{",".join(OUTPUT_UNITS)}]',
                     '-p', f'input_units:=[{",".join(INPUT_UNITS)}]']
    if getattr(args, 'executor', None):     # the simulator and the controller (see --executor)
        ros = ['--executor', args.executor, *ros]
    controller = pathlib.Path(experiment.controller_config)
    if not controller.is_absolute():
        controller = _share('relay_pid') / 'config' / controller
    relay_pid = [_executable('relay_pid', 'relay_pid'), *ros, '--params-file', str(controller)]
    if args.snr is not None:
        # The settle bands of the shipped settings are for noise-free outputs; the call comes at
        # the preset's t0, which is settled by design.
        relay_pid += ['-p', 'settle.check:=false']
    # lockstep waits for both readers of state (relay_pid and the recorder), matched for a second
    # (the readers' side of a match can trail the simulator's): the record then starts at
    # sample 0, at rest
    sim = [_executable('trms_sim', 'trms_sim'), *ros, '-p', f'plant:={experiment.plant}',
           '-p', f'mode:={args.mode}', '-p', f'real_time_factor:={args.real_time_factor!r}',
           '-p', 'lockstep_subscribers:=2', '-p', f'lockstep_start_hold:={START_HOLD!r}']
    if args.snr is not None:
        sim += ['-p', f'noise.snr_db:={args.snr!r}', '-p', f'seed:={args.seed}']
    if args.mode == 'realtime':
        sim += ['-p', 'publish_clock:=true']
    return {'identifier': identifier, 'recorder': recorder, 'relay_pid': relay_pid,
            'trms_sim': sim}


class _Watcher:
    """The demo's own node: calls start_experiment, keeps what the graph publishes."""

    def __init__(self, context, namespace: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.msg import ParameterEvent
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        self.node = Node('demo', context=context, namespace=namespace)
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.lock = threading.Lock()
        self.sim_time = -1.0
        self.first_clock = None     # (monotonic s, sim s) of the first /clock message taken
        self.model = None
        self.summary = None
        self.statuses = {'experiment_status': [], 'identification_status': []}
        for topic in self.statuses:
            self.node.create_subscription(DiagnosticArray, topic, self._status(topic), latched)
        self.node.create_subscription(ParameterEvent, 'model', self._on_model, latched)
        self.node.create_subscription(String, 'model_summary', self._on_summary, latched)
        # /clock comes with every sample: on the spinning executor each one woke the demo (0.6-1.2
        # ms of CPU per sample, 15-20 % of what the graph took on two cores).  On a node of its
        # own, spun only when the demo reads the sim time, the latest one is taken (depth 1).
        self.clock_node = Node('demo_clock', context=context, namespace=namespace)
        self.clock_node.create_subscription(Clock, '/clock', self._on_clock, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.clock_executor = SingleThreadedExecutor(context=context)
        self.clock_executor.add_node(self.clock_node)
        self.start_client = self.node.create_client(Trigger, 'start_experiment')
        self.trigger = Trigger

    def _status(self, topic):
        def callback(msg):
            if msg.status:
                s = msg.status[0]
                with self.lock:
                    self.statuses[topic].append(
                        (time.monotonic(), s.message, {kv.key: kv.value for kv in s.values}))
        return callback

    def _on_model(self, msg):
        with self.lock:
            if self.model is None:
                self.model = (time.monotonic(), msg)

    def _on_summary(self, msg):
        with self.lock:
            self.summary = msg.data

    def _on_clock(self, msg):
        self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9
        if self.first_clock is None:
            self.first_clock = (time.monotonic(), self.sim_time)

    def sim_now(self) -> float:
        """The sim time of the latest ``/clock`` message (-1 before any); from the main thread."""
        self.clock_executor.spin_once(timeout_sec=0.0)
        return self.sim_time

    def since_first_clock(self, now: float, sample_time: float) -> tuple[float, float]:
        """
        The simulator's first sample (monotonic s) and its rate (samples per wall s) up to ``now``.

        From the first ``/clock`` message taken: sample 0's own when the subscription matched in
        time, otherwise a later one, and sample 0 is then put back at that rate.
        """
        seen_at, seen_sim = self.first_clock
        samples = (self.sim_time - seen_sim) / sample_time
        rate = samples / (now - seen_at) if samples >= 1.0 and now > seen_at else math.nan
        first = seen_at - seen_sim / sample_time / rate if seen_sim > 0.0 and rate > 0.0 else seen_at
        return first, rate

    def last(self, topic):
        with self.lock:
            return self.statuses[topic][-1] if self.statuses[topic] else None

    def graph_is_up(self) -> bool:
        n = self.node
        return (n.count_subscribers('state') >= 2 and n.count_publishers('command') >= 1
                and n.count_subscribers('command') >= 1
                and n.count_subscribers('experiment_status') >= 2
                and n.count_subscribers('dataset') >= 1 and n.count_publishers('model') >= 1)

    def start(self, timeout: float = 10.0):
        future = self.start_client.call_async(self.trigger.Request())
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise TimeoutError(f'start_experiment did not answer within {timeout} s')
        return future.result()


def models_from_event(msg) -> tuple[dict[str, FractionalModel], dict]:
    """The models (four, or c^2 for c loops) and the other values of a ``model`` ParameterEvent."""
    from rclpy.parameter import parameter_value_to_python
    values = {p.name: parameter_value_to_python(p.value) for p in msg.new_parameters}
    return models_from_values(values), values


def model_json(models: dict[str, FractionalModel], values: dict) -> dict:
    """The model JSON of the interface page from the ``model`` message's values."""
    out = {g: model.to_dict() for g, model in models.items()}
    channels = int(round(math.sqrt(len(models))))
    out['fit'] = {f'y{i + 1}': {'cost': values.get(f'y{i + 1}.cost'), 'e_t': values.get(f'y{i + 1}.e_t')}
                  for i in range(channels)}
    for key in ('samples', 'sample_time', 'structure', 'warnings'):
        out[key] = values.get(key)
    out['diagnostics'] = {'ok': values.get('ok', True), 'reasons': list(values.get('reasons') or [])}
    return out


def truth_errors(plant: str, models: dict[str, FractionalModel]) -> dict[str, float]:
    """e_f of each element against the true one, for the linear plants (empty for the TRMS)."""
    if plant not in ('g1', 'g2', 'or3'):
        return {}
    from fracid_ros.core.metrics import frequency_error
    from trms_sim.linear import plant_spec
    true = plant_spec(plant).elements
    return {f'g{i + 1}{j + 1}': frequency_error(models[f'g{i + 1}{j + 1}'], true[i][j])
            for i in range(len(true)) for j in range(len(true))}


def _say(text: str) -> None:
    print(f'[demo] {text}', flush=True)


def _use_fastdds_profile() -> None:
    """The executables' Fast DDS profile for the demo's own participant too (and the nodes')."""
    from fracid_ros.executables import use_fastdds_profile
    try:
        # The demo's participant runs before the simulator starts: with Fast DDS's 3 s
        # announcements the simulator's /clock reached the demo up to 3 s late.
        use_fastdds_profile()
    except OSError as error:
        _say(f'the Fast DDS profile could not be written ({error}); using its defaults')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='demo', description='Run the graph on a simulated plant: one start_experiment call, '
        'the bag and the four fractional models.')
    parser.add_argument('--plant', default='trms',
                        help='trms, g1, g2 or or3 (the shipped experiments; default trms), or a '
                        'trms_sim plant YAML file (then --controller and --t0 too)')
    parser.add_argument('--controller', type=pathlib.Path, default=None,
                        help='relay_pid parameter file for a YAML plant')
    parser.add_argument('--t0', type=float, default=None,
                        help='sim s of the start_experiment call, for a YAML plant')
    parser.add_argument('--window', type=float, default=None,
                        help='s of relay the recorder takes, for a YAML plant (default 128)')
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep',
                        help='lockstep: as fast as the graph runs; realtime: paced by the wall '
                        'clock (times --real-time-factor), to watch it live')
    parser.add_argument('--real-time-factor', type=float, default=1.0)
    parser.add_argument('--structure', choices=('auto', 'fo1', 'fo2', 'foptd'), default=None,
                        help="the identifier's model structure (default: its config, auto)")
    parser.add_argument('--samples', type=int, default=None,
                        help="the identifier's criterion blocks M (default: one per sample)")
    parser.add_argument('--lag-pair', action='append', default=None, metavar='gIJ',
                        help="an element the identifier fits as two lags in parallel (its lag_pairs; "
                             "repeatable; default: g33 for or3, none for the others)")
    parser.add_argument('--snr', type=float, default=None, help='measurement noise, SNR in dB')
    parser.add_argument('--seed', type=int, default=0, help='noise seed')
    parser.add_argument('--namespace', default=None, help='graph namespace (default: /<plant>)')
    parser.add_argument('--bag-directory', type=pathlib.Path, default=pathlib.Path('bags'))
    parser.add_argument('--bag-prefix', default=None,
                        help='bag names <prefix>_<date>_<time> (default: the plant)')
    parser.add_argument('--executor', choices=('single', 'events'), default='events',
                        help="the executor of trms_sim and relay_pid (default: events, rclpy's C++ "
                        'EventsExecutor, about twice the lockstep rate of single; the recorder and '
                        'the identifier run on single)')
    parser.add_argument('--timeout', type=float, default=240.0,
                        help='wall s for the whole run before giving up')
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.plant in PLANT_NAMES:
        if args.controller or args.t0 is not None or args.window is not None:
            parser.error('--controller, --t0 and --window are for a YAML plant; the shipped '
                         f'experiment of {args.plant} has its own')
        experiment = shipped_experiment(args.plant)
    elif args.plant.endswith(('.yaml', '.yml')):
        if args.controller is None or args.t0 is None:
            parser.error(f'a YAML plant ({args.plant}) needs --controller FILE and --t0 S')
        try:
            experiment = described_experiment(pathlib.Path(args.plant), args.controller, args.t0,
                                              128.0 if args.window is None else args.window)
        except (FileNotFoundError, ValueError) as exc:
            parser.error(str(exc))
    else:
        parser.error(f"--plant must be one of {', '.join(PLANT_NAMES)} or a .yaml file, got "
                     f'{args.plant!r}')
    args.namespace = args.namespace or '/' + (
        args.plant if args.plant in PLANT_NAMES else 'plant')
    commands = node_commands(experiment, args)
    args.bag_directory.mkdir(parents=True, exist_ok=True)
    before = set(args.bag_directory.iterdir())

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    began = time.monotonic()
    _use_fastdds_profile()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.SignalHandlerOptions.NO)
    watcher = _Watcher(context, args.namespace)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(watcher.node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    logs = tempfile.TemporaryDirectory(prefix='fracid_demo_')
    procs: dict[str, subprocess.Popen] = {}
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    code = 1
    stopped = set()             # the processes the demo ended itself once the record was in

    def alive_or_raise():
        for name, proc in procs.items():
            if proc.poll() is not None and not (name in stopped and proc.returncode == 0):
                tail = pathlib.Path(logs.name, f'{name}.log').read_text()[-2000:]
                raise RuntimeError(f'{name} exited with {proc.returncode}:\n{tail}')
        if time.monotonic() - began > args.timeout:
            raise TimeoutError(f'no model within {args.timeout:g} s')

    try:
        _say(f'plant {args.plant} in {args.mode} under {args.namespace}: relays in at '
             f't = {experiment.start_at:g} s, M = {experiment.samples} samples of '
             f'{experiment.sample_time:g} s, pre-window {experiment.pre_window:g} s')
        for name, command in commands.items():
            if name == 'trms_sim':
                # every endpoint of the other three is matched before lockstep runs
                while not watcher.graph_is_up():
                    alive_or_raise()
                    time.sleep(0.05)
                time.sleep(1.0)
            with open(pathlib.Path(logs.name, f'{name}.log'), 'w') as log:
                procs[name] = subprocess.Popen(command, env=env, stdout=log,
                                               stderr=subprocess.STDOUT)
            _say(f'started {name}')
        started = time.monotonic()
        startup = started - began
        last_report = 0.0
        while watcher.sim_now() < experiment.start_at:
            alive_or_raise()
            now = time.monotonic()
            if now - last_report > 2.0 and watcher.first_clock is not None:
                seen_at, seen_sim = watcher.first_clock
                speed = (watcher.sim_time - seen_sim) / max(now - seen_at, 1e-9)
                _say(f'sim t = {watcher.sim_time:6.1f} s of {experiment.start_at:g} s '
                     f'({speed:.0f} sim s per wall s)')
                last_report = now
            time.sleep(0.02)
        while True:
            answer = watcher.start(timeout=10.0)
            if answer.success or 'not settled' not in answer.message:
                break
            alive_or_raise()
            time.sleep(SETTLE_RETRY)
        if not answer.success:
            raise RuntimeError(f'start_experiment refused: {answer.message}')
        called = time.monotonic()
        watcher.sim_now()
        # The simulator's start (its process, the graph's match, the start hold) is a stage of
        # its own, and the lockstep rate counts from the first sample: from the process start,
        # 2-7 s of start made the column's 800 samples to t0 read a tenth of the TRMS's rate.
        first_sample, rate = watcher.since_first_clock(called, experiment.sample_time)
        simulator = f'simulator up {first_sample - started:.1f} s'
        to_t0 = (f'lockstep to t0 {called - first_sample:.1f} s ({rate:.0f} samples/s)'
                 if args.mode == 'lockstep' else f'to t0 {called - first_sample:.1f} s')
        _say(f'start_experiment at sim t = {watcher.sim_time:.2f} s: {answer.message}')
        last_state = None
        recorded_at = None
        aborted_at = None
        while watcher.model is None:
            alive_or_raise()
            watcher.sim_now()
            ident = watcher.last('identification_status')
            if ident is not None and ident[1] == 'failed':
                raise RuntimeError(f"identification failed: {ident[2].get('reason', '')}")
            status = watcher.last('experiment_status')
            state = (status[1] if status else None, ident[1] if ident else None)
            now = time.monotonic()
            if state != last_state or now - last_report > 2.0:
                _say(f'sim t = {watcher.sim_time:6.1f} s; experiment {state[0]}, '
                     f'identification {state[1] or "waiting for the dataset"}')
                last_state, last_report = state, now
            identifying = ident is not None and ident[1] in ('running', 'done')
            if recorded_at is None and status and (status[1] == 'done' or identifying):
                recorded_at = now
            if status and status[1] == 'aborted' and not identifying:
                if aborted_at is None:
                    aborted_at = now
                    _say(f"the experiment was aborted ({status[2].get('reason', '')}); waiting up "
                         f'to {ABORT_GRACE:g} s for the recorder: a record complete before the '
                         'abort is still identified')
                elif now - aborted_at > ABORT_GRACE:
                    raise RuntimeError(f"the experiment was aborted: {status[2].get('reason', '')}"
                                       ', and no dataset reached the identifier')
            if (args.mode == 'lockstep' and status and (status[1] == 'done' or identifying)
                    and procs['trms_sim'].poll() is None):
                # The record is in (the recorder stops the experiment once it has it): a lockstep
                # simulator would only take the CPU from the fit.  The controller goes with it:
                # without states its watchdog would command the safe input with an error.
                for name in ('trms_sim', 'relay_pid'):
                    stopped.add(name)
                    procs[name].send_signal(signal.SIGINT)
                for name in ('trms_sim', 'relay_pid'):
                    procs[name].wait(timeout=15.0)
                watcher.sim_now()
                _say(f'experiment recorded; simulator and controller stopped at sim t = '
                     f'{watcher.sim_time:.1f} s')
            time.sleep(0.05)
        model_at, msg = watcher.model
        models, values = models_from_event(msg)
        ident = watcher.last('identification_status')
        fit_s = ident[2].get('elapsed', '?') if ident else '?'
        print()
        for g, model in models.items():
            print(model.format(g))
        reasons = list(values.get('reasons') or [])
        for reason in reasons:
            print(f'not ok: {reason}')
        for warning in values.get('warnings') or []:
            if warning not in reasons:
                print(f'warning: {warning}')
        print('verdict: ' + ('ok, the models can be used' if values.get('ok', True)
                             else 'not ok, the models must not be used as they are (the reasons above)'))
        errors = truth_errors(args.plant, models)
        if errors:
            print('e_f (eq. 36, w_c = phase crossover of the true element): ' + ', '.join(
                f'{g} {e:.3g} %' for g, e in errors.items()))
        print()
        new_bags = sorted(set(args.bag_directory.iterdir()) - before)
        bag = next((b for b in reversed(new_bags) if (b / 'metadata.yaml').exists()), None)
        if bag is not None:
            path = bag.with_name(bag.name + '.model.json')
            path.write_text(json.dumps(model_json(models, values), indent=2) + '\n')
            _say(f'bag {bag}; model {path}')
        recorded_at = recorded_at or model_at
        _say(f'call -> model {model_at - called:.1f} s (fit {fit_s} s); whole run '
             f'{time.monotonic() - began:.1f} s')
        _say(f'stages: start-up {startup:.1f} s; {simulator}; {to_t0}; experiment recorded '
             f'{recorded_at - called:.1f} s; dataset to model {model_at - recorded_at:.1f} s')
        code = 0
    except (RuntimeError, TimeoutError, FileNotFoundError) as exc:
        print(f'demo: {exc}', file=sys.stderr)
        for name in procs:
            tail = pathlib.Path(logs.name, f'{name}.log').read_text().splitlines()[-8:]
            print(f'--- {name}:\n' + '\n'.join(tail), file=sys.stderr)
    except KeyboardInterrupt:
        print('demo: interrupted', file=sys.stderr)
        code = 130
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for name, proc in procs.items():
            try:
                proc.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        executor.shutdown()
        watcher.clock_executor.shutdown()
        # The spinning thread leaves its wait once the executor is shut down, and is joined
        # before the node and the context go: the demo aborted at exit (std::terminate, after
        # its models were printed) in two of three runs on a machine short of CPU, most likely
        # with this daemon thread still inside rcl.
        spinner.join(timeout=5.0)
        watcher.node.destroy_node()
        watcher.clock_node.destroy_node()
        rclpy.try_shutdown(context=context)
        logs.cleanup()
    return code


if __name__ == '__main__':
    sys.exit(main())
