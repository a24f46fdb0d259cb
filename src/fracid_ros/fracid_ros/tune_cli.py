"""
``fracid tune MODEL.json``: retune the n PID loops offline from an identified fractional model of n outputs.

Reads the model JSON (``fracid identify --json``: elements g11 .. gnn, n = 1 .. 9; TITO n = 2),
the loops as they run now from a relay_pid preset (``--preset g1|g2|trms|or3``) or a relay_pid
parameter file (``--params FILE.yaml``, ``loops: n`` and groups loop1 .. loopn), designs the n
PIDs jointly on the model (:func:`fracid_ros.core.tuning.design`), and prints the old, the BLT
reference and the new gains with their predicted Ms, IAE and overshoot.  ``--json OUT`` writes
the result, ``--figure PNG`` the predicted step responses before and after, and each loop's
|S(jw)| (the other loops closed) with the Ms limit.  ``--robust`` holds each loop's worst-case Ms
over the model's 95 % uncertainty bands (the model JSON's ``uncertainty``) under the limit instead
of the nominal Ms, and prints the worst-case Ms and the predicted IAE's range over plants drawn
inside the bands (``DesignOptions.robust``).

Exit status: 0 when the new gains meet every constraint, 1 when they do not (printed with the
reasons; the JSON is still written, marked ``"ok": false``), 2 for bad input.

The module exposes :func:`add_arguments` and :func:`run` for the ``fracid`` command.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

import numpy as np

from fracid_ros.core.errors import FracidError
from fracid_ros.core.models import FractionalModel
from fracid_ros.core import tuning

#: Parameter names of one relay_pid loop (``loop1.kp`` ...) the tuner reads.
_GAIN_KEYS = ('kp', 'ki', 'kd', 'b', 'c', 'n')


class TuneUsageError(FracidError, ValueError):
    """A command-line value or input file that cannot be used."""


def _values(text: str) -> tuple:
    """One number per loop, comma-separated (the count is checked against the loops later)."""
    try:
        values = tuple(float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected one number per loop, A1,A2[,...]; got {text!r}') from None
    if not 1 <= len(values) <= tuning.MAX_LOOPS:
        raise argparse.ArgumentTypeError(f'expected 1 to {tuning.MAX_LOOPS} numbers; got {text!r}')
    return values


def _ms(text: str):
    try:
        values = [float(v) for v in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected MS or MS1,MS2[,...]; got {text!r}') from None
    if not 1 <= len(values) <= tuning.MAX_LOOPS:
        raise argparse.ArgumentTypeError(f'expected MS or MS1,MS2[,...]; got {text!r}')
    return values[0] if len(values) == 1 else tuple(values)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``tune`` options to ``parser`` (a subcommand parser of ``fracid``)."""
    parser.add_argument('model', type=Path, help='model JSON (fracid identify --json)')
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument('--preset', type=str.upper, choices=('G1', 'G2', 'TRMS', 'OR3'),
                     help='the loops as relay_pid runs them with this preset')
    src.add_argument('--params', type=Path, metavar='YAML', help='a relay_pid parameter file')
    parser.add_argument('--ms-max', type=_ms, default=1.6, metavar='MS[,MS2,...]',
                        help='maximum sensitivity per loop, each with the others closed (default 1.6)')
    parser.add_argument('--overshoot-max', type=float, default=20.0, metavar='PCT',
                        help='overshoot allowed on each loop\'s step in %% (default 20)')
    parser.add_argument('--saturation-max', type=float, metavar='S',
                        help='longest time an input may sit at its limit (default 5 %% of a step segment)')
    parser.add_argument('--structure', choices=('pid', 'pi'), default='pid', help='controllers to design')
    parser.add_argument('--setpoint-weights', action='store_true',
                        help='design the setpoint weights b and c too, in [0, 1] (default: keep the running ones)')
    parser.add_argument('--steps', type=_values, metavar='A1,A2[,...]',
                        help='setpoint steps of loop 1, loop 2, ... (default: the preset\'s setpoint steps)')
    parser.add_argument('--segment', type=float, metavar='S',
                        help='time between the steps and after the last (default: from the model)')
    parser.add_argument('--u-operating', type=_values, metavar='U1,U2[,...]',
                        help='inputs at the operating point, by loop, for the limits (default: the model '
                             'JSON\'s diagnostics.steady_state, else 0)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the search (default 0)')
    parser.add_argument('--maxiter', type=int, default=60, help='generations of the search (default 60)')
    parser.add_argument('--robust', action='store_true',
                        help="hold the worst-case Ms over the model's uncertainty bands (the model JSON's "
                             '"uncertainty") under the limit, not the nominal Ms; report the IAE\'s range over '
                             'the bands')
    parser.add_argument('--band-draws', type=int, default=tuning.DesignOptions.band_draws, metavar='N',
                        help='plants drawn inside the bands for the IAE range with --robust (default %(default)s)')
    parser.add_argument('--json', type=Path, metavar='OUT', help='write the result here')
    parser.add_argument('--figure', type=Path, metavar='PNG',
                        help="plot the predicted step responses and each loop's |S(jw)| with the Ms limit")
    return parser


