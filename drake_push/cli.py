"""The ``drake-push`` command.

    drake-push plan SCENARIO [--json OUT.json] [--plot OUT.png]
                    [--cell-size M --theta-slices N] [--rotation-weight W]
                    [--set KEY=VALUE ...]
    drake-push run SCENARIO [--controller handcoded|geometric|learned|context] [--seed N]
                   [--rules RULES.npz | --cache-dir DIR | --no-cache]
                   [--json OUT.json] [--html OUT.html] [--meshcat]
                   [--max-pushes K] [--max-sim-time S] [--set KEY=VALUE ...]
    drake-push rules RULES.npz
    drake-push rules --cache [--cache-dir DIR] [--clear-cache]
    drake-push tune [SCENARIO ...] [--k 2,3,4,6] [--l 3,5,7] [--d 0.01,0.02,0.03]
                    [--seeds N] [--budget S] [--confirm N] [--out DIR] [--rollout | --sim]
    drake-push bench SUITE... [--controllers handcoded,geometric,learned,context]
                     [--seeds N] [--workers K | --scheduler ADDRESS] [--out DIR]
    drake-push report RESULTS.jsonl [RESULTS.jsonl ...] [--out DIR] [--playbacks]
    drake-push suite [--out DIR] [--check]
    drake-push scenarios [--all]
    drake-push --version

With ``--controller context`` the context rules carry over between runs of
the same part and physics through the user's rule cache
(:mod:`drake_push.control.rule_cache`: ``$DRAKE_PUSH_CACHE_DIR``, else
``$XDG_CACHE_HOME/drake_push``, else ``~/.cache/drake_push``, or
``--cache-dir``): the cached rules are loaded before the run and the rules
it learnt stored after. ``--no-cache`` neither reads nor writes it.
``--rules`` means that file and nothing else: it loads the context rules
learnt by earlier runs from the file, if it exists, and writes it back with
the rules this run learnt, and the cache is not used; two runs sharing one
file keep each other's rules (the save merges under a lock on the sibling
``FILE.lock``: :meth:`drake_push.control.context.RuleLibrary.save`). A rule
file that is damaged or not valid (truncated, wrong shapes, NaN, ...) is
refused in one line naming it, exit 2. ``rules`` lists a library, or
(``--cache``) the cache; ``--clear-cache`` empties the cache.

SCENARIO is a scenario file, or the name of a built-in one (``drake-push
scenarios`` lists them; :mod:`drake_push.catalogue`), found from any install
and any folder: ``peg_in_hole``, ``changing/door_opens``. A name that is
neither gets one line with the closest names ("did you mean").
``--set KEY=VALUE`` (repeatable) changes one of its settings, a dotted key
with a YAML value (``--set noise.position=0.005 --set
physics.plant.time_step=0.002``), checked as the file is
(:func:`drake_push.scenario.load_scenario`'s overrides); ``--max-pushes``,
``--max-sim-time`` and ``--rotation-weight`` are short for
``--set run.max_pushes=``, ``run.max_sim_time=`` and
``planner.rotation_weight=``.

Exit status: ``plan``: 0 when a path is found, 1 when there is none;
``run``: 0 when the part reached the goal, 1 when it did not (no path,
budget spent, stuck); both: 2 for bad input (a scenario file that breaks
the format, a bad option, an output that cannot be written), 3 when the work
was done but an output could not be written after all (the others were
written; one line names the failed one); ``run``: 4 when Drake fails
before the episode (Meshcat cannot start, the world cannot be built);
every command: 130 when interrupted (Ctrl-C: one line, no traceback), 143
when terminated (SIGTERM: the same, its worker processes ended and waited
for, its scratch folders removed, and a context run's learnt rules stored).
``bench``, ``report``, ``tune`` and ``suite`` follow the same rules for
their ``--out`` folders and counts (the README's "Exit status, bounds and
interrupts").

Outputs (``--json``, ``--html``, ``--plot``, ``--rules``) are checked before
any work: each must be a file (not a folder) in a writable folder, with a
name the file system takes, neither the scenario file nor another output.
They are written at the end, whole or not at all
(:func:`drake_push.files.write_atomically`), so an interrupted or failed
command leaves no half-written file.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from drake_push.interrupts import Terminated, on_sigterm
from drake_push.files import (
    OutputPathError,
    check_output_folder,
    check_output_path,
    same_file,
    write_atomically,
)
from drake_push.planning.planner import GridTooLargeError
from drake_push.registry import CONTEXT_CONTROLLER, CONTROLLER_NAMES
from drake_push.scenario import (
    RANGES,
    WORKERS_PER_CORE,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_override,
    shown_value,
)

EXIT_OK, EXIT_NO_PATH, EXIT_BAD_INPUT = 0, 1, 2
#: The work was done, but an output could not be written (the others were).
EXIT_OUTPUT_FAILED = 3
#: Drake failed before the work began: Meshcat could not start, or the world
#: could not be built (a failure while simulating is the episode's
#: ``simulation_failed``, exit 1).
EXIT_DRAKE_FAILED = 4
#: Interrupted by SIGINT (Ctrl-C): 128 + the signal's number, as shells report it.
EXIT_INTERRUPTED = 130
#: Ended by SIGTERM (``kill``), the same way: 128 + 15.
EXIT_TERMINATED = 143
#: ``RuleLibrary.save`` locks ``PATH`` + this sibling while it merges and writes.
RULES_LOCK_SUFFIX = ".lock"


class UsageError(Exception):
    """Bad command-line input; reported in one line with exit status 2."""


def scenario_directories() -> list[Path]:
    """Where bare scenario names are looked up: ./scenarios (the user's own
    tasks), then the package's built-in scenarios (:mod:`drake_push.catalogue`),
    found from any install."""
    from drake_push.catalogue import BUILTIN_DIR

    return [Path.cwd() / "scenarios", BUILTIN_DIR]


def _exists(path: Path, argument: str) -> bool:
    """``path.exists()``, with a name the system refuses (too long, say)
    told in one line rather than as an ``OSError``."""
    try:
        return path.exists()
    except (OSError, ValueError) as error:  # ValueError: a NUL byte in the name
        reason = getattr(error, "strerror", None) or str(error)
        shown = (
            argument if len(argument) <= 80 else f"{argument[:40]}...({len(argument)} characters)"
        )
        raise UsageError(f"{shown}: cannot look up the scenario file: {reason}") from None


def resolve_scenario(argument: str) -> Path:
    """The scenario file that a command's SCENARIO names: a file that
    exists; else ``./scenarios/NAME.yaml``; else the built-in scenario of
    that name (``peg_in_hole``, ``changing/door_opens``; a leading
    ``scenarios/`` and a ``.yaml`` are allowed, so the README's paths work
    from any folder). A path with ``.yaml`` that is none of these is left to
    the loader, which names it; any other name is one line with the closest
    built-in names.

    Raises:
        UsageError: ``argument`` names no file and no built-in scenario.
    """
    from drake_push import catalogue

    path = Path(argument)
    if _exists(path, argument):
        return path
    for directory in scenario_directories():
        candidate = directory / f"{catalogue.name_of(argument)}.yaml"
        if _exists(candidate, argument) and candidate.is_file():
            return candidate
    if path.suffix in (".yaml", ".yml"):
        return path  # the loader says it cannot be read
    local = catalogue.builtin_names(Path.cwd() / "scenarios", suite=False)
    near = catalogue.close_names(argument, list(dict.fromkeys(local + catalogue.builtin_names())))
    raise UsageError(
        f"{argument}: no such scenario file or built-in scenario"
        + (f"; did you mean {' or '.join(near)}?" if near else "")
        + " (drake-push scenarios lists the built-in ones)"
    )


def resolve_suite(argument: str) -> Path:
    """A ``bench`` argument: a folder, a built-in folder's name (``suite``,
    ``changing``), or one scenario (:func:`resolve_scenario`)."""
    from drake_push.catalogue import find_builtin_folder

    if Path(argument).is_dir():
        return Path(argument)
    folder = find_builtin_folder(argument)
    return folder if folder is not None else resolve_scenario(argument)


def check_writable(path: Path | None, option: str) -> None:
    if path is not None and not path.resolve().parent.is_dir():
        raise UsageError(f"{option} {path}: the folder {path.resolve().parent} does not exist")


def check_count(value: int, option: str, key: str, high: int | None = None) -> None:
    """Refuses a count outside its range in :data:`drake_push.scenario.RANGES`
    (``key``), or above ``high`` when that is lower, in one line."""
    allowed = RANGES[key]
    top = int(allowed.high if high is None else min(allowed.high, high))
    if not allowed.low <= value <= top:
        raise UsageError(f"{option} must be from {allowed.low:g} to {top} ({allowed.why}), "
                         f"got {shown_value(value)}")  # fmt: skip


def _short_path(path: str | os.PathLike) -> str:
    """A path for a message: a name of hundreds of characters is cut."""
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]} ({len(text)} characters)"


def check_folder(path: str | Path, option: str, files=(), folders=()) -> Path:
    """Checks, before any work, that the output folder ``path`` (``option``'s,
    as typed: ``Path("")`` would be the current folder) can be written, and
    the ``files`` and ``folders`` a command writes in it
    (:func:`drake_push.files.check_output_folder`).

    Raises:
        UsageError: why not, in one line.
    """
    try:
        return check_output_folder(path, files, folders)
    except OutputPathError as error:
        raise UsageError(f"{option} {_short_path(path)!s}: cannot be written: {error}") from None


def check_outputs(scenario: Path, outputs: dict[str, Path | None]) -> None:
    """Checks, before any work, that every output given (option to path)
    can be written, is not the scenario file and is not another output's
    file (symbolic and hard links seen through): a run must not end by
    failing to write, or by overwriting its input or its other output.

    Raises:
        UsageError: the first output that fails, and why.
    """
    given = [(option, path) for option, path in outputs.items() if path is not None]
    for option, path in given:
        reserve = len(RULES_LOCK_SUFFIX) if option == "--rules" else 0
        try:
            check_output_path(path, reserve=reserve)
        except OutputPathError as error:
            raise UsageError(f"{option} {path}: cannot be written: {error}") from None
        if same_file(path, scenario):
            raise UsageError(f"{option} {path}: is the scenario file, which it would overwrite")
    for index, (option, path) in enumerate(given):
        for other, other_path in given[index + 1 :]:
            if same_file(path, other_path):
                raise UsageError(
                    f"{option} {path} and {other} {other_path} are the same file; "
                    "give each output its own"
                )


def _reason(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return str(error) or type(error).__name__


def write_outputs(command: str, outputs: list[tuple[str, object]], progress) -> int | None:
    """Writes each output (a label such as ``--json out.json`` and a function
    that writes it) even when an earlier one fails, so one output that cannot
    be written loses no other. Returns ``EXIT_OUTPUT_FAILED`` after one line
    naming those that failed, or None when all were written."""
    failed = []
    for label, write in outputs:
        try:
            write()
        except (OSError, ValueError) as error:  # RuleFileError is a ValueError
            failed.append(f"{label} ({_reason(error)})")
        else:
            progress(f"wrote {label}")
    if not failed:
        return None
    written = len(outputs) - len(failed)
    print(
        f"drake-push {command}: error: could not write {', '.join(failed)}"
        + (f"; the other {written} output{'s' if written > 1 else ''} written" if written else ""),
        file=sys.stderr,
    )
    return EXIT_OUTPUT_FAILED


def _write_json(path: Path, document: dict) -> None:
    def write(target: str) -> None:
        with open(target, "w") as stream:
            json.dump(document, stream, indent=1)
            stream.write("\n")

    write_atomically(path, write)


def _count(number: int, noun: str, plural: str | None = None) -> str:
    """``1 segment``, ``2 segments``; ``1 push``, ``2 pushes``."""
    return f"{number} {noun if number == 1 else plural or noun + 's'}"


def _check_plot_format(path: Path | None) -> None:
    """A picture format matplotlib can write, known before the plan is made."""
    if path is None or not path.suffix:
        return
    from matplotlib.backend_bases import FigureCanvasBase

    known = FigureCanvasBase.get_supported_filetypes()
    if path.suffix.lstrip(".").lower() not in known:
        raise UsageError(
            f"--plot {path}: unknown picture format {path.suffix!r} "
            f"(known: {', '.join(sorted(known))})"
        )


def load_with_settings(path: Path, args, sugar: dict[str, object]) -> Scenario:
    """The scenario at ``path`` with the ``--set`` overrides, after the
    settings of the short flags (``sugar``: dotted key to value, ``None``
    when the flag is not given), so an explicit ``--set`` has the last word."""
    flags = [(key, value) for key, value in sugar.items() if value is not None]
    return load_scenario(path, flags + [parse_override(text, str(path)) for text in args.set])


def _levels(args, scenario: Scenario):
    if args.cell_size is None and args.theta_slices is None:
        return None
    if args.cell_size is None or args.theta_slices is None:
        raise UsageError("--cell-size and --theta-slices go together")
    if not (args.cell_size > 0):
        raise UsageError(f"--cell-size must be positive, got {args.cell_size}")
    if args.theta_slices < 4:
        raise UsageError(f"--theta-slices must be at least 4, got {args.theta_slices}")
    return ((args.cell_size, args.theta_slices),)


def command_plan(args) -> int:
    from drake_push.planning.planner import plan

    path = resolve_scenario(args.scenario)
    json_out = Path(args.json) if args.json else None
    plot_out = Path(args.plot) if args.plot else None
    check_outputs(path, {"--json": json_out, "--plot": plot_out})
    _check_plot_format(plot_out)
    if args.rotation_weight is not None and not args.rotation_weight >= 0:
        raise UsageError(f"--rotation-weight must be >= 0, got {args.rotation_weight}")
    scenario = load_with_settings(path, args, {"planner.rotation_weight": args.rotation_weight})
    levels = _levels(args, scenario)

    def progress(line: str) -> None:
        if not args.quiet:
            print(f"[{scenario.name}] {line}", file=sys.stderr, flush=True)

    from drake_push import onetime
    from drake_push.world_changes import with_obstacles, world_states

    onetime.report_to(progress)

    # A world that changes is planned in its first world (the file's
    # obstacles after any change due at the start), and then, from the
    # start as well, in each world a change makes: the way the run would
    # take if it met that world there.
    worlds = world_states(scenario)
    first = with_obstacles(scenario, worlds[0].obstacles) if scenario.changes else scenario
    started = time.perf_counter()
    result, planner = plan(first, levels=levels, progress=progress)
    wall = time.perf_counter() - started

    def summary(result) -> str:
        if not result.feasible:
            return f"no path: {result.message}"
        return (
            f"path found: {_count(len(result.segments), 'segment')}, length {result.length:.3f} "
            f"(translation {result.translation:.3f} m, rotation {result.rotation:.3f} rad, "
            f"weight {result.rotation_weight:.4f} m/rad) on a {result.cell_size * 1000:g} mm / "
            f"{result.theta_slices}-slice grid; C-space {result.build_cspace_s * 1000:.1f} ms, "
            f"search {result.search_s * 1000:.1f} ms"
        )

    print(f"{scenario.name}: {summary(result)}")
    later = []
    for world in worlds[1:]:
        other, _ = plan(with_obstacles(scenario, world.obstacles), levels=levels)
        print(f"{scenario.name}, in the world {world.describe()}, from the start: {summary(other)}")
        later.append({"world": world.describe(), "obstacles": [o.name for o in world.obstacles],
                      **other.to_dict()})  # fmt: skip

    outputs = []
    if json_out is not None:
        document = {"scenario": scenario.name, "source": str(path), **result.to_dict()}
        document["timings"]["wall_s"] = wall
        if scenario.changes:
            document["worlds"] = later
        outputs.append((f"--json {json_out}", lambda: _write_json(json_out, document)))
    if plot_out is not None:

        def write_plot() -> None:
            from drake_push.planning.plots import plan_figure

            figure = plan_figure(scenario, result, planner)
            write_atomically(
                plot_out,
                lambda target: figure.savefig(
                    target, dpi=120, format=plot_out.suffix.lstrip(".").lower() or "png"
                ),
            )

        outputs.append((f"--plot {plot_out}", write_plot))
    failed = write_outputs("plan", outputs, progress)
    if failed is not None:
        return failed
    return EXIT_OK if result.feasible else EXIT_NO_PATH


def command_run(args) -> int:
    path = resolve_scenario(args.scenario)
    json_out = Path(args.json) if args.json else None
    html_out = Path(args.html) if args.html else None
    if args.max_pushes is not None and args.max_pushes < 1:
        raise UsageError(f"--max-pushes must be at least 1, got {args.max_pushes}")
    if args.max_sim_time is not None and not args.max_sim_time > 0:
        raise UsageError(f"--max-sim-time must be positive, got {args.max_sim_time}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    rules_path = Path(args.rules) if args.rules else None
    library = None
    if rules_path is not None:
        if args.controller != CONTEXT_CONTROLLER:
            raise UsageError("--rules needs --controller context (only it uses context rules)")
        if args.cache_dir is not None:
            raise UsageError("--rules and --cache-dir do not go together: --rules FILE uses that "
                             "file and no cache")  # fmt: skip
    # Every output, before anything is read or run.
    check_outputs(path, {"--rules": rules_path, "--json": json_out, "--html": html_out})
    if rules_path is not None and rules_path.exists():
        library = _load_library(rules_path)
    if args.cache_dir is not None:
        if args.no_cache:
            raise UsageError("--cache-dir and --no-cache do not go together")
        if args.controller != CONTEXT_CONTROLLER:
            raise UsageError("--cache-dir needs --controller context (only it uses context rules)")
    # The user's rule cache: with the context controller, unless told otherwise.
    cache = None
    if args.controller == CONTEXT_CONTROLLER and rules_path is None and not args.no_cache:
        cache = _rule_cache(args.cache_dir)
    scenario = load_with_settings(
        path, args, {"run.max_pushes": args.max_pushes, "run.max_sim_time": args.max_sim_time}
    )

    def progress(line: str) -> None:
        if not args.quiet:
            print(f"[{scenario.name}] {line}", file=sys.stderr, flush=True)

    # A first run's one-time work, said as it happens: what is missing of
    # the compiled mechanics and planner is compiled in a second process.
    from drake_push import firstrun, onetime

    onetime.report_to(progress)
    helper = firstrun.start()
    try:
        code = _run_episode(args, path, scenario, progress, cache, library, rules_path,
                            json_out, html_out)  # fmt: skip
        if helper is not None:
            helper.finish()
        return code
    finally:
        if helper is not None:
            helper.stop()
            helper.forget()


def _run_episode(args, path, scenario, progress, cache, library, rules_path, json_out,
                 html_out) -> int:  # fmt: skip
    """``run`` from the rule cache to its outputs."""
    from_cache = 0
    if cache is not None:
        library = cache.load(scenario)
        from_cache = len(library)
        progress(
            f"rule cache {cache.folder(scenario)}: {from_cache} rules for this part and physics"
        )

    # Imported here: pydrake takes about a second to load, and `plan` needs none of it.
    from pydrake.geometry import Meshcat

    from drake_push.sim.episode import run_episode

    meshcat = None
    if args.meshcat or html_out is not None:
        try:
            meshcat = _quiet_meshcat(Meshcat)
        except RuntimeError as error:  # no free port, no network: Drake's message
            raise DrakeFailure(f"Meshcat could not start: {_drake_message(error)}") from None
        if args.meshcat:
            progress(f"Meshcat at {meshcat.web_url()}")
    progress(f"building the world and planning ({args.controller} controller, seed {args.seed})")
    with tempfile.TemporaryDirectory(prefix="drake-push-") as scratch:
        # The recording goes to a scratch file first and to --html with the
        # other outputs, so that failing to write it loses none of them.
        recording = Path(scratch) / "recording.html" if html_out is not None else None
        try:
            result = run_episode(
                scenario,
                args.controller,
                args.seed,
                meshcat=meshcat,
                html=recording,
                progress=progress,
                library=library,
            )
        except RuntimeError as error:
            # A failure while simulating ends the episode as simulation_failed
            # (run_episode): one here is Drake refusing to build the world.
            raise DrakeFailure(f"Drake could not build the world: {_drake_message(error)}") from None
        except KeyboardInterrupt as interrupt:  # SIGINT or SIGTERM
            _keep_learnt_rules(interrupt, scenario, library, cache, rules_path, progress)
            raise
        return _finish_run(args, path, scenario, result, progress, rules_path, json_out,
                           html_out, recording, cache, library, from_cache)  # fmt: skip


def _quiet_meshcat(make):
    """A Meshcat server made without Drake's ``INFO:drake:Meshcat listening
    ...`` line: ``run`` says where it is itself when asked (``--meshcat``),
    and with ``--html`` alone it only records, so the line would point at a
    server nobody is meant to open (and ``--quiet`` must print nothing)."""
    import logging

    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(logging.WARNING, level))
    try:
        return make()
    finally:
        logger.setLevel(level)


def _finish_run(args, path, scenario, result, progress, rules_path, json_out, html_out,
                recording, cache, library, from_cache) -> int:  # fmt: skip
    """``run``'s summary line and outputs, once the episode has ended."""
    error = result.final_error
    print(
        f"{scenario.name}: {'reached the goal' if result.success else 'did not reach the goal'} "
        f"({result.stop_reason}) with the {result.controller} controller, seed {result.seed}: "
        f"{_count(result.pushes, 'push', 'pushes')}, {result.sim_time_s:.1f} s simulated in "
        f"{result.wall_time_s:.1f} s, final error {error['position'] * 100:.2f} cm and "
        f"{error['angle']:.3f} rad, {_count(result.replans, 're-plan')}"
        + (", limit cycle" if result.limit_cycle else "")
        + (", chatter" if result.chatter else "")
        + (
            f", {_count(result.traps_met, 'trap')} ({result.traps_escaped} escaped)"
            if result.traps_met
            else ""
        )
    )
    if result.stop_message:  # the part left the table or tipped, or Drake failed
        print(f"{scenario.name}: {result.stop_message}")
    if result.context_rules:
        c = result.context_rules
        progress(
            f"context rules: {c['known_at_start']} known at the start, {c['learnt']} learnt"
            + (
                f", {c['relearnt']} learnt again ({', '.join(c['relearnt_rules'])})"
                if c.get("relearnt")
                else ""
            )
            + f" ({c['trials']} trials, {c['learning_time_s']:.1f} s); "
            f"{len(result.contexts_met)} contexts met"
        )
    # The learnt rules first (they cost the most to remake), then the rest;
    # each is written even if another fails.
    outputs = []
    if rules_path is not None and result.rule_library is not None:
        outputs.append((f"--rules {rules_path} ({len(result.rule_library)} rules)",
                        lambda: result.rule_library.save(rules_path)))  # fmt: skip
    if cache is not None and result.rule_library is not None:

        def store() -> None:
            # New rules, and rules learnt again (they replace the cached ones).
            new = [r for r in result.rule_library.rules
                   if library.find_control(r.key) is not r]  # fmt: skip
            stored = cache.store(scenario, new)
            progress(f"rule cache: {from_cache} rules from the cache, {stored} new stored")

        outputs.append((f"the rule cache {cache.folder(scenario)}", store))
    if json_out is not None:
        document = {"source": str(path), **result.to_dict()}
        if cache is not None and document.get("context_rules") is not None:
            document["context_rules"]["from_cache"] = from_cache
        outputs.append((f"--json {json_out}", lambda: _write_json(json_out, document)))
    if html_out is not None:
        outputs.append((f"--html {html_out}", lambda: write_atomically(
            html_out, lambda target: shutil.copyfile(recording, target))))  # fmt: skip
    failed = write_outputs("run", outputs, progress)
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat is still serving the run; press Enter to exit. ")
    if failed is not None:
        return failed
    return EXIT_OK if result.success else EXIT_NO_PATH


