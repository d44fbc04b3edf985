"""Command line: ``python -m loihi_constraints report MODULE:FUNCTION|NAME [--board NAME] [--format md|json] [--out DIR]``.

``python -m loihi_constraints compare NAME [--out DIR]`` runs a registered network in floating
point and in Loihi's integer arithmetic on the same input and writes the differences.

``MODULE:FUNCTION`` names a function that builds the network: it returns a :class:`brian2.Network`,
an object with ``.network``, a list of Brian2 objects (``collect()``), or nothing (then the Brian2
objects it created, as :func:`brian2.collect` would find them in its body). Identifiers of its
equations resolve in the function's own local variables and its module, as ``run()`` called at
its end would resolve them. ``NAME`` is a network registered with
:func:`loihi_constraints.registry.register_network` (this project registers ``vision``,
``controller`` and ``paper`` in :mod:`models.loihi.networks`). Writes the report and a per-core
utilisation figure into ``--out``. Exit code 0 if the network fits, 1 if a limit is broken or a
part of the network cannot be expressed on Loihi, 2 on bad usage (one line ``error: ...`` on stderr).
"""

import importlib
import sys

from neurodrone_common.atomic import atomic_write
from neurodrone_common.cli import ArgumentParser, exit_command

from . import chip
from .checker import check_description
from .describe import describe_network, merge_descriptions
from .errors import LoihiError, LoihiUsageError
from .registry import lookup
from .report import write_report

__all__ = ["main", "DEFAULT_DISK_SPEED_DEG_S"]

#: Disk speed of the simulated camera that sets a registered vision network's input load (°/s).
DEFAULT_DISK_SPEED_DEG_S = 1200.0


def _parser():
    parser = ArgumentParser(prog="python -m loihi_constraints", error_type=LoihiUsageError,
                            description="Check whether a Brian2 network fits a Loihi board.")
    sub = parser.add_subparsers(dest="command")
    report = sub.add_parser("report", help="write a Markdown or JSON report and a per-core figure")
    report.add_argument("target", help="MODULE:FUNCTION that builds the network, or vision, controller, paper")
    report.add_argument("--board", default="kapoho_bay_2", help=f"one of {', '.join(chip.BOARDS)}")
    report.add_argument("--format", default="md", choices=("md", "json"), help="report format")
    report.add_argument("--out", default="out/loihi", help="folder for the report and the figure")
    report.add_argument("--event-rate", action="append", default=[], metavar="[INPUT=]RATE",
                        help="events per second at the input groups (all, or one named group); repeatable")
    report.add_argument("--disk-speed", type=float, default=DEFAULT_DISK_SPEED_DEG_S, metavar="DEG_PER_S",
                        help="disk speed of the simulated camera that sets the vision input load (°/s)")
    report.add_argument("--no-split", action="store_true", help="place every group whole on one core")
    report.add_argument("--no-pack", action="store_true", help="give every piece its own core")
    compare = sub.add_parser("compare", help="run a paper network in float and in Loihi's integers; write the differences")
    compare.add_argument("target", help="a registered network: vision, controller or paper")
    compare.add_argument("--disk-speed", type=float, default=DEFAULT_DISK_SPEED_DEG_S, metavar="DEG_PER_S",
                         help="disk speed of the simulated camera (vision), °/s")
    compare.add_argument("--duration", type=float, default=None, metavar="S",
                         help="simulated time, s (default 0.1 for vision, 0.6 for the controller)")
    compare.add_argument("--binary-spikes", action="store_true",
                         help="vision: the integer twin drops the input's spike payload (Loihi 1 spikes are binary)")
    compare.add_argument("--format", default="md", choices=("md", "json"), help="report format")
    compare.add_argument("--out", default="out/loihi", help="folder for the report")
    return parser


def _load_builder(spec):
    if ":" not in spec:
        raise LoihiUsageError(f"target: expected MODULE:FUNCTION or a registered network name (got {spec!r})")
    module_name, func_name = spec.split(":", 1)
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise LoihiUsageError(f"target: cannot import module {module_name!r} ({exc})") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise LoihiUsageError(f"target: {module_name} has no function {func_name!r}")
    return func


def _call_keeping_locals(func, kwargs):
    """``func(**kwargs)`` and the local variables of its body at its return (a run namespace)."""
    captured = {}
    code = getattr(func, "__code__", None)

    def profile(frame, event, arg):
        if event == "return" and frame.f_code is code:
            captured.update(frame.f_locals)

    previous = sys.getprofile()
    sys.setprofile(profile)
    try:
        value = func(**(kwargs or {}))
    finally:
        sys.setprofile(previous)
    namespace = dict(getattr(func, "__globals__", {}))
    namespace.update(captured)
    return value, namespace, captured


def _build(spec, kwargs=None):
    """The built network of ``spec`` (MODULE:FUNCTION) and the namespace its equations resolve in."""
    func = _load_builder(spec)
    return _run_builder(func, spec, kwargs)


