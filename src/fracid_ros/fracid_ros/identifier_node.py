"""
ROS 2 adapter of the single-step identification (:func:`fracid_ros.core.identify`) of TITO
plants and of plants of n loops.

The maths lives in :mod:`fracid_ros.core`; this node moves a ``dataset`` into the core, runs the
fit in a worker (so that messages, services and parameter requests stay served while it runs)
and publishes what comes out.  The worker is a thread that runs the fit in a child process
(parameter ``fit_process``, default true; :mod:`fracid_ros.worker_process` says why), or in
itself when ``fit_process`` is false.

Interface (all names relative, so the node runs under a namespace; see ``docs/interfaces.md``):

* subscribes ``dataset`` (std_msgs/Float64MultiArray, reliable, transient local, depth 1): a
  6 x N row-major array, ``layout.dim[0]`` ``signal`` (size 6: t, u1, u2, y1, y2, relay),
  ``layout.dim[1]`` ``sample`` (size N); a plant of c loops has 2c + 2 signals (t, u1..uc,
  y1..yc, relay), and the fit has the c^2 elements it gives.  A malformed dataset (wrong layout,
  NaN, non-uniform time, no relay switch, ...) is dropped with a throttled warning.
* publishes ``model`` (rcl_interfaces/ParameterEvent, reliable, transient local, depth 1) after
  each successful fit: ``node`` = this node's full name; ``new_parameters`` =
  ``g.num_coefficients``, ``g.num_orders``, ``g.den_coefficients``, ``g.den_orders``
  (DOUBLE_ARRAY, highest order first) and ``g.delay`` (DOUBLE) for g in g11, g12, g21, g22;
  ``y1.cost``, ``y2.cost``, ``y1.e_t``, ``y2.e_t`` (DOUBLE), ``samples`` (INTEGER),
  ``sample_time`` (DOUBLE, the block width), ``structure`` (STRING) and ``warnings``
  (STRING_ARRAY); additions to ``docs/interfaces.md``: ``ok`` (BOOL, the verdict), ``reasons``
  (STRING_ARRAY, why not ok), ``g.band_frequencies`` and ``g.band_radius`` (DOUBLE_ARRAY, the
  95 % radius of the element's frequency response there); for c loops g in g11..gcc (by rows)
  and the costs and e_t of y1..yc.  A fit that did not converge never
  publishes a model; one that converged but is not ok does, with ``ok`` false, so that a tuner
  that verifies on the plant (the autotune) can still use it and any other reader can refuse it.
* publishes ``model_summary`` (std_msgs/String, reliable, transient local, depth 1): the four
  models (c^2 for c loops) in plain text, one per line (:meth:`IdentificationResult.summary`), or
  ``identification failed: <reason>``.
* publishes ``identification_status`` (diagnostic_msgs/DiagnosticArray, reliable, transient
  local, depth 1; an addition to ``docs/interfaces.md``) on every change: ``status[0].name`` =
  ``identification``, ``message`` one of ``idle``, ``running``, ``done``, ``failed``; ``values``
  hold ``reason`` (empty unless failed), ``trigger`` (dataset or service), ``dataset_samples``,
  ``queued`` (true/false; ``queued_samples`` when true: ``running`` is published again when a
  dataset is queued) and, once a fit ended, ``elapsed`` (s); ``done`` adds ``structure``,
  ``samples``, ``warnings`` (their count; level WARN when there are any) and ``ok`` (true or
  false; when false, ``reason`` says why the model must not be used).
* service ``identify`` (std_srvs/Trigger): fit again on the last valid dataset with the current
  parameters; refused with a reason when there is none or a fit is running.  The answer comes at
  once; the result follows on the topics above.
* parameters: the identification settings in :data:`SETTINGS` (changeable at run time; they apply
  to the next fit), and after the first fit the model itself under ``model.`` (``model.g11.delay``,
  ``model.samples``, ... : the names of the ``model`` message with a ``model.`` prefix, because
  ``structure`` and ``samples`` are settings too).  So a parameter dump of the node holds the model
  file; the ``model.`` parameters are outputs, set only by the node (a fit of another number of
  loops than the one before removes the elements it does not have).

One fit runs at a time.  A dataset that arrives while a fit runs is queued; a newer one replaces
it (the older one is dropped, and the log says so).  The queued dataset is fitted when the running
fit's result has been published.
"""

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from fracid_ros import executables
from fracid_ros.core.errors import FracidError
from fracid_ros.core.identification import Bounds
from fracid_ros.core.identification import CRITERIA
from fracid_ros.core.identification import identify
from fracid_ros.core.identification import IdentificationOptions
from fracid_ros.core.identification import STRUCTURES
from fracid_ros.core.identification import TRANSIENTS
from fracid_ros.core.record import format_time
from fracid_ros.core.record import Record
from fracid_ros.hand_back import HandBack
from fracid_ros.messages import dataset_array
from fracid_ros.messages import model_parameters
from fracid_ros.worker_process import ProcessCall
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import Header
from std_msgs.msg import String
from std_srvs.srv import Trigger