def _keep_learnt_rules(interrupt, scenario, library, cache, rules_path, progress) -> None:
    """Stores the rules an interrupted run had learnt (``run_episode`` puts
    its library on the interrupt) in the cache or the ``--rules`` file, so
    that the next run starts from them. A failure to write them is one
    warning line: the interrupt is what ends the command."""
    so_far = getattr(interrupt, "rule_library", None)
    if so_far is None or (cache is None and rules_path is None):
        return
    known = library.find_control if library is not None else (lambda key: None)
    new = [r for r in so_far.rules if known(r.key) is not r]
    if not new:
        return
    try:
        if cache is not None:
            stored = cache.store(scenario, new)
            where = f"the rule cache {cache.folder(scenario)}"
        else:
            so_far.save(rules_path)
            stored, where = len(new), f"--rules {rules_path}"
    except (OSError, ValueError) as error:
        print(f"drake-push run: warning: the {len(new)} rules learnt before the interrupt "
              f"could not be kept: {_reason(error)}", file=sys.stderr)  # fmt: skip
        return
    progress(f"kept the {stored} rules learnt before the interrupt in {where}")


class DrakeFailure(Exception):
    """Drake refused before the work began (Meshcat could not start, the
    world could not be built): one line, exit :data:`EXIT_DRAKE_FAILED`."""


