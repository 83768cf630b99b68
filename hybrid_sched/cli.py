"""The command line: ``hybrid-sched solve | validate | evaluate | generate``.

Exit codes (spec section 6): 0 a schedule (``optimal`` or ``feasible``),
2 bad input or usage (one line on stderr naming the file and the field),
3 proven ``infeasible``, 4 ``unknown``, 1 internal error. ``--time-limit``
bounds the whole command's wall time, start-up and output included.
"""

from __future__ import annotations

import time

_T0 = time.monotonic()  # before the heavy imports: the time limit counts start-up
_CALLS = 0  # calls of main() in this process; later ones time from their own start

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
from collections.abc import Sequence  # noqa: E402

from hybrid_sched._platform import exit_now, prefer_one_blas_thread, process_age_s  # noqa: E402
from hybrid_sched.errors import STDIN, HybridSchedError, InputError, error_line  # noqa: E402

log = logging.getLogger("hybrid_sched")

OUTPUT_RESERVE_S = 0.25
"""Seconds kept back from ``--time-limit`` for writing the solution and exiting (at most; see
:func:`output_reserve_s`)."""
OUTPUT_MIN_S, OUTPUT_PER_TASK_S = 0.05, 2.5e-4
"""``solve`` keeps ``OUTPUT_MIN_S + OUTPUT_PER_TASK_S * tasks`` seconds, at most OUTPUT_RESERVE_S. Measured (load 1.8):
the solution with its node paths took 4 ms to build and serialise at 50 tasks, 28-35 ms at 200, 0.11-0.25 s at
1,000. A flat 0.25 s took a quarter of a 1 s limit whose start-up had used 0.8 s, and the plan was cut."""


def output_reserve_s(num_tasks: int) -> float:
    """Seconds ``solve`` keeps back from ``--time-limit`` for an instance of ``num_tasks`` tasks."""
    return min(OUTPUT_RESERVE_S, OUTPUT_MIN_S + OUTPUT_PER_TASK_S * num_tasks)