def _run_builder(func, spec, kwargs=None):
    import brian2 as b2

    try:
        value, namespace, local = _call_keeping_locals(func, kwargs)
    except LoihiError:
        raise
    except Exception as exc:  # the builder's own failure: bad usage of this command
        raise LoihiUsageError(f"target: {spec} failed to build the network ({type(exc).__name__}: {exc})") from None
    if value is None:
        objects = [v for v in local.values() if isinstance(v, b2.BrianObject)]
        if not objects:
            raise LoihiUsageError(f"target: {spec} returned nothing and created no Brian2 objects")
        value = objects
    return value, namespace


def _parse_rates(values):
    overall, named = None, {}
    for text in values:
        name, _, rate = text.rpartition("=")
        try:
            value = float(rate)
        except ValueError:
            raise LoihiUsageError(f"--event-rate: expected [INPUT=]RATE with RATE in events/s (got {text!r})") from None
        if value < 0:
            raise LoihiUsageError(f"--event-rate: must be >= 0 events/s (got {value:g})")
        if name:
            named[name] = value
        else:
            overall = value
    return overall, named


def _describe_target(target, options):
    """Description of the target, the default input load of its groups, and its registry entry."""
    if ":" in target:
        built, namespace = _build(target)
        return describe_network(built, label=target.split(":")[-1], namespace=namespace), {}, None
    entry = lookup(target)
    descriptions = []
    for label, build in entry.parts:
        built, namespace = _run_builder(build, f"{target} ({label})")
        descriptions.append(describe_network(built, label=label, namespace=namespace))
    description = merge_descriptions(descriptions) if len(descriptions) > 1 else descriptions[0]
    description.label = target
    rates = {}
    if entry.input_load is not None:
        for g in description.input_groups:
            label = g.name.split(".")[0] if len(descriptions) > 1 else entry.parts[0][0]
            rates[g.name] = entry.input_load(label, g, options)
    return description, rates, entry


def main(argv=None):
    """Run the command line; returns the exit code (0 fits, 1 a limit broken, 2 bad usage)."""
    import brian2 as b2

    previous_target = b2.prefs.codegen.target
    b2.prefs.codegen.target = "numpy"  # report runs nothing: building needs no compiled code
    b2.BrianLogger.suppress_name("unused_brian_object")
    try:
        return _main(argv)
    finally:
        b2.prefs.codegen.target = previous_target


def _compare(args):
    import json
    from pathlib import Path

    from .report import comparison_markdown

    if args.duration is not None and not args.duration > 0:
        raise LoihiUsageError(f"--duration: must be > 0 s (got {args.duration:g})")
    entry = lookup(args.target)
    if entry.compare is None:
        raise LoihiUsageError(f"compare: the registered network {args.target!r} has no comparison")
    results = entry.compare({"disk_speed": args.disk_speed, "duration": args.duration,
                             "binary_spikes": args.binary_spikes})
    path = Path(args.out) / f"loihi_compare.{args.format}"
    text = (json.dumps(results, indent=2, ensure_ascii=False) if args.format == "json"
            else comparison_markdown(results))
    atomic_write(path, text)
    print(f"{args.target}: float against integer execution written to {path}")
    return 0


def _main(argv):
    try:
        args = _parser().parse_args(argv)
        if args.command == "compare":
            return _compare(args)
        if args.command != "report":
            raise LoihiUsageError("expected a command: report MODULE:FUNCTION [--board NAME] [--format md|json] [--out DIR]"
                                  " or compare vision|controller|paper")
        board = chip.board_named(args.board)
        overall, named = _parse_rates(args.event_rate)
        options = {"disk_speed": args.disk_speed}
        description, rates, entry = _describe_target(args.target, options)
        if overall is not None:
            rates = {g.name: overall for g in description.input_groups}
        for name, value in named.items():
            if name not in description.groups or not description.groups[name].is_input:
                raise LoihiUsageError(f"--event-rate: {name!r} is not an input group of the network "
                                      f"(inputs: {', '.join(g.name for g in description.input_groups)})")
            rates[name] = value
        result = check_description(description, board, split=not args.no_split, pack=not args.no_pack,
                                   input_rates=rates or None)
        if entry is not None and entry.extra_sections is not None:
            result.extra_sections = entry.extra_sections(result, options)
        paths = write_report(result, args.out, fmt=args.format)
    except LoihiUsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot write the report ({exc})", file=sys.stderr)
        return 2
    verdict = "fits" if result.fits else "does not fit"
    inexpressible = [f for f in result.findings if f["resource"] == "inexpressible" and f["severity"] == "error"]
    if inexpressible:
        verdict += " (Loihi cannot express " + "; ".join(f"{f['group']}: {f['value']}" for f in inexpressible) + ")"
    if any(f["resource"] == "graded_spikes" for f in result.findings):
        verdict += " (its input needs graded spikes, Loihi 2, or several injections per axon per step)"
    print(f"{description.label}: {verdict} on {board.name}: {result.cores_used} cores, {result.chips_used} chips, "
          f"latency {result.latency_steps} steps = {result.latency_us:g} µs; report {paths['report']}, "
          f"figure {paths['figure']}")
    return 0 if result.fits else 1


if __name__ == "__main__":
    exit_command(main())