def _drake_message(error: BaseException, limit: int = 300) -> str:
    """Drake's message on one line, at most ``limit`` characters."""
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."

def version_line() -> str:
    """``drake-push --version``: the installed distribution's version (from
    its metadata), where the package was imported from (a clone's
    ``PYTHONPATH`` may shadow an install), and Drake's version."""
    from importlib import metadata

    def version(distribution: str) -> str:
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            return "(not installed)"

    package = Path(__file__).resolve().parent
    return (
        f"drake-push {version('drake_push')} from {package} "
        f"(Python {sys.version.split()[0]}, Drake {version('drake')})"
    )


def command_scenarios(args) -> int:
    """``drake-push scenarios``: the built-in scenarios, one line each."""
    from drake_push import catalogue

    def listing() -> int:
        names = catalogue.builtin_names(suite=args.all)
        suite = [n for n in catalogue.builtin_names() if n.startswith(catalogue.SUITE + "/")]
        print(f"{len(names) if args.all else len(names) + len(suite)} built-in scenarios in "
              f"{catalogue.BUILTIN_DIR} (give the name to plan, run, tune or bench):")  # fmt: skip
        width = max((len(n) for n in names), default=0)
        for name in names:
            path = catalogue.BUILTIN_DIR / f"{name}.yaml"
            print(f"  {name:{width}s}  {catalogue.summary(path, max(40, 96 - width))}")
        if suite and not args.all:
            print(
                f"  {catalogue.SUITE + '/':{width}s}  {len(suite)} generated tasks (drake-push "
                "bench suite runs them all; drake-push scenarios --all lists them)"
            )
        return EXIT_OK

    return _quiet_on_broken_pipe(listing)