# --------------------------------------------------------------------------------------------
# Inputs


def read_model(path: Path) -> tuple[dict, dict]:
    """The n^2 elements of a model JSON (n from its element names g11 .. gnn), and the JSON itself."""
    if not path.exists():
        raise TuneUsageError(f'{path}: no such file')
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TuneUsageError(f'{path}: not JSON ({exc})') from None
    if not isinstance(data, dict):
        raise TuneUsageError(f'{path}: expected a JSON object with g11, g12, g21, g22')
    models = {}
    n = tuning.model_size(data)
    names = tuning.element_names(n)
    for name in names:
        if name not in data:
            listed = 'g11, g12, g21, g22' if n == 2 else f'the {n * n} elements g11 .. g{n}{n} of {n} outputs'
            raise TuneUsageError(f'{path}: no element {name!r} (a model JSON has {listed})')
        try:
            models[name] = FractionalModel.from_dict(data[name])
        except (FracidError, ValueError, TypeError) as exc:
            raise TuneUsageError(f'{path}: {name}: {exc}') from None
    return models, data


def _flatten(d: dict, prefix: str = '') -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[prefix + str(k)] = v
    return out


def preset_from_params(path: Path) -> dict:
    """A relay_pid parameter file as the preset keys the tuner needs (plain data)."""
    import yaml
    if not path.exists():
        raise TuneUsageError(f'{path}: no such file')
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise TuneUsageError(f'{path}: not YAML ({exc})') from None
    params = None
    if isinstance(doc, dict):
        for value in doc.values():
            if isinstance(value, dict) and isinstance(value.get('ros__parameters'), dict):
                params = value['ros__parameters']
                break
    if params is None:
        raise TuneUsageError(f'{path}: no "<node>: ros__parameters:" section')
    flat = _flatten(params)
    n = flat.get('loops', 2)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= tuning.MAX_LOOPS:
        raise TuneUsageError(f'{path}: loops must be an integer from 1 to {tuning.MAX_LOOPS}; got {n!r}')
    pairing = flat.get('pairing', [i for i in range(n) for _ in range(2)])
    if not isinstance(pairing, list) or len(pairing) != 2 * n:
        shape = ', '.join(f'out{i + 1}, in{i + 1}' for i in range(n))
        raise TuneUsageError(f'{path}: pairing must be [{shape}] ({2 * n} numbers for loops: {n}); got {pairing!r}')
    gains, limits, steps = [], [], []
    for loop in (f'loop{i + 1}' for i in range(n)):
        g = {k: float(flat.get(f'{loop}.{k}', default)) for k, default in zip(
            _GAIN_KEYS, (1.0, 0.0, 0.0, 1.0, 0.0, 10.0))}
        gains.append(g)
        limits.append((float(flat.get(f'{loop}.u_min', -math.inf)), float(flat.get(f'{loop}.u_max', math.inf))))
        steps.append(float(flat.get(f'{loop}.setpoint', 1.0)) - float(flat.get(f'{loop}.setpoint_before_step', 0.0)))
    return {'sample_time': float(flat.get('sample_time', 0.25)),
            'pairing': tuple((int(pairing[2 * i]), int(pairing[2 * i + 1])) for i in range(n)),
            'gains': tuple(gains), 'u_limits': tuple(limits),
            'anti_windup': str(flat.get('anti_windup', 'back_calculation')), 'loop_steps': tuple(steps)}


