"""
The ``fracid`` command: offline identification of the four fractional models of a TITO process,
or of the c^2 models of a process of c loops.

``fracid identify DATA``
    DATA is a rosbag2 directory, a bare ``.mcap`` file or a CSV (``t,u1,u2,y1,y2[,relay]``;
    ``t,u1..uc,y1..yc[,relay]`` for c loops).  Fits g11, g12, g21, g22 (g11..gcc), prints them in
    the paper's notation, writes ``--json`` (the model JSON of ``docs/interfaces.md``) and
    ``--report DIR`` (figures and ``report.md``).
``fracid validate MODEL.json DATA``
    Drives the models with the record's measured inputs and prints e_t (eq. 35) and the
    relative error per output (the paper's Table 3), with a figure.
``fracid compare DATA --plant g1``
    The paper's comparison (Table 2) against a known truth: e_f (eq. 36) and the static-gain
    error per element for our models, the integer first-order-plus-delay baseline fitted on the
    same record, and the models the paper prints.  Records of two loops only.

Exit status: 0 when the fits converged, 1 when one did not (the models are printed, marked as
such, and not written), 2 for bad input (one line on stderr; ``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import shlex
import sys
import warnings

from fracid_ros.core.errors import FracidError
# The model JSON's rule for non-finite numbers (null), for the comparison JSON too.
from fracid_ros.core.identification import _finite_json
from fracid_ros.core.identification import Bounds
from fracid_ros.core.identification import CRITERIA
from fracid_ros.core.identification import element_names
from fracid_ros.core.identification import ELEMENTS
from fracid_ros.core.identification import identify
from fracid_ros.core.identification import IdentificationOptions
from fracid_ros.core.identification import STRUCTURES
from fracid_ros.core.identification import TRANSIENTS
from fracid_ros.core.record import format_time
from fracid_ros.core.record import MAX_FILE_BYTES
from fracid_ros.core.record import MAX_SAMPLES
from fracid_ros.core.record import MIN_SAMPLES

#: Method names of ``fracid compare``, in table order; the paper's rows follow.
OURS = 'fracid'
BASELINE = 'foptd'
#: The most global-search candidates per path: every pair of them is scored, so the search's
#: memory grows with their square (measured on G1: 512 0.14 GB, 4096 1.0 GB, 8192 3.5 GB).
MAX_CANDIDATES = 4096


class UsageError(FracidError, ValueError):
    """A command-line value that cannot be used."""


def _fixed_delay(text: str) -> tuple[str, float]:
    name, sep, value = text.partition('=')
    try:
        if not sep:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected ELEMENT=SECONDS, e.g. g21=7.0; got {text!r}') from None


def _pair(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected LOW,HIGH; got {text!r}') from None
    return lo, hi


def _span(text: str) -> tuple[float | None, float | None]:
    parts = text.split(',')
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (float(p) if p.strip() else None for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected START,END in s (either may be empty); got {text!r}') from None
    if lo is not None and hi is not None and not lo < hi:
        raise argparse.ArgumentTypeError(f'expected START < END; got {text!r}')
    return lo, hi


# ------------------------------------------------------------------------------ arguments
def _data_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group('record',
                             'where the record is (bags: the topics of docs/interfaces.md under any namespace)')
    g.add_argument('--t0', type=float, metavar='S',
                   help='relay switch time in s: needed for a CSV without a relay column and for a bag '
                        'without experiment_status; overrides the bag\'s statuses')
    g.add_argument('--namespace', metavar='NS',
                   help='the rig\'s namespace in a bag, e.g. /trms (default: the one namespace holding all '
                        'the topics; / for none)')
    g.add_argument('--state-topic', metavar='NAME',
                   help='name of the state topic (sensor_msgs/msg/JointState), relative to the namespace '
                        'or absolute (default: state)')
    g.add_argument('--command-topic', metavar='NAME',
                   help='name of the command topic (std_msgs/msg/Float64MultiArray) (default: command)')
    g.add_argument('--status-topic', metavar='NAME',
                   help='name of the status topic (diagnostic_msgs/msg/DiagnosticArray) (default: '
                        'experiment_status)')
    g.add_argument('--max-samples', type=_int_at_least(MIN_SAMPLES), default=MAX_SAMPLES, metavar='N',
                   help=f'the most samples a record may hold and the most blocks --samples may ask for: the '
                        f'fit\'s time and memory grow with them (about 150 s and 0.6 GB at the default) '
                        f'(default: {MAX_SAMPLES})')
    g.add_argument('--max-file-size', type=_mebibytes, default=MAX_FILE_BYTES, metavar='MIB',
                   help=f'the largest data file read, MiB: a CSV, an .mcap, the files of a bag directory '
                        f'together (default: {MAX_FILE_BYTES // 2**20})')


def _identification_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group('identification', 'the options of the identifier node')
    g.add_argument('--structure', choices=STRUCTURES,
                   help='fo1: single fractional pole (eq. 25); fo2: double (eq. 27); auto: the better '
                        'by BIC; foptd: integer first order plus delay (default: auto)')
    g.add_argument('--samples', '-M', type=_int_at_least(16), metavar='M',
                   help='blocks M of the operational matrices over the window, any integer from 16 to '
                        '--max-samples (default: one block per sample)')
    g.add_argument('--window', type=float, metavar='S', help='length of the fitted span in s (default: to the end)')
    g.add_argument('--start', type=float, metavar='S',
                   help='start of the relay window in s relative to t0 (default: 0)')
    g.add_argument('--transient', choices=TRANSIENTS,
                   help='auto: also fit the record from its rest (when it starts at rest) and compare with '
                        'the relay window\'s own fit; on: only that; off: the relay window only '
                        '(default: auto)')
    g.add_argument('--rest-before', type=_rest, metavar='U1,U2,Y1,Y2',
                   help='the process rested at these inputs and outputs before the record (a record that '
                        'starts at the setpoint step): fit the record from its first sample; 2c numbers '
                        'U1..Uc,Y1..Yc for a record of c loops')
    g.add_argument('--steady-window', type=_positive, metavar='S',
                   help='settled span before the window that the window fit starts from, s '
                        '(default: half the window, or what has settled)')
    g.add_argument('--criterion', choices=CRITERIA,
                   help='residual weights: ise (1), iste (k, the paper\'s eq. 34) or itse (sqrt k) '
                        '(default: ise, the maximum-likelihood choice for white measurement noise)')
    g.add_argument('--fixed-delay', type=_fixed_delay, action='append', default=[], metavar='gIJ=S',
                   help='hold a delay fixed, e.g. --fixed-delay g21=7 (repeatable)')
    g.add_argument('--lag-pair', action='append', default=[], metavar='gIJ', dest='lag_pairs',
                   help='fit this element as two fractional lags in parallel with one delay (an element '
                        'with a zero, such as a lead-lag), e.g. --lag-pair g33 (repeatable)')
    g.add_argument('--mode-pair', action='append', default=[], metavar='gIJ', dest='mode_pairs',
                   help='fit this element as two poles of the structure in parallel with one delay: under '
                        'fo2 two modes (an element of a plant with two lightly damped modes), e.g. '
                        '--mode-pair g11 (repeatable)')
    g.add_argument('--order-bounds', type=_pair, metavar='LO,HI', help='fractional order bounds (default 0.3,1.6)')
    g.add_argument('--delay-bounds', type=_pair, metavar='LO,HI', help='delay bounds in s (default 0,window/4)')
    g.add_argument('--tau-bounds', type=_pair, metavar='LO,HI', help='time-constant bounds in s')
    g.add_argument('--candidates', type=_candidates,
                   help=f'global-search candidates per path, a power of two from 2 to {MAX_CANDIDATES} '
                        '(default 512)')
    g.add_argument('--local-starts', type=_int_at_least(1), metavar='N',
                   help='best distinct candidate pairs refined by local least squares (default 8)')
    g.add_argument('--seed', type=int, help='seed of the global search (default 0)')
    g.add_argument('--restarts', type=_int_at_least(0), metavar='N',
                   help='independent searches from other starts for an output whose fit leaves more of the '
                        'relay window unexplained than the noise (default 0; each costs about one search)')
    g.add_argument('--noise-model', choices=('auto', 'off'), dest='noise_model',
                   help='auto (default): refit an output by prediction error through an autoregressive model '
                        'of its coloured residuals, where that explains the record as well; off: output error')
    g.add_argument('--progress', action=argparse.BooleanOptionalAction, default=None,
                   help='show the stages of the global search on stderr (default: when stderr is a terminal)')


def _truth_arguments(p: argparse.ArgumentParser, required: bool) -> None:
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument('--plant', type=str.upper, choices=('G1', 'G2', 'F1'), metavar='{g1,g2,f1}',
                   help='the record is of this built-in plant: its exact elements are the truth (G1, G2: '
                        'the paper\'s eqs. 37-38)')
    g.add_argument('--truth', type=Path, metavar='MODEL.json', help='the true elements, as a model JSON')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='fracid', description='Single-run relay identification of fractional-order TITO processes '
                                   '(Haar wavelet operational matrices).')
    parser.add_argument('--debug', action='store_true', help='show tracebacks of errors')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    debug = argparse.ArgumentParser(add_help=False)
    # SUPPRESS: a subcommand's default must not reset a --debug given before the subcommand.
    debug.add_argument('--debug', action='store_true', default=argparse.SUPPRESS, help='show tracebacks of errors')

    p = sub.add_parser('identify', parents=[debug], help='identify g11, g12, g21, g22 (g11..gcc) from a record',
                       description='Identify the four fractional transfer functions (c^2 of a record of c '
                                   'loops) from one relay record.')
    p.add_argument('data', type=Path,
                   help='rosbag2 directory, .mcap file, or CSV with the header t,u1,u2,y1,y2[,relay] '
                        '(t,u1..uc,y1..yc[,relay] for c loops)')
    p.add_argument('--json', type=Path, metavar='OUT', help='write the model JSON here (only when ok, see --force)')
    p.add_argument('--force', action='store_true',
                   help='write the model JSON even when the verdict is not ok (diagnostics.ok is then false)')
    p.add_argument('--report', type=Path, metavar='DIR',
                   help='write record.png, outputs.png, nyquist.png and report.md into DIR')
    _truth_arguments(p, required=False)
    _data_arguments(p)
    _identification_arguments(p)

    p = sub.add_parser('validate', parents=[debug], help='verify models on a record (Table 3)',
                       description='Drive the models with the record\'s measured inputs (from its start, as '
                                   'deviations from its initial steady state) and compare with the measured '
                                   'outputs: e_t (eq. 35) and 100 ||y - yhat|| / ||y - y(0)|| per output.')
    p.add_argument('model', type=Path, help='model JSON (fracid identify --json) of as many loops as the record')
    p.add_argument('data', type=Path, help='rosbag2 directory, .mcap file or CSV; need not hold a relay switch')
    p.add_argument('--window', type=_span, metavar='START,END',
                   help='compare over this span of the record\'s time in s (either end may be empty; '
                        'default: the whole record)')
    p.add_argument('--rest', type=float, metavar='S',
                   help='span at the record\'s start averaged for the initial steady state (default: until '
                        'an input first moves by 2 %% of its range)')
    p.add_argument('--figure', type=Path, metavar='PNG', help='write the figure here')
    p.add_argument('--report', type=Path, metavar='DIR', help='write validation.png and report.md into DIR')
    p.add_argument('--json', type=Path, metavar='OUT', help='write the errors as JSON here')
    _data_arguments(p)

    p = sub.add_parser('compare', parents=[debug], help='e_f and static-gain errors against a known truth (Table 2)',
                       description='The paper\'s comparison for a plant with known truth: e_f (eq. 36, w_c = the '
                                   'phase crossover of the true element) and the static-gain error per element, '
                                   'for our models, the integer first-order-plus-delay baseline fitted on the same '
                                   'record, and the models the paper prints (G1, G2).  Records of two loops.')
    p.add_argument('data', type=Path, help='rosbag2 directory, .mcap file or CSV of the relay experiment '
                                           '(two loops)')
    _truth_arguments(p, required=True)
    p.add_argument('--model', type=Path, metavar='MODEL.json',
                   help='our models from this file instead of fitting them again')
    p.add_argument('--paper', type=str.upper, choices=('G1', 'G2'), metavar='{g1,g2}',
                   help='with --truth: also compare the paper\'s printed models of this plant '
                        '(default: those of --plant)')
    p.add_argument('--json', type=Path, metavar='OUT', help='write the comparison as JSON here')
    p.add_argument('--report', type=Path, metavar='DIR',
                   help='write the figures (Nyquist with every model set) and report.md into DIR')
    _data_arguments(p)
    _identification_arguments(p)

    p = sub.add_parser('tune', parents=[debug], help='design both PID loops on identified models',
                       description='Design decentralised PID gains for both loops from a model JSON '
                       '(Ms of each loop with the other closed, IAE of predicted setpoint steps), '
                       'against the running gains and the BLT reference.')
    from fracid_ros import tune_cli
    tune_cli.add_arguments(p)
    p = sub.add_parser('replay', parents=[debug], help='publish a bag on its topics, with /clock',
                       description='Publish a bag\'s messages on their recorded topics at the recorded '
                       'pace (or --rate times faster), with /clock, for the live recorder and identifier.')
    from fracid_ros import replay
    replay.add_arguments(p)
    p = sub.add_parser('recover', parents=[debug], help='rebuild a readable bag from a damaged or unfinished one',
                       description='Read a bag\'s MCAP as a stream, as far as it is valid (every chunk\'s CRC '
                       'checked), and write what it holds into a new bag: the bag of a recorder that was '
                       'killed has no summary and no metadata.yaml, and readers refuse it.')
    p.add_argument('bag', type=Path, help='the bag directory or its .mcap file')
    p.add_argument('-o', '--out', type=Path, default=None,
                   help='the new bag directory (default: BAG_recovered; it must not exist)')
    p.add_argument('--max-file-size', type=_mebibytes, default=MAX_FILE_BYTES, metavar='MIB',
                   help=f'largest .mcap read, in MiB (default: {MAX_FILE_BYTES // 2**20})')

    return parser


# ------------------------------------------------------------------------------ helpers
def _rest(text: str) -> tuple:
    # Two numbers per loop: the record tells how many loops there are, and the fit checks the count.
    try:
        values = tuple(float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected U1,U2,Y1,Y2 (four numbers; 2c numbers U1..Uc,Y1..Yc for c '
                                         f'loops); got {text!r}') from None
    if not values or len(values) % 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f'expected four finite numbers U1,U2,Y1,Y2 (2c numbers U1..Uc,Y1..Yc '
                                         f'for c loops); got {text!r}')
    return values


def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected an integer >= {low}; got {text!r}') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'expected an integer >= {low}; got {text!r}')
        return value
    return parse


def _candidates(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not (2 <= value <= MAX_CANDIDATES and value & (value - 1) == 0):
        raise argparse.ArgumentTypeError(f'expected a power of two from 2 to {MAX_CANDIDATES} (the search scores '
                                         f'every pair of candidates); got {text!r}')
    return value


def _mebibytes(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a positive size in MiB; got {text!r}')
    return max(1, round(value * 2**20))


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive number of seconds; got {text!r}') from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a positive number of seconds; got {text!r}')
    return value


def options_from_args(args: argparse.Namespace, **overrides) -> IdentificationOptions:
    """The identification options the command line sets; the core's defaults for the rest."""
    bounds = {}
    if args.order_bounds:
        bounds['order'] = args.order_bounds
    if args.delay_bounds:
        bounds['delay'] = args.delay_bounds
    if args.tau_bounds:
        bounds['tau'] = args.tau_bounds
    given = {name: getattr(args, name) for name in (
        'structure', 'samples', 'window', 'start', 'criterion', 'transient', 'rest_before', 'steady_window',
        'candidates', 'local_starts', 'seed', 'restarts', 'noise_model') if getattr(args, name, None) is not None}
    given.update(overrides)
    return IdentificationOptions(bounds=Bounds(**bounds), fixed_delays=dict(args.fixed_delay),
                                 lag_pairs=tuple(getattr(args, 'lag_pairs', None) or ()),
                                 mode_pairs=tuple(getattr(args, 'mode_pairs', None) or ()), **given)