def _load_library(path: Path):
    """The library in ``path`` (a ``RuleFileError`` naming the file and the
    fault if it is not a valid one; :func:`main` makes it one line)."""
    from drake_push.control.context import RuleLibrary

    return RuleLibrary.load(path)


def _rule_cache(cache_dir: str | None):
    """The rule cache at ``cache_dir`` (``--cache-dir``) or the default
    folder, checked usable before anything runs."""
    from drake_push.control.rule_cache import cache_dir_source

    cache = _open_cache(cache_dir)
    where = "--cache-dir" if cache_dir is not None else f"the rule cache ({cache_dir_source()})"
    try:
        cache.check_usable()
    except OSError as error:
        raise UsageError(f"{where} {_short_path(cache.root)}: cannot be used: {_reason(error)} "
                         "(give --cache-dir DIR or --no-cache)") from None  # fmt: skip
    return cache


def _open_cache(cache_dir: str | None):
    """The rule cache at ``cache_dir`` or the default folder, whose root is
    a folder or nothing yet: a ``UsageError`` (one line) for one that cannot
    be named (``~nouser``), looked up (a name too long) or is a file."""
    from drake_push.control.rule_cache import CacheDirError, RuleCache, cache_dir_source

    if cache_dir is not None and not cache_dir.strip():
        raise UsageError("--cache-dir must name a folder, got an empty string")
    where = "--cache-dir" if cache_dir is not None else f"the rule cache ({cache_dir_source()})"
    try:
        cache = RuleCache(cache_dir)
        if cache.root.exists() and not cache.root.is_dir():
            raise UsageError(f"{where} {_short_path(cache.root)}: not a folder")
    except CacheDirError as error:
        raise UsageError(str(error)) from None
    except OSError as error:
        shown = _short_path(cache_dir if cache_dir is not None else "")
        raise UsageError(f"{where} {shown}: cannot be used: {_reason(error)}") from None
    return cache