OPTIONAL_EXTRAS = {"torch": "train", "ray": "ray"}
"""Module -> the extra of ``pyproject.toml`` that installs it (``pip install 'hybrid-sched[train]'``)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, no usage dump
        self.exit(2, error_line(f"{message} (see {self.prog} --help)") + "\n")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _seed(text: str) -> int:
    from hybrid_sched.solution import MAX_SEED

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 0 to {MAX_SEED} (2**53 - 1: the solution file records the seed, "
            f"and JSON readers keep integers exactly only up to there), got {text}")
    return value


def _nonneg_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _emit(doc: dict, output: str | None) -> None:
    """The JSON document to ``output`` (written atomically) or, for None or ``-``, to stdout."""
    if output and output != STDIN:
        from hybrid_sched.jsonio import write_json_atomic

        try:
            write_json_atomic(output, doc)
        except OSError as exc:
            raise InputError(f"--output: cannot write: {exc.strerror}", output) from None
    else:
        sys.stdout.write(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        sys.stdout.flush()


def _check_output(output: str | None) -> None:
    """Refuse an unwritable ``--output`` before any work (``-`` is stdout)."""
    if output and output != STDIN:
        from hybrid_sched.jsonio import check_writable

        check_writable(output)


def _stdout_is_terminal() -> bool:
    try:
        return sys.stdout.isatty()
    except (AttributeError, ValueError):  # a replaced or closed stdout
        return False


def _one_of_stdin(*paths: str) -> None:
    if sum(p == STDIN for p in paths) > 1:
        raise InputError("standard input (-) can be read only once; give the other argument as a file", STDIN)


def _summary(ci, sol) -> str:
    """One line for stderr: solver, status, objective, bound, makespan, tasks served, time, first violation."""
    ev = sol.evaluation
    head = f"{sol.solver}: {sol.status}"
    if ev is None:
        return f"{head}, no schedule ({sol.runtime_s:.2f} s)"
    m = ev.metrics
    bound = "" if sol.bound is None else f", bound {sol.bound:.6g}"
    served = ci.num_tasks - ev.num_unserved
    line = (f"{head}, objective {m['objective']:.6g}{bound}; makespan {m['makespan']:.6g}, "
            f"{served}/{ci.num_tasks} tasks on {ci.num_agvs} AGVs ({sol.runtime_s:.2f} s)")
    if ev.violations:
        v = ev.violations[0]
        line += f"; breaks {v.constraint}" + (f" ({v.task})" if v.task else "") + f" by {v.amount:.6g}"
        if len(ev.violations) > 1:
            line += f" and {len(ev.violations) - 1} more"
    return line


TERMINAL_AGV_LINES = 12
"""AGVs listed one per line in the terminal summary (the rest are counted)."""
TERMINAL_TASKS_PER_AGV = 10
"""Task ids shown per AGV in the terminal summary (the rest are counted)."""


def _human_summary(ci, sol, output: str | None) -> str:
    """The terminal view of a solve: status, figures, each AGV's task order, where the JSON went."""
    from hybrid_sched.schema import display_id

    inst = ci.instance
    ev = sol.evaluation
    lines = [f"{display_id(inst.name)}: {inst.num_tasks} tasks, {inst.num_agvs} AGVs, {inst.map.kind} map",
             f"solver {sol.solver}: {sol.status} in {sol.runtime_s:.2f} s"]
    if ev is None:
        lines.append("no schedule" + (" (proven: no schedule meets the hard constraints)"
                                      if sol.status == "infeasible" else " found within the time limit"))
    else:
        m = ev.metrics
        bound = "" if sol.bound is None else f" (bound {sol.bound:.6g})"
        lines.append(f"objective {m['objective']:.6g}{bound}")
        lines.append(f"makespan {m['makespan']:.6g}, mean completion {m['mean_completion']:.6g}, "
                     f"mean tardiness {m['mean_tardiness']:.6g}, distance {m['distance']:.6g}, "
                     f"balance ratio {m['balance_ratio']:.4g}")
        for v in ev.violations[:3]:
            lines.append(f"breaks {v.constraint}" + (f" ({display_id(v.task)})" if v.task else "")
                         + (f" [{display_id(v.agv)}]" if v.agv else "") + f" by {v.amount:.6g}")
        if len(ev.violations) > 3:
            lines.append(f"... and {len(ev.violations) - 3} more violations")
        for a, agv in enumerate(inst.agvs[:TERMINAL_AGV_LINES]):
            order = [display_id(inst.tasks[j].id) for j in ev.routes[a]]
            shown = " -> ".join(order[:TERMINAL_TASKS_PER_AGV])
            more = f" (+{len(order) - TERMINAL_TASKS_PER_AGV} more)" if len(order) > TERMINAL_TASKS_PER_AGV else ""
            lines.append(f"  {display_id(agv.id)}: {shown or '(idle)'}{more}")
        if inst.num_agvs > TERMINAL_AGV_LINES:
            lines.append(f"  ... and {inst.num_agvs - TERMINAL_AGV_LINES} more AGVs")
        if ev.num_unserved:
            lines.append(f"unserved: {ev.num_unserved} tasks")
    lines.append(f"solution JSON written to {output}" if output else
                 "solution JSON: add --output FILE (or pipe stdout: hybrid-sched solve ... > FILE)")
    return "\n".join(lines)


def _model_option(args: argparse.Namespace) -> dict:
    """``{"model_dir": DIR}`` for ``solve --model DIR``: the solvers that read a trained model take it as a
    ``model_dir`` keyword (the registry passes it on); any other solver refuses the option."""
    if getattr(args, "model", None) is None:
        return {}
    import inspect

    from hybrid_sched.errors import InputError
    from solvers.registry import solver_class

    if "model_dir" not in inspect.signature(solver_class(args.solver)).parameters:
        raise InputError(f"--model: solver {args.solver!r} takes no trained model (rl does)")
    return {"model_dir": args.model}