def _preset(args) -> tuple[dict, str]:
    if args.params is not None:
        return preset_from_params(args.params), str(args.params)
    from relay_pid.presets import get_preset
    preset = get_preset(args.preset)
    sp = preset['setpoint']
    if sp.get('kind') == 'step':
        by_output = [a - b for a, b in zip(sp['after'], sp['before'])]
        preset['loop_steps'] = tuple(by_output[m] for m, _ in preset['pairing'])
    return preset, f'preset {args.preset}'


def _u_operating(args, data: dict, pairing) -> tuple:
    n = len(pairing)
    if args.u_operating is not None:
        if len(args.u_operating) != n:
            raise TuneUsageError(f'--u-operating needs {n} values (one per loop); got {len(args.u_operating)}')
        return args.u_operating
    steady = (data.get('diagnostics') or {}).get('steady_state') or {}
    u = steady.get('u')
    if isinstance(u, list) and len(u) == n and all(isinstance(v, (int, float)) for v in u):
        return tuple(float(u[a]) for _, a in pairing)
    return (0.0,) * n


# --------------------------------------------------------------------------------------------
# Output


def read_bands(path: Path, data: dict) -> tuning.UncertaintyBands:
    """The model JSON's ``uncertainty`` (each element's 95 % band) as :class:`tuning.UncertaintyBands`."""
    uncertainty = data.get('uncertainty')
    if not uncertainty:
        raise TuneUsageError(f'{path}: --robust needs the model\'s uncertainty bands, the model JSON\'s "uncertainty" '
                             f'(each element\'s frequencies and radius, as fracid identify --json writes it); this '
                             f'model has none')
    try:
        return tuning.UncertaintyBands.from_uncertainty(uncertainty)
    except ValueError as exc:
        raise TuneUsageError(f'{path}: {exc}') from None


def _gain_rows(label: str, ev: tuning.Evaluation | None) -> list[str]:
    if ev is None:
        return []
    rows = []
    for i, p in enumerate(ev.pids):
        rows.append(f'{label if i == 0 else "":8s} loop {i + 1}  {p.kp:11.5g} {p.ki:11.5g} {p.kd:11.5g} '
                    f'{ev.robustness.ms[i]:6.3f} {ev.performance.iae[i]:10.4g} {ev.performance.overshoot[i]:7.1f}'
                    + (f' {ev.worst_case.ms[i]:7.3f}' if ev.worst_case is not None else ''))
    if not ev.robustness.stable:
        rows[-1] += '   closed loop unstable'
    return rows