def _print_rules(rules, indent: str = "  ") -> None:
    for rule in rules:
        print(
            f"{indent}part {rule.key.part}  {rule.key.neighbourhood:10s} context {str(rule.key):>8s}  "
            f"{len(rule.table.actions):3d} actions available  {rule.trials:4d} trials  "
            f"{rule.learn_time_s:6.1f} s  learnt on {rule.scenario or '?'} at "
            f"({rule.pose[0]:.3f}, {rule.pose[1]:.3f}, {rule.pose[2]:.2f})"
        )


def command_rules(args) -> int:
    if args.cache or args.clear_cache or args.cache_dir is not None:
        if args.library is not None:
            raise UsageError("give a RULES.npz file or --cache, not both")
        return _quiet_on_broken_pipe(lambda: _command_rules_cache(args))
    if args.library is None:
        raise UsageError("give a RULES.npz file, or --cache to list the rule cache")
    if not args.library.strip():
        raise UsageError("RULES.npz must name a file, got an empty string")
    path = Path(args.library)
    library = _load_library(path)  # names the file if it is missing or not a library

    def list_rules() -> int:
        print(f"{path}: {len(library)} context rules")
        _print_rules(library.rules)
        return EXIT_OK

    return _quiet_on_broken_pipe(list_rules)


def _quiet_on_broken_pipe(listing: Callable[[], int]) -> int:
    """Runs ``listing`` (which prints to stdout); a reader that has gone
    (``drake-push rules F | head -1``) ends it quietly with exit 0, as
    ``head`` meant, instead of a ``BrokenPipeError`` traceback. Standard
    output is pointed at the null device so that Python's own flush at exit
    does not fail again (the recipe of Python's ``signal`` documentation)."""
    try:
        code = listing()
        sys.stdout.flush()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_OK
    return code


def _command_rules_cache(args) -> int:
    cache = _open_cache(args.cache_dir)
    try:
        if args.clear_cache:
            removed = cache.clear()
            print(f"rule cache {cache.rules_dir}: removed {removed} rules")
            return EXIT_OK
        entries = cache.entries()
    except OSError as error:
        raise UsageError(f"rule cache {_short_path(cache.root)}: {_reason(error)}") from None
    total = sum(len(e.rules) for e in entries)
    print(f"rule cache {cache.rules_dir}: {total} context rules for {len(entries)} "
          "parts and physics")  # fmt: skip
    for entry in entries:
        d = entry.description
        pusher, friction = d.get("pusher", {}), d.get("physics", {}).get("friction", {})
        tasks = sorted({r.scenario for r in entry.rules.rules if r.scenario})
        print(
            f"  {entry.key}: {len(entry.rules)} rules"
            + (f", {len(entry.refused)} refused" if entry.refused else "")
            + (f"; pusher radius {pusher['radius']:g} m" if "radius" in pusher else "")
            + (f", friction {friction['pusher_part']:g}" if "pusher_part" in friction else "")
            + (f"; learnt on {', '.join(tasks)}" if tasks else "")
        )
        _print_rules(entry.rules.rules, indent="    ")
    return EXIT_OK