#: Requests queued per service: the default 10 dropped 39 of 50 simultaneous calls, whose
#: callers then waited for ever.
SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)

__all__ = ['IdentifierNode', 'SETTINGS', 'STATUS_NAME', 'dataset_array', 'main',
           'model_parameters', 'options_from_parameters']

STATUS_NAME = 'identification'
MODEL_PREFIX = 'model.'
#: Seconds destroy_node() waits for a running fit before leaving it to its daemon thread.
WORKER_JOIN_TIMEOUT = 1.0

_DOUBLE = ParameterType.PARAMETER_DOUBLE
_INTEGER = ParameterType.PARAMETER_INTEGER
_STRING = ParameterType.PARAMETER_STRING
_DOUBLE_ARRAY = ParameterType.PARAMETER_DOUBLE_ARRAY
_STRING_ARRAY = ParameterType.PARAMETER_STRING_ARRAY
_TYPES = {_DOUBLE: Parameter.Type.DOUBLE, _INTEGER: Parameter.Type.INTEGER,
          _STRING: Parameter.Type.STRING, _DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
          _STRING_ARRAY: Parameter.Type.STRING_ARRAY}


def _s(kind, default, description, lo=None, hi=None, constraints=''):
    return {'type': kind, 'default': default, 'description': description, 'range': (lo, hi),
            'constraints': constraints}


_BOUNDS_RULE = '[low, high] with low < high, or empty for the core default'