def cmd_solve(args: argparse.Namespace) -> int:
    from hybrid_sched.instance import load_instance
    from hybrid_sched.solution import solution_to_dict
    from solvers import Budget, get_solver

    terminal = _stdout_is_terminal() and args.output != STDIN
    _check_output(args.output)
    solver = get_solver(args.solver, **_model_option(args))
    ci = load_instance(args.instance, deadline=_T0 + args.time_limit - OUTPUT_RESERVE_S)
    reserve = output_reserve_s(ci.num_tasks)
    deadline = _T0 + args.time_limit - reserve
    budget = Budget(time_limit_s=max(0.0, deadline - time.monotonic()), deadline=deadline,
                    workers=args.workers, deterministic=args.deterministic)
    from solvers.guard import solve_within

    sol = solve_within(solver, ci, budget, seed=args.seed)  # distances bound to the deadline (exit 4 past it)
    if terminal and not args.output:
        print(_human_summary(ci, sol, None))
        return sol.exit_code
    doc = solution_to_dict(ci, sol, paths=not args.no_paths, deadline=deadline + reserve * 0.6)
    _emit(doc, args.output)
    if terminal:
        print(_human_summary(ci, sol, args.output))
    else:
        print(_summary(ci, sol), file=sys.stderr)
    return sol.exit_code


def cmd_validate(args: argparse.Namespace) -> int:
    from hybrid_sched.errors import display_source
    from hybrid_sched.instance import load_instance
    from hybrid_sched.schema import display_id

    _one_of_stdin(*args.instances)
    for path in args.instances:
        ci = load_instance(path)
        inst = ci.instance
        print(f"{display_source(path)}: ok, {display_id(inst.name)}: {inst.num_tasks} tasks, {inst.num_agvs} AGVs, "
              f"{inst.map.kind} map with {len(inst.map.nodes)} nodes", file=sys.stderr)
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from hybrid_sched.errors import display_source
    from hybrid_sched.instance import load_instance
    from hybrid_sched.jsonio import read_json_file
    from hybrid_sched.solution import check_solution

    _one_of_stdin(args.instance, args.solution)
    _check_output(args.output)
    ci = load_instance(args.instance)
    check = check_solution(ci, read_json_file(args.solution), args.solution)
    ev = check.evaluation
    report = {
        "instance": ci.instance.name,
        "solution": args.solution,
        "consistent": not check.problems,
        "valid": ev.is_valid and not check.problems,
        "problems": list(check.problems),
        "metrics": ev.metrics,
        "violations": [v.to_dict() for v in check.violations],
    }
    _emit(report, args.output)
    if check.problems:
        first = check.problems[0]
        more = f" (and {len(check.problems) - 1} more)" if len(check.problems) > 1 else ""
        print(error_line(f"{first}{more}", args.solution), file=sys.stderr)
        return 2
    state = "valid" if ev.is_valid else f"breaks {len(ev.violations)} hard constraint(s)"
    print(f"{display_source(args.solution)}: consistent with the evaluator, {state}, objective {ev.objective:.6g}",
          file=sys.stderr)
    return 0


def cmd_execute(args: argparse.Namespace) -> int:
    """Execute a solution's task orders on the map: collision-free timed paths (conflicts.md), the solution
    written with them and the executed figures; exit 0 collision-free, 4 unresolved conflicts, 2 bad input."""
    from hybrid_sched.errors import display_source
    from hybrid_sched.instance import load_instance
    from hybrid_sched.jsonio import read_json_file
    from hybrid_sched.solution import NO_PROOF, build_solution, check_solution, solution_to_dict

    _one_of_stdin(args.instance, args.solution)
    _check_output(args.output)
    deadline = _T0 + args.time_limit - OUTPUT_RESERVE_S
    ci = load_instance(args.instance, deadline=deadline)
    if ci.instance.constraints.conflicts != "avoid":
        raise InputError("constraints.conflicts: is 'off', so AGVs never meet and there is nothing to execute "
                         "(set it to 'avoid', conflicts.md section 1)", args.instance)
    doc = read_json_file(args.solution)
    # the orders, checked as `evaluate` checks them (format, instance, AGVs, tasks); its figures are replaced
    orders = check_solution(ci, doc, args.solution).evaluation.routes
    from hybrid_sched.execute import execute

    execution = execute(ci, orders, deadline=deadline, seed=args.seed)
    origin = {k: doc.get(k) for k in ("solver", "status", "objective", "bound")}
    sol = build_solution(ci, str(doc.get("solver") or "unknown"), orders, NO_PROOF, execution=execution,
                         runtime_s=float(execution.stats.get("runtime_s", 0.0)), seed=args.seed,
                         stats={"executed_from": origin})
    _emit(solution_to_dict(ci, sol), args.output)
    ev = sol.evaluation
    m = ev.metrics
    print(f"{display_source(args.solution)}: executed, {sol.status}, objective {m['objective']:.6g}, "
          f"conflicts {m['conflicts']}, execution delay {m['execution_delay']:.6g} "
          f"({sol.runtime_s:.2f} s)", file=sys.stderr)
    return sol.exit_code