class _ArgumentError(Exception):
    """argparse's complaint about the command line, reported in one line."""


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line and exit status 2,
    returned from :func:`main` rather than raised as ``SystemExit``."""

    def error(self, message: str):
        raise _ArgumentError(f"{self.prog}: error: {message} (see {self.prog} --help)")


class _VersionAction(argparse.Action):
    """``--version``: :func:`version_line` as it is (argparse's own action
    rewraps it), made only when asked (reading the metadata costs time)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_line())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="drake-push",
        description="Push a polygonal part to a goal among obstacles: plan, run, compare.",
    )
    parser.add_argument(
        "--version", action=_VersionAction, nargs=0, help="show the version and exit"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    p = commands.add_parser(
        "plan",
        help="plan a collision-free path on the grid C-space",
        description="Plan the part's path from start to goal. Exit 0: path found; 1: no path; 2: bad input.",
    )
    p.add_argument("scenario", help="a scenario YAML file, or the name of a built-in scenario")
    p.add_argument(
        "--json", metavar="OUT.json", help="write the plan (path, segments, timings) as JSON"
    )
    p.add_argument("--plot", metavar="OUT.png", help="write a picture of the C-space and the path")
    p.add_argument(
        "--cell-size",
        type=float,
        help="one grid level with this cell size, m (with --theta-slices)",
    )
    p.add_argument("--theta-slices", type=int, help="number of theta slices of that level")
    p.add_argument(
        "--rotation-weight", type=float, help="metres of path length per radian of rotation"
    )
    _add_set_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(handler=command_plan)

    r = commands.add_parser(
        "run",
        help="push the part to the goal in the simulated (Drake) world",
        description="Simulate one pushing episode: planner, context sensor, switching controller "
        "and push executor in a hydroelastic Drake world. Exit 0: the part reached the goal; "
        "1: it did not; 2: bad input.",
    )
    r.add_argument("scenario", help="a scenario YAML file, or the name of a built-in scenario")
    r.add_argument(
        "--controller",
        choices=CONTROLLER_NAMES,
        default="learned",
        help="a free-space controller, or context: the local-context switching controller, "
        "learning a rule per context met (default: learned)",
    )
    r.add_argument(
        "--rules",
        metavar="RULES.npz",
        help="context rule library: read if it exists, written back with the rules learnt "
        "(with --controller context; then the rule cache is not used)",
    )
    r.add_argument(
        "--cache-dir",
        metavar="DIR",
        help="the rule cache's folder (default $DRAKE_PUSH_CACHE_DIR, else "
        "$XDG_CACHE_HOME/drake_push, else ~/.cache/drake_push)",
    )
    r.add_argument(
        "--no-cache",
        action="store_true",
        help="with --controller context: neither read nor write the rule cache (learn afresh)",
    )
    r.add_argument("--seed", type=int, default=0, help="the episode's seed (default 0)")
    r.add_argument(
        "--json", metavar="OUT.json", help="write the result and the part's trajectory as JSON"
    )
    r.add_argument(
        "--html", metavar="OUT.html", help="write a Meshcat recording that plays back offline"
    )
    r.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat")
    r.add_argument(
        "--max-pushes",
        type=int,
        help="push budget (default: the scenario's run.max_pushes; short for --set run.max_pushes=K)",
    )
    r.add_argument(
        "--max-sim-time",
        type=float,
        help="simulated-time budget, s (default: run.max_sim_time; short for --set run.max_sim_time=S)",
    )
    _add_set_argument(r)
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.set_defaults(handler=command_run)

    lib = commands.add_parser(
        "rules",
        help="list a context rule library, or the rule cache",
        description="List the rules of a library written by drake-push run --rules, or "
        "(--cache) those of the user's rule cache.",
    )
    lib.add_argument(
        "library", nargs="?", metavar="RULES.npz",
        help="a .npz file written by drake-push run --rules",
    )  # fmt: skip
    lib.add_argument("--cache", action="store_true", help="list the rule cache instead")
    lib.add_argument("--cache-dir", metavar="DIR", help="the rule cache's folder (implies --cache)")
    lib.add_argument(
        "--clear-cache", action="store_true", help="remove every rule of the rule cache"
    )
    lib.set_defaults(handler=command_rules)
    listing = commands.add_parser(
        "scenarios",
        help="list the built-in scenarios, one line each (run any by name)",
        description="List the built-in scenarios: each name, which plan, run, tune and bench "
        "take from any folder, and the first sentence of its description. The generated "
        "suite is one line (drake-push bench suite runs it); --all lists its tasks too.",
    )
    listing.add_argument("--all", action="store_true", help="also list the suite's tasks")
    listing.set_defaults(handler=command_scenarios)
    _add_report_parser(commands)
    _add_tune_parser(commands)
    _add_bench_parser(commands)
    _add_suite_parser(commands)
    return parser


def _add_report_parser(commands) -> None:
    report = commands.add_parser(
        "report",
        help="write the evaluation report (report.md, figures, CSV) of results files",
        description="Write report.md, its PNG figures and the same data as CSV from one or more "
        "results files of drake-push bench (drake_push.evaluation.report): several files make "
        "one report (the free-space controllers of one sweep and the context controller of "
        "another, say), and may not hold the same episode twice. A truncated last line (a sweep "
        "killed mid-write) is skipped with a warning; a later line for the same key replaces an "
        "earlier one. Exit 0: written; 2: bad input (a missing or broken results file, an "
        "episode in two files, a bad --out).",
    )
    report.add_argument(
        "results", nargs="+", help="results.jsonl files written by drake-push bench"
    )
    report.add_argument(
        "--out",
        metavar="DIR",
        help="the report's folder (default: the first results file's folder)",
    )
    report.add_argument(
        "--playbacks",
        action="store_true",
        help="also replay the gallery's episodes into Meshcat playbacks (DIR/playback/*.html), "
        "each checked against its record (runs Drake: one episode each)",
    )
    report.add_argument("--quiet", action="store_true", help="no progress lines")
    report.set_defaults(handler=_report)


def _report(args) -> int:
    import warnings

    from drake_push.evaluation import report as reporting
    from drake_push.evaluation.report import ResultsError, load_results_files, write_report

    results_paths = [Path(p) for p in args.results]
    out = Path(args.out) if args.out is not None else results_paths[0].parent
    check_folder(args.out if args.out is not None else out, "--out", reporting.REPORT_FILES,
                 (reporting.PLAYBACK_FOLDER,))  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            results = load_results_files(results_paths)
        except ResultsError as error:
            raise UsageError(str(error)) from None
    for warning in caught:
        print(f"drake-push report: warning: {warning.message}", file=sys.stderr)
    if not results:
        raise UsageError(f"{', '.join(map(str, results_paths))}: no records")
    progress = None if args.quiet else (lambda line: print(f"[report] {line}", file=sys.stderr))
    source = results_paths[0] if len(results_paths) == 1 else results_paths
    failures: list[str] = []
    try:
        report = write_report(results, out, source=source, playbacks=args.playbacks,
                              progress=progress, playback_failures=failures)  # fmt: skip
    except OSError as error:
        print(f"drake-push report: error: could not write the report in {_short_path(out)}: "
              f"{_reason(error)}", file=sys.stderr)  # fmt: skip
        return EXIT_OUTPUT_FAILED
    # The one summary line, on stdout (as run's and plan's): where the report
    # is, and how the episodes went.
    rates = ", ".join(f"{r['controller']} {r['successes']}/{r['measured']}"
                      for r in reporting.controller_rows(results))  # fmt: skip
    print(f"wrote {report} ({_count(len(results), 'episode')}; figures and tables beside it); "
          f"reached the goal: {rates or 'none measured'}")  # fmt: skip
    if failures:  # the report is whole; the playbacks asked for are not
        print(f"drake-push report: error: could not make {len(failures)} of the playbacks "
              f"({failures[0]}); report.md says so in their place", file=sys.stderr)  # fmt: skip
        return EXIT_OUTPUT_FAILED
    return EXIT_OK


def _add_tune_parser(commands) -> None:
    """``drake-push tune``: the learned controller's action grid, measured."""
    from drake_push.evaluation import tune as defaults  # pure numpy: no pydrake loaded

    t = commands.add_parser(
        "tune",
        help="measure the learned controller over a grid of action parameters and choose one",
        description="Measure the learned controller's action sets (k points per edge, l push "
        "directions within +/- 60 deg of the edge normal, push length d) on sample tasks: "
        "success, pushes to the goal, distance per push and the ratio of pushes that reduced "
        "the planner's distance to the goal, within a budget of simulated time. The choice: "
        "highest success, then fewest pushes to the goal, then most distance per push, then "
        "most successful pushes. The tables go to stdout (Markdown), and with --out to "
        "DIR/tune.md, DIR/tune.csv and DIR/tune_episodes.csv. Exit 0 when done; 2: bad input.",
    )
    t.add_argument(
        "scenarios",
        nargs="*",
        metavar="SCENARIO",
        help="sample tasks: scenario files or built-in names (default: "
        f"{' '.join(defaults.DEFAULT_SCENARIOS)})",
    )
    t.add_argument("--k", default=_commas(defaults.DEFAULT_POINTS_PER_EDGE),
                   help="points per edge, comma-separated (default %(default)s)")  # fmt: skip
    t.add_argument("--l", default=_commas(defaults.DEFAULT_DIRECTIONS),
                   help="push directions, comma-separated (default %(default)s)")  # fmt: skip
    t.add_argument("--d", default=_commas(defaults.DEFAULT_PUSH_LENGTHS),
                   help="push lengths in m, comma-separated (default %(default)s)")  # fmt: skip
    t.add_argument("--seeds", type=int, default=defaults.DEFAULT_SEEDS,
                   help="seeds 0..N-1 per candidate and task (default %(default)s)")  # fmt: skip
    t.add_argument("--budget", type=float, default=defaults.DEFAULT_BUDGET, metavar="SECONDS",
                   help="simulated time per episode, s (default %(default)s)")  # fmt: skip
    t.add_argument("--confirm", type=int, default=defaults.DEFAULT_CONFIRM, metavar="N",
                   help="with --sim: how many of the rollout's best to run in the Drake world, "
                   "besides the paper's (default %(default)s)")  # fmt: skip
    t.add_argument(
        "--out", metavar="DIR", help="write tune.md, tune.csv and tune_episodes.csv here"
    )
    which = t.add_mutually_exclusive_group()
    which.add_argument("--rollout", dest="sim", action="store_false",
                       help="measure with the quasi-static rollout only (the default; fast)")  # fmt: skip
    which.add_argument("--sim", dest="sim", action="store_true",
                       help="then confirm the best and the paper's in the Drake world, and "
                       "choose on that table (slow)")  # fmt: skip
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.set_defaults(handler=_tune, sim=False)


def _commas(values) -> str:
    return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in values)