def _topics(args: argparse.Namespace) -> dict:
    names = {'state': args.state_topic, 'command': args.command_topic, 'experiment_status': args.status_topic}
    return {role: name for role, name in names.items() if name is not None}


def _load(args: argparse.Namespace, need_relay: bool = True):
    from fracid_ros.offline import load_data
    return load_data(args.data, namespace=args.namespace, topics=_topics(args), t0=args.t0,
                     need_relay=need_relay, max_samples=args.max_samples, max_bytes=args.max_file_size)


def _progress(args: argparse.Namespace):
    from fracid_ros.offline import ProgressLine
    if args.progress is False or (args.progress is None and not sys.stderr.isatty()):
        return None
    return ProgressLine(sys.stderr)


def _identify_with_progress(record, options, progress):
    try:
        return identify(record, options, progress=progress)
    finally:
        if progress is not None:
            progress.close()


def _header(data, result) -> str:
    line = (f'# {data.path}: {len(data.t)} samples at {data.sample_time:g} s, t0 = {format_time(data.t0)} s; '
            f'window {result.window_start:g} s + {result.window:g} s, M = {result.samples} blocks of '
            f'{result.block_width:g} s; {result.elapsed:.2f} s')
    if data.topics:
        line += '\n# topics: ' + ', '.join(data.topics.values())
    return line