def report(result: tuning.TuningResult, source: str, loops: tuning.LoopSettings) -> str:
    """The printed summary."""
    steps = result.steps
    o = result.options
    lines = [f'# loops: {source}, h = {loops.sample_time:g} s, pairing {list(loops.pairing)}; steps '
             f'{list(steps.amplitudes)} every {steps.segment:.4g} s; Ms <= {list(o.loop_ms_limits(loops.n))}, '
             f'overshoot <= {o.overshoot_max:g} %',
             f'{"":8s} {"":6s}  {"kp":>11s} {"ki":>11s} {"kd":>11s} {"Ms":>6s} {"IAE":>10s} {"OS %":>7s}'
             + (f' {"Ms wc":>7s}' if result.new.worst_case is not None else '')]
    lines += _gain_rows('old', result.old)
    lines += _gain_rows('BLT', result.reference)
    lines += _gain_rows('new', result.new)
    old, new = result.old.performance.iae_total, result.new.performance.iae_total
    change = f' ({100 * (new / old - 1):+.0f} %)' if math.isfinite(old) and old > 0 else ''
    lines.append(f'# predicted IAE total: old {old:.4g}, new {new:.4g}{change}'
                 + (f', BLT {result.reference.performance.iae_total:.4g}' if result.reference else '')
                 + f'; {result.evaluations} evaluations, {result.elapsed:.1f} s')
    spread = result.new.iae_interval
    if spread is not None:
        lines.append(f'# predicted IAE of the new gains over {spread.draws} plants in the uncertainty band: '
                     f'{spread.total_low:.4g} .. {spread.total_high:.4g} (nominal {new:.4g}; by loop '
                     + ', '.join(f'{a:.4g} .. {b:.4g}' for a, b in zip(spread.low, spread.high)) + ')'
                     + (f'; {spread.reason}' if spread.reason else ''))
    if result.new.worst_case is not None:
        lines.append('# Ms wc: the worst case over the uncertainty band (every element anywhere in its 95 % disc); '
                     + ('held under the limit (--robust)' if o.robust else 'not constrained (nominal design)')
                     + (f'; {result.new.worst_case.reason}' if result.new.worst_case.reason else ''))
    lines += [f'# not met: {r}' for r in result.reasons]
    lines += [f'# note: {n}' for n in result.notes]
    return '\n'.join(lines)