def _number_list(text: str, option: str, kind: type) -> list:
    """``"2,3,4"`` as numbers of ``kind``, or a :class:`UsageError` naming the bad item."""
    items = [item.strip() for item in text.split(",")]
    if not text.strip() or any(not item for item in items):
        raise UsageError(f"{option} {text!r}: give comma-separated numbers, e.g. {option} 2,4")
    values = []
    for item in items:
        try:
            values.append(kind(item))
        except ValueError:
            noun = "an integer" if kind is int else "a number"
            raise UsageError(f"{option}: {item!r} is not {noun}") from None
    return values


def _tune(args) -> int:
    from drake_push.evaluation import tune

    points = _number_list(args.k, "--k", int)
    directions = _number_list(args.l, "--l", int)
    lengths = _number_list(args.d, "--d", float)
    for option, values, check in (
        ("--k", points, lambda v: tune.check_candidate(v, 1, 0.02)),
        ("--l", directions, lambda v: tune.check_candidate(1, v, 0.02)),
        ("--d", lengths, lambda v: tune.check_candidate(1, 1, v)),
    ):
        for value in values:
            try:
                check(value)
            except tune.TuneError as error:
                raise UsageError(f"{option}: {error}") from None
    check_count(args.seeds, "--seeds", "tune.seeds")
    if not (args.budget > 0 and args.budget < float("inf")):
        raise UsageError(f"--budget must be a positive number of seconds, got {args.budget}")
    check_count(args.confirm, "--confirm", "tune.confirm")
    check_count(len(points) * len(directions) * len(lengths), "--k x --l x --d", "tune.candidates")
    out = Path(args.out) if args.out is not None else None
    if out is not None:
        check_folder(args.out, "--out", tune.REPORT_FILES)
    names = args.scenarios or list(tune.DEFAULT_SCENARIOS)
    scenarios = [load_scenario(resolve_scenario(name)) for name in names]

    def progress(line: str) -> None:
        if not args.quiet:
            tune.stderr_progress(line)

    candidates = tune.grid(points, directions, lengths)
    progress(
        f"{len(candidates)} candidates on {len(scenarios)} tasks, {args.seeds} seeds, "
        f"{args.budget:g} s budget" + (", then the Drake world" if args.sim else "")
    )
    try:
        result = tune.tune(scenarios, candidates, args.seeds, args.budget, args.sim,
                           args.confirm, progress)  # fmt: skip
    except tune.TuneError as error:
        raise UsageError(str(error)) from None
    command = "drake-push " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["tune"] else None
    print(tune.to_markdown(result, command), end="")
    if out is not None:
        try:
            for path in tune.write_reports(result, out, command):
                progress(f"wrote {path}")
        except OSError as error:
            print(f"drake-push tune: error: could not write the tables in {_short_path(out)}: "
                  f"{_reason(error)} (they are on stdout above)", file=sys.stderr)  # fmt: skip
            return EXIT_OUTPUT_FAILED
    return EXIT_OK


def _add_bench_parser(commands) -> None:
    b = commands.add_parser(
        "bench",
        help="run every (scenario, controller, seed) episode of a suite, on Dask",
        description="Run every (scenario, controller, seed) episode of the scenario files and "
        "folders given, on a Dask LocalCluster or a running scheduler, appending each "
        "episode's record to DIR/results.jsonl; run again with the same DIR to resume. "
        "Exit 0: the sweep completed (whatever the success rates); 2: bad input.",
    )
    b.add_argument("suite", nargs="+", help="scenario files or folders (a folder: its *.yaml)")
    b.add_argument(
        "--controllers",
        metavar="LIST",
        default=",".join(CONTROLLER_NAMES),
        help=f"comma-separated controllers (default {','.join(CONTROLLER_NAMES)})",
    )
    b.add_argument(
        "--seeds", type=int, default=1, metavar="N", help="seeds 0 .. N-1 per episode (default 1)"
    )
    engine = b.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="worker processes of the LocalCluster (default: one per core); 0: serially "
        "in this process, without Dask",
    )
    engine.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://host:8786 (default $DASK_SCHEDULER_ADDRESS)",
    )
    b.add_argument(
        "--out",
        default="bench-results",
        metavar="DIR",
        help="output folder (default bench-results)",
    )
    b.add_argument(
        "--max-pushes", type=int, metavar="K", help="push budget (short for --set run.max_pushes=K)"
    )
    b.add_argument(
        "--max-sim-time",
        type=float,
        metavar="S",
        help="simulated-time budget, s (short for --set run.max_sim_time=S)",
    )
    _add_set_argument(b)
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    b.set_defaults(handler=_bench)