def _fit_lines(result) -> list:
    return [f'# {name}: {fit.structure}, fit {fit.fit_percent:.2f} %, e_t {fit.e_t:.3g}, '
            f'{"converged" if fit.converged else "NOT CONVERGED: " + fit.message}'
            for name, fit in result.fits.items()]


def _pct(x) -> str:
    return '     n/a' if x is None or not math.isfinite(x) else f'{x:8.2f}'


def _truth(args):
    from fracid_ros.offline import truth_models
    truth = truth_models(plant=args.plant, truth=args.truth)
    if truth is not None and len(truth) != 4:
        raise UsageError(f'--truth compares the four elements of a TITO plant; {args.truth} is a model of '
                         f'{math.isqrt(len(truth))} loop(s)')
    return truth


def _truth_name(args) -> str:
    return f'{args.plant} (exact elements)' if args.plant else str(args.truth)


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse output paths that cannot be written before the fit runs, not after."""
    for option in ('json', 'figure'):
        path = getattr(args, option, None)
        if path is not None and not path.parent.is_dir():
            raise UsageError(f'--{option} {path}: the directory {path.parent} does not exist')
        if path is not None and path.is_dir():
            raise UsageError(f'--{option} {path} is a directory; expected a file name')
    report = getattr(args, 'report', None)
    if report is not None and report.exists() and not report.is_dir():
        raise UsageError(f'--report {report} is a file; expected a directory (created if needed)')
    samples = getattr(args, 'samples', None)
    if samples is not None and samples > args.max_samples:
        raise UsageError(f'--samples {samples} is more than --max-samples {args.max_samples}: the fit\'s time and '
                         'memory grow with the blocks M (raise --max-samples to allow more)')


def _elements_span(loops: int) -> str:
    names = element_names(loops)
    return names[0] if loops == 1 else f'{names[0]}..{names[-1]}'


def read_models(path: Path) -> dict:
    """
    The elements of a model JSON by rows: g11, g12, g21, g22, or g11..gcc of a model of c loops.

    :func:`fracid_ros.offline.read_model_json` checks the file against the schema (every element
    of the loops its keys name: lists of 1 to ``MAX_TERMS`` numbers, a number of seconds, a valid
    model).

    :raises ModelFileError: what ``read_model_json`` refuses.
    """
    from fracid_ros.offline import read_model_json
    return read_model_json(path)


def _write_json(path: Path, data) -> None:
    # A write error (a full disk) carries no file name: name it.
    try:
        path.write_text(json.dumps(data, indent=2) + '\n')
    except OSError as exc:
        raise UsageError(f'cannot write --json {path}: {(exc.strerror or str(exc)).lower()}') from None


def _command_line(argv) -> str:
    return 'fracid ' + ' '.join(shlex.quote(a) for a in argv)


# ------------------------------------------------------------------------------ identify
def _identify(args: argparse.Namespace, argv) -> int:
    from fracid_ros.offline import compare
    data = _load(args)
    truth = _truth(args)
    channels = data.record.channels
    if truth is not None and channels != 2:
        raise UsageError(f'--plant and --truth compare the four elements of a TITO plant; {data.path} is a record '
                         f'of {channels} loops (identify it without them)')
    options = options_from_args(args)
    result = _identify_with_progress(data.record, options, _progress(args))
    print(_header(data, result))
    print('\n'.join(_fit_lines(result)))
    print(result.summary())
    comparison = None
    if truth is not None:
        comparison = compare({OURS: result.models}, truth)
        print(f'# against {_truth_name(args)}: e_f (eq. 36) '
              + ', '.join(f'{g} {_pct(comparison["e_f"][OURS][g]).strip()} %' for g in ELEMENTS)
              + '; static gain ' + ', '.join(f'{g} {_pct(comparison["static_gain_error"][OURS][g]).strip()} %'
                                             for g in ELEMENTS))
    if args.report:
        from fracid_ros.report import write_identify_report
        path = write_identify_report(args.report, data, result, truth=truth, comparison=comparison,
                                     labels={OURS: f'fracid ({result.structure})'}, command=_command_line(argv),
                                     label=f'identified ({result.structure})')
        print(f'# report: {path}')
    if not result.ok:
        written = args.json is not None and args.force
        if written:
            _write_json(args.json, result.to_json())
        print('fracid: not ok, the model must not be used: ' + '; '.join(result.reasons)
              + ('; written anyway (--force), diagnostics.ok is false' if written else '; no model written'),
              file=sys.stderr)
        return 1
    if args.json:
        _write_json(args.json, result.to_json())
    return 0


# ------------------------------------------------------------------------------ validate
def _validate(args: argparse.Namespace, argv) -> int:
    from fracid_ros.core.validation import validate
    from fracid_ros.report import percent
    models = read_models(args.model)
    data = _load(args, need_relay=False)
    loops, channels = math.isqrt(len(models)), data.u.shape[1]
    if loops != channels:
        raise UsageError(f'{args.model} is a model of {loops} loop(s) ({_elements_span(loops)}) and {data.path} '
                         f'a record of {channels}; expected a model of as many loops as the record')
    rest = None
    if args.rest is not None:
        if not (math.isfinite(args.rest) and args.rest > 0):
            raise UsageError(f'--rest must be a positive span in s; got {args.rest:g}')
        rest = max(1, int(round(args.rest / data.sample_time)))
    v = validate(models, data.t, data.u, data.y, span=args.window, rest=rest)
    print(f'# {data.describe()}')
    print(f'# compared over {v.span[0]:g} s .. {v.span[1]:g} s ({v.samples} samples), driven from the start '
          f'(steady state of the first {v.rest_samples} samples)')
    print('output  e_t (eq. 35)  error % (100 ||y - yhat|| / ||y - y(0)||)')
    for i in range(v.channels):
        print(f'y{i + 1}      {v.e_t[i]:<12.4g}  {percent(v.relative_error[i])}')
    if args.json:
        out = {'model': str(args.model), 'data': str(args.data), **v.to_json()}
        _write_json(args.json, out)
    if args.figure:
        from fracid_ros.report import plot_validation
        plot_validation(v, args.figure, title=f'Verification of {args.model.name} on {data.path.name}',
                        t0=data.t0, names=data.names, units=data.units)
        print(f'# figure: {args.figure}')
    if args.report:
        from fracid_ros.report import write_validate_report
        print(f'# report: {write_validate_report(args.report, data, v, args.model, command=_command_line(argv))}')
    return 0


# ------------------------------------------------------------------------------ compare
def _compare(args: argparse.Namespace, argv) -> int:
    from fracid_ros import paper
    from fracid_ros.offline import compare
    from fracid_ros.offline import model_json
    from fracid_ros.offline import read_model_json
    truth = _truth(args)
    data = _load(args)
    if data.record.channels != 2:
        raise UsageError(f'fracid compare compares the four elements of a TITO plant with its truth; {data.path} '
                         f'is a record of {data.record.channels} loops (fracid identify and fracid validate take '
                         'records of any number of loops)')
    progress = _progress(args)
    candidates, labels, converged, printed = {}, {}, {}, {}
    result = None
    if args.model is not None:
        candidates[OURS] = read_model_json(args.model)
        if len(candidates[OURS]) != 4:
            raise UsageError(f'fracid compare compares the four elements of a TITO plant; {args.model} is a model of '
                             f'{math.isqrt(len(candidates[OURS]))} loop(s)')
        labels[OURS] = f'fracid ({args.model.name})'
        converged[OURS] = True
    else:
        result = _identify_with_progress(data.record, options_from_args(args), progress)
        candidates[OURS] = result.models
        labels[OURS] = f'fracid ({result.structure})'
        converged[OURS] = result.converged
    baseline = _identify_with_progress(data.record, options_from_args(args, structure='foptd'), progress)
    candidates[BASELINE] = baseline.models
    labels[BASELINE] = 'foptd baseline (same record)'
    converged[BASELINE] = baseline.converged
    paper_plant = args.paper or args.plant
    for row in paper.printed_results(paper_plant) if paper_plant in ('G1', 'G2') else []:
        name = f'paper.{row.method}'
        candidates[name] = row.models
        labels[name] = row.label
        printed[name] = row.e_f
    table = compare(candidates, truth)
    print(f'# {data.describe()}')
    if result is not None:
        print('\n'.join(_fit_lines(result)))
    print(f'# truth: {_truth_name(args)}; w_c (rad/s, phase crossover of the true element): '
          + ', '.join(f'{g} {table["w_c"][g]:.4g}' if table['w_c'][g] else f'{g} none' for g in ELEMENTS))
    rows = {key: [(labels[n], table[key][n]) for n in candidates] for key in ('e_f', 'static_gain_error')}
    rows['e_f'] += [(f'{labels[n]}: printed e_f', values) for n, values in printed.items()]
    width = max(len(label) for key in rows for label, _ in rows[key]) + 2
    for title, key in (('e_f (%, eq. 36)', 'e_f'), ('static-gain error (%)', 'static_gain_error')):
        print(f'{title:<{width}}' + ''.join(f'{g:>8}' for g in ELEMENTS))
        for label, values in rows[key]:
            print(f'{label:<{width}}' + ''.join(_pct(values[g]) for g in ELEMENTS))
    if args.json:
        out = {'data': str(args.data), 'truth': args.plant or str(args.truth), 'w_c': table['w_c'],
               'methods': {}}
        for name in candidates:
            entry = {'label': labels[name], 'models': model_json(candidates[name]),
                     'e_f': table['e_f'][name], 'static_gain_error': table['static_gain_error'][name]}
            if name in converged:
                entry['converged'] = converged[name]
            if name in printed:
                entry['printed_e_f'] = printed[name]
            out['methods'][name] = entry
        _write_json(args.json, _finite_json(out))
    if args.report:
        from fracid_ros.report import write_compare_report
        path = write_compare_report(args.report, data, table, candidates, labels, truth, ours=OURS, result=result,
                                    printed={n: v for n, v in printed.items()}, command=_command_line(argv))
        print(f'# report: {path}')
    if not all(converged.values()):
        print('fracid: a fit did not converge: ' + ', '.join(labels[n] for n, ok in converged.items() if not ok),
              file=sys.stderr)
        return 1
    return 0


# ------------------------------------------------------------------------------ main
def _tune(args: argparse.Namespace, argv=None) -> int:
    from fracid_ros import tune_cli
    return tune_cli.run(args)


def _replay(args: argparse.Namespace, argv=None) -> int:
    from fracid_ros import replay      # rclpy only for this command
    return replay.run(args)


def _recover(args: argparse.Namespace, argv=None) -> int:
    from fracid_ros import bag_io
    recovery = bag_io.recover_bag(args.bag, args.out, max_bytes=args.max_file_size)
    print(f'# {args.bag}: {recovery.describe()}')
    return 0


#: Sub-command -> handler(args, argv) returning the exit status.
COMMANDS = {'identify': _identify, 'validate': _validate, 'compare': _compare, 'tune': _tune,
            'replay': _replay, 'recover': _recover}


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    # A warning (e.g. bad messages skipped in a bag) is one line, like the errors.
    print(f'fracid: warning: {message}', file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = COMMANDS.get(args.command)
    if handler is None:
        parser.error(f'unknown command {args.command}')
    with warnings.catch_warnings():
        if not args.debug:
            warnings.showwarning = _one_line_warning
            # numpy's overflow and invalid-value warnings come from intermediate steps whose
            # non-finite results the code checks; to a user they are noise before the result
            # or the error (--debug shows them).
            warnings.simplefilter('ignore', RuntimeWarning)
        try:
            _check_outputs(args)
            return handler(args, argv)
        except (FracidError, ValueError, OSError) as exc:
            if args.debug:
                raise
            print(f'fracid: error: {_one_line(exc)}', file=sys.stderr)
            return 2
        except MemoryError as exc:
            if args.debug:
                raise
            print(f'fracid: error: out of memory{": " + _one_line(exc) if str(exc) else ""}; lower --samples, '
                  '--candidates or --max-samples', file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print('fracid: interrupted', file=sys.stderr)
            return 130


def _one_line(exc: BaseException) -> str:
    text = ' '.join(str(exc).split())
    return text or type(exc).__name__


if __name__ == '__main__':
    sys.exit(main())