def _plain(text: str) -> str:
    """A docstring line without its reST markup (````x````, ``:func:`x```) and pointers to the module docstring."""
    import re

    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text).replace("``", "")
    return re.sub(r"[;,]? *\(?see the module docstring\)?", "", text).strip()


def cmd_solvers(args: argparse.Namespace) -> int:
    """One line per registered solver: its name and what it does (its ``description`` or docstring's first line)."""
    from solvers.registry import available, describe, solver_class

    names = available()
    width = max(map(len, names), default=0)
    for name in names:
        try:
            text = _plain(describe(solver_class(name)))
        except ImportError as exc:
            extra = OPTIONAL_EXTRAS.get((exc.name or "").split(".")[0])
            text = f"(not available: needs {exc.name}" + (f"; pip install 'hybrid-sched[{extra}]')" if extra else ")")
        print(f"{name:<{width}}  {text}")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from hybrid_sched.generate import generate_from_args

    return generate_from_args(args)


def build_parser(solve_only: bool = False) -> argparse.ArgumentParser:
    """The argument parser of every command (``solve_only``: without those that import their own modules)."""
    p = _Parser(prog="hybrid-sched", description="Schedule fleets of AGVs: which vehicle carries which "
                "transport task, in what order, at what time.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("solve", help="solve an instance, print the solution JSON (a summary on a terminal)",
                       description="Solve INSTANCE. When stdout is a terminal, print a short summary (status, "
                       "figures, each AGV's task order) and write the solution JSON only with --output; when "
                       "stdout is a pipe or a file, print the JSON there (or to --output) and a one-line summary "
                       "to stderr. Exit 0 schedule, 2 bad input, 3 infeasible, 4 unknown.")
    s.add_argument("instance", help="instance file (hybrid-sched/instance@1), or - for standard input")
    s.add_argument("--solver", default="hybrid", help="solver name (default hybrid); see `hybrid-sched solvers`")
    s.add_argument("--time-limit", type=_positive_float, default=10.0,
                   help="wall-clock seconds for the whole command (default 10)")
    s.add_argument("--seed", type=_seed, default=0, help="random seed, 0 to 2**53 - 1 (default 0)")
    s.add_argument("--output", "-o", help="write the solution JSON here (checked before solving; - for stdout)")
    s.add_argument("--workers", type=_nonneg_int, default=2,
                   help="worker threads for solvers that use them (default 2; 0 = all cores)")
    s.add_argument("--deterministic", action="store_true",
                   help="same seed, same schedule (CP-SAT: one deterministic worker search)")
    s.add_argument("--no-paths", action="store_true", help="leave node paths out of the solution")
    s.add_argument("--model", metavar="DIR", help="trained policy for rl: a `hybrid-sched train` run folder "
                   "(its model.safetensors + model.json) or a checkpoint stem (default: the shipped model)")
    s.set_defaults(func=cmd_solve)

    v = sub.add_parser("validate", help="check instance files", description="Check instance files against "
                       "the format (spec section 2); exit 0 when all are valid, 2 at the first bad one.")
    v.add_argument("instances", nargs="+", help="instance files (- for standard input)")
    v.set_defaults(func=cmd_validate)

    e = sub.add_parser("evaluate", help="re-check a solution file against an instance",
                       description="Re-time the task orders of SOLUTION on INSTANCE with the evaluator and "
                       "compare every reported time, figure and violation; exit 0 when consistent, 2 when not.")
    e.add_argument("instance", help="instance file (- for standard input)")
    e.add_argument("solution", help="solution file (- for standard input)")
    e.add_argument("--output", "-o", help="write the report here instead of stdout (checked first)")
    e.set_defaults(func=cmd_evaluate)

    x = sub.add_parser("execute", help="execute a solution's task orders: collision-free timed paths",
                       description="Read the task orders of SOLUTION, plan every AGV's movement on the map of "
                       "INSTANCE (constraints.conflicts 'avoid') with the executor (prioritised safe-interval path "
                       "planning), and write the solution with each AGV's timed_path and the executed figures. "
                       "Exit 0 collision-free, 4 when conflicts stay unresolved (still written), 2 bad input.")
    x.add_argument("instance", help="instance file with constraints.conflicts 'avoid' (- for standard input)")
    x.add_argument("solution", help="solution file whose task orders are executed (- for standard input)")
    x.add_argument("--output", "-o", help="write the executed solution here (default stdout; checked first)")
    x.add_argument("--time-limit", type=_positive_float, default=60.0,
                   help="wall-clock seconds for the whole command (default 60); AGVs not planned by then "
                   "keep paths that ignore the others, and their conflicts are reported")
    x.add_argument("--seed", type=_seed, default=0, help="breaks ties between AGVs of equal priority (default 0)")
    x.set_defaults(func=cmd_execute)

    sv = sub.add_parser("solvers", help="list the registered solvers, one line each",
                        description="List every solver of the registry (entry points hybrid_sched.solvers) "
                        "with a one-line description.")
    sv.set_defaults(func=cmd_solvers)
    if solve_only:  # the commands below import their modules (70 ms); solve's --time-limit counts start-up
        return p

    try:
        from hybrid_sched.generate import add_generate_arguments
    except ImportError:  # pragma: no cover - generate.py is part of the package
        add_generate_arguments = None
    if add_generate_arguments is not None:
        g = sub.add_parser("generate", help="generate instances (warehouse grid, graph, euclidean)",
                           description="Generate a seeded instance and write it as JSON.")
        add_generate_arguments(g)
        g.set_defaults(func=cmd_generate)

    # bench: the sweep harness (the package hybrid_sched/bench/; its top level imports only the stdlib)
    from hybrid_sched.bench import add_bench_arguments, cmd_bench

    b = sub.add_parser("bench", help="run a benchmark sweep, or summarize one",
                       description="Run every instance x solver x seed x time limit in worker processes "
                       "or Ray tasks (--backend; --jobs at a time, each under a watchdog), append one JSON "
                       "line per cell to OUT/results.jsonl (a rerun skips recorded cells), then write OUT/summary.md, "
                       "summary.csv, pairwise.csv and plots/. Exit 0 when every cell ran, 1 when a cell "
                       "failed (error or timeout), 2 on bad input.")
    add_bench_arguments(b)
    b.set_defaults(func=cmd_bench)

    # plot: Gantt chart and routes of a solution file (hybrid_sched/plot.py; matplotlib imported lazily)
    from hybrid_sched.plot import add_plot_arguments, cmd_plot

    pl = sub.add_parser("plot", help="draw a solution: Gantt chart and routes on the map (PNG)",
                        description="Check SOLUTION against INSTANCE with the evaluator, then draw the "
                        "timetable of every AGV and the routes on the map into a PNG; exit 2 when the file is "
                        "inconsistent.")
    add_plot_arguments(pl)
    pl.set_defaults(func=cmd_plot)

    # view: one self-contained HTML page (hybrid_sched/view.py; its top level imports only the stdlib)
    from hybrid_sched.view import add_view_arguments, cmd_view

    vw = sub.add_parser("view", help="write a solution as one self-contained HTML page (map, AGVs over time, Gantt)",
                        description="Check SOLUTION against INSTANCE with the evaluator, then write one HTML file "
                        "(CSS, JavaScript and data inline; it works offline) showing the map with the AGVs moving "
                        "along their timed paths (play, pause, time slider, speed), the Gantt chart per AGV, the "
                        "conflicts and the late tasks. Without timed paths it draws the earliest timetable. Exit 2 "
                        "when the file is bad or inconsistent.")
    add_view_arguments(vw)
    vw.set_defaults(func=cmd_view)

    # train: the IPPO trainer (rl/train_cli.py parses without torch; rl.train is imported when it runs)
    from rl.train_cli import add_train_arguments, cmd_train

    tr = sub.add_parser("train", help="train the dispatch policy (IPPO / PPO), write checkpoints and curves",
                        description="Train the rl policy (default config: the shipped model's, "
                        "rl/configs/objective.json; --source: your own instance folder or generator configuration) "
                        "from a JSON config of rl.train.Args into RUN_DIR; solve --model RUN_DIR uses it "
                        "(config.json, log.csv, checkpoints/last.*, model.safetensors + model.json, curves.png); "
                        "--resume continues exactly from the last checkpoint.")
    add_train_arguments(tr)
    tr.set_defaults(func=cmd_train)

    # convert-movingai: MovingAI .map + .scen -> grid instance (hybrid_sched/movingai.py; numpy imported lazily)
    from hybrid_sched.movingai import add_convert_arguments, cmd_convert

    cm = sub.add_parser("convert-movingai", help="build a grid instance from a MovingAI .map and .scen file",
                        description="Turn a MovingAI map into the instance's grid, the first N scenario rows into "
                        "tasks (start = pickup, goal = delivery) and the start cells of the next M rows into AGV "
                        "starts; releases, services and due times are drawn from --seed. Exit 2 on a bad file, "
                        "naming it and the line.")
    add_convert_arguments(cm)
    cm.set_defaults(func=cmd_convert)
    return p