def _bench(args) -> int:
    from drake_push.evaluation.sweep import (
        LIBRARIES_FOLDER,
        RESULTS_FILE,
        SweepError,
        SweepOutputError,
        run_sweep,
    )

    if args.max_pushes is not None and args.max_pushes < 1:
        raise UsageError(f"--max-pushes must be at least 1, got {args.max_pushes}")
    if args.max_sim_time is not None and not args.max_sim_time > 0:
        raise UsageError(f"--max-sim-time must be positive, got {args.max_sim_time}")
    check_count(args.seeds, "--seeds", "bench.seeds")
    if args.workers is not None:
        cores = os.cpu_count() or 1
        check_count(args.workers, "--workers", "bench.workers", WORKERS_PER_CORE * cores)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not controllers:
        raise UsageError("--controllers names no controller")
    unknown = [c for c in controllers if c not in CONTROLLER_NAMES]
    if unknown:
        raise UsageError(
            f"--controllers: unknown controller {unknown[0]!r}; known: {', '.join(CONTROLLER_NAMES)}"
        )
    check_folder(args.out, "--out", [RESULTS_FILE], [LIBRARIES_FOLDER])
    paths = [resolve_suite(a) for a in args.suite]
    # The short flags first, so an explicit --set has the last word (as in `run`).
    overrides = [f"run.max_pushes={args.max_pushes}"] if args.max_pushes is not None else []
    if args.max_sim_time is not None:
        overrides.append(f"run.max_sim_time={args.max_sim_time}")
    overrides += args.set

    def progress(line: str) -> None:
        if not args.quiet:
            print(f"[bench] {line}", file=sys.stderr, flush=True)

    try:
        summary = run_sweep(
            paths,
            controllers,
            args.seeds,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            overrides=overrides,
            progress=progress,
        )
    except SweepOutputError as error:  # the records before it are kept: a resume continues
        print(f"drake-push bench: error: {error}", file=sys.stderr)
        return EXIT_OUTPUT_FAILED
    except SweepError as error:
        raise UsageError(str(error)) from None
    print(
        f"bench: {summary.total} episodes in {summary.results}: {summary.ran} run now, "
        f"{summary.skipped} from before; {summary.successes} of those run now reached the goal"
        + (f", {summary.crashed} crashed" if summary.crashed else "")
        + (f", {summary.failed} failed" if summary.failed else "")
        + (f"; {len(summary.broken)} scenario files did not load" if summary.broken else "")
        + f" ({summary.elapsed_s:.1f} s)"
    )
    return EXIT_OK


def _add_suite_parser(commands) -> None:
    s = commands.add_parser(
        "suite",
        help="write the evaluation suite (30 shapes x 20 tasks), or check it is in step",
        description="Generate the evaluation suite's scenario files and index.json "
        "(drake_push.evaluation.suite), each planned to prove a path exists. "
        "Exit 0: written, or (--check) in step; 1: --check found differences; 2: bad input.",
    )
    s.add_argument(
        "--out", metavar="DIR", help="the folder to write (default: the project's scenarios/suite)"
    )
    s.add_argument(
        "--check",
        action="store_true",
        help="write nothing: regenerate into a temporary folder and compare with DIR",
    )
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.set_defaults(handler=_suite)


def _suite(args) -> int:
    from drake_push.evaluation import suite

    folder = Path(args.out) if args.out is not None else suite.SUITE_DIR
    if args.check:
        try:
            is_folder = folder.is_dir()
        except (OSError, ValueError):  # a name too long, a NUL byte
            is_folder = False
        if not is_folder:
            raise UsageError(f"--check: {_short_path(folder)}: no such folder to check")
    else:
        # All of it before the generator's minutes of planning.
        check_folder(args.out if args.out is not None else folder, "--out",
                     [*suite.suite_file_names(), suite.INDEX_NAME])  # fmt: skip
        try:
            suite.check_suite_folder(folder, suite.suite_file_names())
        except suite.SuiteFolderError as error:
            raise UsageError(f"--out: {error}") from None

    def progress(line: str) -> None:
        if not args.quiet:
            print(f"[suite] {line}", file=sys.stderr, flush=True)

    started = time.perf_counter()
    if args.check:
        found = suite.check_suite(folder, progress)
        for line in found:
            print(f"{folder}/{line}")
        verdict = f"differs from the generator in {len(found)} files" if found else "in step"
        print(f"{folder}: {verdict} ({time.perf_counter() - started:.0f} s)")
        return EXIT_NO_PATH if found else EXIT_OK
    files = suite.generate(progress=progress)
    try:
        removed = suite.write_suite(folder, files)
    except suite.SuiteFolderError as error:  # the folder changed while the suite was made
        raise UsageError(f"--out: {error}") from None
    except OSError as error:
        print(f"drake-push suite: error: could not write {_short_path(folder)}: {_reason(error)}",
              file=sys.stderr)  # fmt: skip
        return EXIT_OUTPUT_FAILED
    index = json.loads(files[suite.INDEX_NAME])
    infeasible = [e["name"] for e in index["scenarios"] if not e["feasible"]]
    changed = sum(bool(e["changes"]) for e in index["scenarios"])
    print(
        f"{folder}: wrote {len(files) - 1} scenarios and {suite.INDEX_NAME} "
        f"({len(infeasible)} infeasible, {changed} changed to fit"
        + (f", {len(removed)} stale files removed" if removed else "")
        + f") in {time.perf_counter() - started:.0f} s"
    )
    return EXIT_OK


def _add_set_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a scenario setting, a dotted key and a YAML value (e.g. noise.position=0.005, "
        "physics.plant.time_step=0.002); repeatable, checked as the file is",
    )


def _bad_input_errors() -> tuple[type[Exception], ...]:
    """The errors that are bad input: one line and exit 2. A rule file's
    error is among them once its module is loaded (``plan`` never loads it,
    and only a loaded module can have raised it)."""
    errors: tuple[type[Exception], ...] = (ScenarioError, UsageError, GridTooLargeError)
    context = sys.modules.get("drake_push.control.context")
    return errors + ((context.RuleFileError,) if context is not None else ())


def main(argv: list[str] | None = None) -> int:
    import signal

    # Only in place of the default (which ends the process on the spot,
    # leaving its children and scratch behind), and only where Python can;
    # the console script (drake_push.entry) has set it already.
    handle = (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    )
    if handle:
        signal.signal(signal.SIGTERM, on_sigterm)
    try:
        return _main(argv)
    except KeyboardInterrupt as interrupt:
        # Outputs are only written whole at the end, so there is nothing to undo.
        terminated = isinstance(interrupt, Terminated)
        print(f"drake-push: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
    finally:
        if handle:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _ArgumentError as error:
        print(error, file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return args.handler(args)
    except _bad_input_errors() as error:
        print(f"drake-push {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except DrakeFailure as error:
        print(f"drake-push {args.command}: error: {error}", file=sys.stderr)
        return EXIT_DRAKE_FAILED
    finally:
        from drake_push import onetime

        onetime.report_to(None)  # the command's progress lines end with it


if __name__ == "__main__":
    sys.exit(main())