#: The identification settings: name -> type, default, description, (min, max), constraints.
#: ``bounds.*`` have no default value (empty): the core's default box.
SETTINGS = {
    'structure': _s(_STRING, 'auto', 'model of every path: fo1 = single fractional pole '
                    '(eq. 25), fo2 = double fractional pole (eq. 27), auto = the better of the two '
                    'by BIC, foptd = integer first order plus delay',
                    constraints='one of ' + ', '.join(STRUCTURES)),
    'samples': _s(_INTEGER, 0, 'blocks M of the operational matrices over the window; 0 = one '
                  'block per sample of the window (the core default)', 0, 1 << 20,
                  constraints='0 or an integer >= 16'),
    'window': _s(_DOUBLE, 0.0, 'length of the fitted span after t0 [s]; 0 = to the end of the '
                 'dataset', 0.0, 1e9),
    'criterion': _s(_STRING, 'ise', 'residual weights: ise (1), iste (k, eq. 34) or itse '
                    '(sqrt k)', constraints='one of ' + ', '.join(CRITERIA)),
    'transient': _s(_STRING, 'auto', 'auto: also fit the dataset from its rest (when it starts at '
                    'rest) and compare with the relay window\'s own fit; on: only that; off: the relay '
                    'window only', constraints='one of ' + ', '.join(TRANSIENTS)),
    'rest_before': _s(_DOUBLE_ARRAY, None, 'u1, u2, y1, y2 (u1..uc, y1..yc of c loops) at which the '
                      'process rested before the dataset\'s first sample (a record that starts at the '
                      'setpoint step); empty = found in the record, or none',
                      constraints='four finite numbers (2c for c loops), or empty'),
    'bounds.order': _s(_DOUBLE_ARRAY, None, 'search bounds of the fractional orders '
                       '(default [0.3, 1.6])', constraints=_BOUNDS_RULE),
    'bounds.delay': _s(_DOUBLE_ARRAY, None, 'search bounds of the delays [s] (default '
                       '[0, window / 4])', constraints=_BOUNDS_RULE + '; low >= 0'),
    'bounds.tau': _s(_DOUBLE_ARRAY, None, 'search bounds of the time constants [s] (default '
                     'from the block width to five window lengths)',
                     constraints=_BOUNDS_RULE + '; low > 0'),
    'candidates': _s(_INTEGER, 0, 'Sobol candidates per path in the global screening, a power '
                     'of two; 0 = the core default (512)', 0, 1 << 20,
                     constraints='0 or a power of two >= 2'),
    'local_starts': _s(_INTEGER, 8, 'best distinct candidate pairs refined by local least '
                       'squares', 1, 1024),
    'seed': _s(_INTEGER, 0, 'seed of the global search (the fit is deterministic for a seed)',
               0, (1 << 31) - 1),
    'restarts': _s(_INTEGER, 0, 'independent searches from other starts for an output whose fit '
                   'leaves more of the relay window unexplained than the noise (each costs about one '
                   'search)', 0, 16),
    'lag_pairs': _s(_STRING_ARRAY, None, 'elements fitted as two fractional lags in parallel with one delay '
                    '(an element with a zero, such as a lead-lag), e.g. [g33]; empty = none',
                    constraints='element names gij of the record\'s loops, each once, or empty'),
    'mode_pairs': _s(_STRING_ARRAY, None, 'elements fitted as two poles of the structure in parallel with one '
                     'delay: under fo2 two modes (a plant with two lightly damped modes), e.g. [g11]; empty = none',
                     constraints='element names gij of the record\'s loops, each once, not in lag_pairs, or empty'),
    'noise_model': _s(_STRING, 'auto', 'auto: refit an output by prediction error through an autoregressive '
                      'model of its coloured residuals where that explains the record as well; off: output '
                      'error only', constraints='auto or off'),
}


def _descriptor(name, spec):
    lo, hi = spec['range']
    descriptor = ParameterDescriptor(name=name, type=spec['type'], description=spec['description'],
                                     additional_constraints=spec['constraints'])
    if spec['type'] == _DOUBLE and lo is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
    elif spec['type'] == _INTEGER and lo is not None:
        descriptor.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return descriptor


def _bounds_pair(name, value):
    if value is None or len(value) == 0:
        return None
    if len(value) != 2:
        raise ValueError(f'{name} must be [low, high] or empty; got {list(value)!r}')
    return (float(value[0]), float(value[1]))


def options_from_parameters(values):
    """
    Build the :class:`IdentificationOptions` a dict of settings (names as in SETTINGS) describes.

    Missing names take their defaults; 0 for ``samples``, ``window`` and ``candidates`` and empty
    bounds mean the core's default.  No ROS is needed.

    :raises ValueError: naming the setting and the rule, for values the core refuses.
    """
    v = {name: spec['default'] for name, spec in SETTINGS.items()}
    v.update(values)
    bounds = {}
    for key in ('order', 'delay', 'tau'):
        pair = _bounds_pair(f'bounds.{key}', v[f'bounds.{key}'])
        if pair is not None:
            bounds[key] = pair
    try:
        return IdentificationOptions(
            structure=v['structure'], samples=v['samples'] or None, window=v['window'] or None,
            criterion=v['criterion'], transient=v['transient'], bounds=Bounds(**bounds),
            rest_before=tuple(v['rest_before']) if v['rest_before'] is not None and len(v['rest_before']) else None,
            candidates=v['candidates'] or None, local_starts=v['local_starts'], seed=v['seed'],
            restarts=v['restarts'], noise_model=v['noise_model'],
            lag_pairs=tuple(v['lag_pairs']) if v['lag_pairs'] is not None else (),
            mode_pairs=tuple(v['mode_pairs']) if v['mode_pairs'] is not None else ())
    except TypeError as exc:
        raise ValueError(str(exc)) from None