_IN_CONSOLE_SCRIPT = False
"""True only when ``main`` runs as the process entry point (never when called in-process, e.g. by tests)."""


def _missing_extra(exc: ImportError) -> str | None:
    """The extra that installs the module an ImportError names (torch: ``train``), or None."""
    return OPTIONAL_EXTRAS.get((getattr(exc, "name", None) or "").split(".")[0])


def _silence_stdout() -> None:
    """Point standard output at /dev/null, so the final flush cannot raise on a closed pipe again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no real file descriptor (a test's captured stream)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hybrid-sched`` console script."""
    global _T0, _CALLS
    if _CALLS or not _IN_CONSOLE_SCRIPT:
        # an in-process call (tests, notebooks) is timed from its own start, not from the import
        # (a test process imports this module at collection, long before its first call)
        _T0 = time.monotonic()
    _CALLS += 1
    words = [w for w in (sys.argv[1:] if argv is None else argv) if not w.startswith("-")]
    parser = build_parser(solve_only=words[:1] == ["solve"])
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        code = int(args.func(args))
    except InputError as exc:
        print(error_line(exc.message, exc.source), file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        print(error_line("interrupted"), file=sys.stderr)
        code = 130
    except BrokenPipeError:
        # the reader of standard output went away (``hybrid-sched solvers | head -1``): end quietly,
        # with the shell's code for a process killed by SIGPIPE, as other Unix tools do
        _silence_stdout()
        code = 141
    except ImportError as exc:
        extra = _missing_extra(exc)
        if extra is None:
            if args.debug:
                raise
            print(error_line(f"{type(exc).__name__}: {exc} (rerun with --debug for a traceback)",
                             kind="internal error"), file=sys.stderr)
            code = 1
        else:
            print(error_line(f"{args.command}: needs {exc.name}, which is not installed: "
                             f"pip install 'hybrid-sched[{extra}]'"), file=sys.stderr)
            code = 2
    except (HybridSchedError, Exception) as exc:  # internal error: exit 1
        if args.debug:
            raise
        print(error_line(f"{type(exc).__name__}: {exc} (rerun with --debug for a traceback)",
                         kind="internal error"), file=sys.stderr)
        code = 1
    if _IN_CONSOLE_SCRIPT:
        # No interpreter teardown (see hybrid_sched._platform.exit_now): a solver's helper thread or
        # the teardown of numpy/OR-Tools/HiGHS would overrun --time-limit. Everything is written by now.
        exit_now(code)
    return code


def console_main() -> int:
    """The ``hybrid-sched`` console script: :func:`main` as the process entry point.

    ``--time-limit`` counts from the process start (:func:`hybrid_sched._platform.process_age_s`),
    so the interpreter's start-up and the package import are inside the limit.
    """
    global _IN_CONSOLE_SCRIPT, _T0
    _IN_CONSOLE_SCRIPT = True
    if not _CALLS:
        _T0 = min(_T0, time.monotonic() - process_age_s())
    if [w for w in sys.argv[1:] if not w.startswith("-")][:1] == ["solve"]:
        prefer_one_blas_thread()  # before numpy's import (start-up; the user's setting wins)
    return main()


if __name__ == "__main__":
    sys.exit(console_main())