def plot(result: tuning.TuningResult, loops: tuning.LoopSettings, path: Path, title: str = '',
         models: dict | None = None, ms_max: float | None = None,
         bands: tuning.UncertaintyBands | None = None) -> None:
    """
    The predicted step responses (outputs and inputs of the n loops, a column each) of the old,
    BLT and new gains; with ``models``, each loop's |S(jw)| (the others closed) below them,
    ``ms_max`` marked; with ``bands`` too, the new gains' worst-case |S(jw)| over the bands.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    rows = 3 if models is not None else 2
    n = loops.n
    fig, axes = plt.subplots(rows, n, figsize=(5.5 * n, 3.3 * rows), constrained_layout=True, squeeze=False)
    for i in range(n):
        axes[0, i].sharex(axes[1, i])
    cases = [('old', result.old, 'tab:gray', '--'), ('BLT', result.reference, 'tab:orange', '-.'),
             ('new', result.new, 'tab:blue', '-')]
    first = result.new.response
    t = first.t
    for i in range(n):
        out, inp = loops.pairing[i]
        ax = axes[0, i]
        ax.step(t, first.r[i], where='post', color='k', lw=0.8, label='setpoint')
        for label, ev, color, style in cases:
            if ev is None:
                continue
            y = ev.response.y[i]
            shown = np.where(np.abs(y) < 1e3 * max(abs(a) for a in result.steps.amplitudes), y, np.nan)
            ax.plot(t, shown, style, color=color, lw=1.2,
                    label=f'{label}: IAE {ev.performance.iae[i]:.3g}, Ms {ev.robustness.ms[i]:.2f}, '
                          f'OS {ev.performance.overshoot[i]:.0f} %')
        ax.set_title(f'loop {i + 1}: y{out + 1} (deviation)')
        ax.legend(fontsize=8, loc='best')
        ax.grid(alpha=0.3)
        ax = axes[1, i]
        for label, ev, color, style in cases:
            if ev is None:
                continue
            ax.step(t, ev.response.u[i], style, where='post', color=color, lw=1.0, label=label)
        lo, hi = loops.deviation_limits[i]
        for v in (lo, hi):
            if math.isfinite(v):
                ax.axhline(v, color='r', lw=0.8, ls=':')
        ax.set_title(f'loop {i + 1}: u{inp + 1} (deviation)')
        ax.set_xlabel('t (s)')
        ax.grid(alpha=0.3)
    if models is not None:
        for label, ev, color, style in cases:
            if ev is None:
                continue
            w, *sens = tuning.sensitivity_curves(models, loops, ev.pids)
            for i in range(n):
                axes[2, i].loglog(w, sens[i], style, color=color, lw=1.2,
                                  label=f'{label}: Ms {ev.robustness.ms[i]:.2f}')
        if bands is not None and result.new.worst_case is not None:
            from fracid_ros.core.robustness import EVALUATION_PASSES
            data = tuning.FrequencyData.build(models, loops.pairing, loops.sample_time)
            c = np.stack([tuning.pid_frequency_response(p, data.w, loops.sample_time)[None] for p in result.new.pids])
            worst = tuning.worst_case_sensitivities(data.g, c, bands.loop_radius(models, loops.pairing, data),
                                                    EVALUATION_PASSES)
            for i in range(n):
                axes[2, i].loglog(data.w, worst[i, 0], ':', color='tab:blue', lw=1.2,
                                  label=f'new, worst case over the band: Ms {result.new.worst_case.ms[i]:.2f}')
        limits = None if ms_max is None else np.broadcast_to(np.asarray(ms_max, dtype=float), (n,))
        for i in range(n):
            ax = axes[2, i]
            if limits is not None:
                ax.axhline(limits[i], color='r', lw=0.8, ls=':', label=f'Ms limit {limits[i]:g}')
            ax.set_title(f'loop {i + 1}: |S(jw)|, the other loop{"s" if n > 2 else ""} closed')
            ax.set_xlabel('w (rad/s)')
            ax.legend(fontsize=8, loc='best')
            ax.grid(alpha=0.3, which='both')
    fig.suptitle(title or 'predicted setpoint steps on the identified model', fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------------


def tune(args) -> int:
    """The command without its error handling (exceptions propagate)."""
    models, data = read_model(args.model)
    preset, source = _preset(args)
    n = len(preset['gains'])
    size = tuning.model_size(models)
    if size != n:
        raise TuneUsageError(f'{args.model}: the model has {size} outputs, the loops ({source}) are {n}: '
                             f'the design needs one loop per output')
    pairing = preset.get('pairing') or tuple((i, i) for i in range(n))
    loops = tuning.LoopSettings.from_preset(preset, u_operating=_u_operating(args, data, pairing))
    if args.steps is not None and len(args.steps) != n:
        raise TuneUsageError(f'--steps needs {n} values (one per loop); got {len(args.steps)}')
    if np.ndim(args.ms_max) == 1 and len(args.ms_max) != n:
        raise TuneUsageError(f'--ms-max needs one value or {n} (one per loop); got {len(args.ms_max)}')
    amplitudes = args.steps or tuple(a if a else 1.0 for a in preset.get('loop_steps', (1.0,) * n))
    steps = tuning.StepSequence(amplitudes, args.segment) if args.segment else None
    options = tuning.DesignOptions(ms_max=args.ms_max, overshoot_max=args.overshoot_max,
                                   setpoint_weights=args.setpoint_weights,
                                   saturation_max=args.saturation_max, structure=args.structure, steps=steps,
                                   amplitudes=amplitudes, seed=args.seed, maxiter=args.maxiter,
                                   robust=args.robust, band_draws=args.band_draws)
    bands = read_bands(args.model, data) if args.robust else None
    result = tuning.design(models, loops, options, bands=bands)
    print(f'# {args.model}')
    for name in tuning.element_names(size):
        print(models[name].format(name))
    print(report(result, source, loops))
    if args.json:
        out = result.to_dict()
        out['model'] = str(args.model)
        out['loops'] = source
        args.json.write_text(json.dumps(out, indent=2) + '\n')
    if args.figure:
        plot(result, loops, args.figure, f'{args.model.name}: predicted steps ({source})', models=models,
             ms_max=args.ms_max, bands=bands)
    return 0 if result.ok else 1


def run(args: argparse.Namespace) -> int:
    """Run ``fracid tune`` with parsed arguments; errors become one line on stderr and status 2."""
    try:
        return tune(args)
    except (FracidError, ValueError, OSError) as exc:
        if getattr(args, 'debug', False):
            raise
        print(f'fracid: error: {exc}', file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m fracid_ros.tune_cli``) until ``fracid tune`` is wired."""
    parser = argparse.ArgumentParser(prog='fracid tune', description=__doc__.strip().split('\n')[0])
    parser.add_argument('--debug', action='store_true', help='show tracebacks of errors')
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