class _Job:
    """One fit: a record, the options in force when it was submitted, and what asked for it."""

    def __init__(self, record, options, trigger):
        self.record = record
        self.options = options
        self.trigger = trigger
        self.result = None
        self.error = None
        self.elapsed = 0.0
        self.call = None              # the ProcessCall when the fit runs in a child process


class IdentifierNode(Node):
    """
    Identify g11, g12, g21, g22 (g11..gcc of a dataset of c loops) from each ``dataset`` and
    publish them as a ``model``.

    Keyword arguments go to :class:`rclpy.node.Node` (context, namespace, parameter_overrides,
    cli_args, ...).  Bad settings raise at construction: out-of-range values with
    :class:`rclpy.exceptions.InvalidParameterValueException`, values the core refuses with
    :class:`ValueError`.
    """

    def __init__(self, **kwargs):
        super().__init__('identifier', **kwargs)
        try:
            self._setup()
        except Exception:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self):
        self._writing_model = False   # True while the node itself sets the model.* parameters
        self._settings = {}
        for name, spec in SETTINGS.items():
            default = spec['default']
            if default is None:
                # No default value: statically typed (an empty list has no type of its own),
                # then set to [] when no override gave a value, so that it reads back as [].
                kind = _TYPES[spec['type']]
                value = self.declare_parameter(name, kind, _descriptor(name, spec)).value
                if value is None:
                    value = []
                    self.set_parameters([Parameter(name, kind, value)])
                self._settings[name] = value
                continue
            self._settings[name] = self.declare_parameter(
                name, default, _descriptor(name, spec)).value
        options_from_parameters(self._settings)  # raises ValueError naming a bad setting
        self.declare_parameter('fit_process', True, ParameterDescriptor(
            description='run each fit in a child process (its own interpreter and core), not in the '
                        "node's worker thread; applies to the next fit"))
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # State below is touched only by executor callbacks (one thread); the worker hands its
        # job back through self._done.
        self._record = None           # last valid dataset
        self._job = None              # the running fit
        self._queued = None           # (record, trigger) waiting for the running fit
        self._worker = None
        self._call = None             # the running fit's child process, if any
        self._closing = False
        self._dropped = 0             # malformed datasets dropped

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST)
        self._model_pub = self.create_publisher(ParameterEvent, 'model', latched)
        self._summary_pub = self.create_publisher(String, 'model_summary', latched)
        self._status_pub = self.create_publisher(DiagnosticArray, 'identification_status', latched)
        self._dataset_sub = self.create_subscription(
            Float64MultiArray, 'dataset', self._on_dataset, latched)
        self._identify_srv = self.create_service(Trigger, 'identify', self._on_identify,
                                                 qos_profile=SERVICE_QOS)
        # publishing and parameter updates happen in the executor's thread only
        self._done = HandBack(self, self._on_fit_done)
        self._publish_status('idle')

    @property
    def dropped_datasets(self):
        """Number of malformed datasets dropped so far."""
        return self._dropped

    # ------------------------------------------------------------------ dataset
    def _on_dataset(self, msg):
        try:
            record = Record.from_dataset_array(dataset_array(msg))
        except ValueError as exc:
            self._dropped += 1
            self.get_logger().warning(f'dataset dropped ({self._dropped} so far): {exc}',
                                      throttle_duration_sec=5.0)
            return
        self._record = record
        self._submit(record, 'dataset')

    def _submit(self, record, trigger):
        if self._job is not None:
            if self._queued is not None:
                self.get_logger().info(
                    f'a fit is running: the queued dataset ({len(self._queued[0].t)} samples) is '
                    f'dropped for the newer one ({len(record.t)} samples)')
            else:
                self.get_logger().info(f'a fit is running: dataset ({len(record.t)} samples) '
                                       'queued; it is fitted next')
            self._queued = (record, trigger)
            self._publish_status('running', self._job)
            return False
        try:
            options = options_from_parameters(self._settings)
        except ValueError as exc:   # cannot happen: the settings were validated when set
            self._fail(_Job(record, None, trigger), str(exc))
            return False
        job = _Job(record, options, trigger)
        if self.get_parameter('fit_process').value:
            job.call = ProcessCall(identify, record, options)
            self._call = job.call
        self._job = job
        self._publish_status('running', job)
        self.get_logger().info(
            f'identifying ({trigger}): {len(record.t)} samples of {record.channels} loops at '
            f'{record.sample_time:g} s, t0 = {format_time(record.t0)} s, structure {options.structure}')
        self._worker = threading.Thread(target=self._fit, args=(job,), name='identifier-fit',
                                        daemon=True)
        self._worker.start()
        return True

    # ------------------------------------------------------------------ worker thread
    def _fit(self, job):
        """Run the core on ``job`` (worker thread); hand the outcome to the executor."""
        started = time.perf_counter()
        try:
            job.result = job.call.result() if job.call is not None else identify(job.record, job.options)
        except (FracidError, ValueError) as exc:   # bad data or an ill-posed problem
            job.error = str(exc)
        except Exception as exc:  # noqa: B902 - a failed fit must never kill the node
            job.error = f'{type(exc).__name__}: {exc}'
        job.elapsed = time.perf_counter() - started
        self._done.put(job)

    # ------------------------------------------------------------------ results
    def _on_fit_done(self, job):
        if job is self._job and not self._closing:
            self._job = None
            self._worker = None
            if job.error is not None:
                self._fail(job, job.error)
            elif not job.result.converged:
                reasons = [f'{k}: {f.message}' for k, f in job.result.fits.items()
                           if not f.converged]
                self._fail(job, 'the fit did not converge (' + '; '.join(reasons) + ')')
            else:
                self._publish_model(job)
        if self._job is None and self._queued is not None and not self._closing:
            record, trigger = self._queued
            self._queued = None
            self._submit(record, trigger)

    def _publish_model(self, job):
        result = job.result
        params = model_parameters(result)
        self._write_model_parameters(params)
        event = ParameterEvent(stamp=self.get_clock().now().to_msg(),
                               node=self.get_fully_qualified_name(),
                               new_parameters=[p.to_parameter_msg() for p in params])
        self._model_pub.publish(event)
        self._summary_pub.publish(String(data=result.summary()))
        self._publish_status('done', job)
        text = (f'identified in {job.elapsed:.2f} s ({result.structure}, M = {result.samples}, '
                f'h = {result.block_width:g} s, {len(result.warnings)} warning(s)):\n'
                f'{result.summary()}')
        # one call site per severity: rclpy refuses a call site whose severity changes
        if result.warnings:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def _write_model_parameters(self, params):
        """
        Hold the model as parameters ``model.<name>``: declared on first use, then set; those of
        the last model that this one does not have (elements of a plant of more loops, bands) are
        removed, so that the parameters are always one model.
        """
        self._writing_model = True
        try:
            held = self.get_parameters_by_prefix(MODEL_PREFIX.rstrip('.'))
            for name in sorted(set(held) - {p.name for p in params}):
                self.undeclare_parameter(MODEL_PREFIX + name)
            for p in params:
                name = MODEL_PREFIX + p.name
                if not self.has_parameter(name):
                    self.declare_parameter(
                        name, p.type_, ParameterDescriptor(
                            description=f'identified model: {p.name} of the last successful fit '
                                        '(as in the model message); set by the node only'),
                        ignore_override=True)
            outcome = self.set_parameters_atomically(
                [Parameter(MODEL_PREFIX + p.name, p.type_, p.value) for p in params])
            if not outcome.successful:
                self.get_logger().error(f'model parameters not updated: {outcome.reason}')
        finally:
            self._writing_model = False

    def _fail(self, job, reason):
        self.get_logger().error(f'identification failed ({job.trigger}, '
                                f'{len(job.record.t)} samples): {reason}')
        self._summary_pub.publish(String(data=f'identification failed: {reason}'))
        self._publish_status('failed', job, reason)

    def _publish_status(self, state, job=None, reason=''):
        level = {'idle': DiagnosticStatus.OK, 'running': DiagnosticStatus.OK,
                 'done': DiagnosticStatus.OK, 'failed': DiagnosticStatus.ERROR}[state]
        values = [KeyValue(key='reason', value=reason)]
        if job is not None:
            values += [KeyValue(key='trigger', value=job.trigger),
                       KeyValue(key='dataset_samples', value=str(len(job.record.t))),
                       KeyValue(key='queued', value=str(self._queued is not None).lower())]
            if self._queued is not None:
                values.append(KeyValue(key='queued_samples', value=str(len(self._queued[0].t))))
            if state in ('done', 'failed'):
                values.append(KeyValue(key='elapsed', value=f'{job.elapsed:.3f}'))
            if state == 'done':
                result = job.result
                if result.warnings:
                    level = DiagnosticStatus.WARN
                values += [KeyValue(key='structure', value=result.structure),
                           KeyValue(key='samples', value=str(result.samples)),
                           KeyValue(key='warnings', value=str(len(result.warnings))),
                           KeyValue(key='ok', value=str(bool(result.ok)).lower())]
                if not result.ok:
                    values[0] = KeyValue(key='reason', value='not ok: ' + '; '.join(result.reasons))
        stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(level=level, name=STATUS_NAME, message=state,
                                  hardware_id=self.get_fully_qualified_name(), values=values)
        self._status_pub.publish(DiagnosticArray(header=Header(stamp=stamp), status=[status]))

    # ------------------------------------------------------------------ service
    def _on_identify(self, request, response):
        response.success = False
        if self._record is None:
            response.message = 'no dataset received yet: nothing to identify'
        elif self._job is not None:
            response.message = (f'a fit is running (started by the {self._job.trigger}, '
                                f'{len(self._job.record.t)} samples); call again when '
                                'identification_status says done or failed')
        else:
            response.success = self._submit(self._record, 'service')
            response.message = (f'identifying the last dataset ({len(self._record.t)} samples); '
                                'the result comes on model, model_summary and '
                                'identification_status')
            if not response.success:
                response.message = 'the settings were refused; see identification_status'
        if not response.success:
            self.get_logger().warning(f'identify refused: {response.message}')
        return response

    # ------------------------------------------------------------------ parameters
    def _validate_parameters(self, params):
        model = [p.name for p in params if p.name.startswith(MODEL_PREFIX)]
        if model and not self._writing_model:
            return SetParametersResult(
                successful=False, reason=f'{", ".join(model)}: the model parameters are outputs '
                'of the identifier; they change only with a fit')
        settings = {p.name: p.value for p in params if p.name in SETTINGS}
        if settings:
            values = dict(self._settings)
            values.update(settings)
            try:
                options_from_parameters(values)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params):
        for p in params:
            if p.name in SETTINGS:
                self._settings[p.name] = p.value

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self):
        """Destroy the node without waiting more than WORKER_JOIN_TIMEOUT for a running fit."""
        self._closing = True
        call = getattr(self, '_call', None)
        if call is not None:
            call.terminate()
        worker = getattr(self, '_worker', None)
        if worker is not None and worker.is_alive():
            worker.join(timeout=WORKER_JOIN_TIMEOUT)
            if worker.is_alive():
                self.get_logger().warning('a fit is still running: left to its daemon thread')
        return super().destroy_node()


def main(args=None):
    """Run the node until SIGINT, SIGTERM or an external shutdown; return the exit status."""
    return executables.run(IdentifierNode, 'identifier', args)


if __name__ == '__main__':
    sys.exit(main())
