"""The ``uavpath`` command line: ``grid``, ``plan``, ``check``, ``experiment``, ``view``,
``report``, ``tune``. Each command calls the library and prints; its flags and their words
are :mod:`uavpath.cliargs`.

Exit codes: 0 success, 1 no collision-free path exists (``plan``: no path, or a planned
mission failed the vector check; ``check``: the mission is unsafe), 2 bad input, 3 the
system failed (disk full or read-only, out of memory), 130 interrupted (Ctrl-C or SIGTERM
before the command had written its files: output sets already moved into place stay whole).
A stop that arrives after that, while the command prints its result or the interpreter
shuts down, is ignored (a second one stops a print that hangs): the exit is the command's.
Every error is one line on stderr, never a traceback.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from .cliargs import (
    EXIT_BAD_INPUT,
    EXIT_NO_PATH,
    EXIT_OK,
    EXIT_SYSTEM,
    UNMAPPED_HINT,
    build_parser,
    check_options,
    command_line,
    flag_errors,
    grid_from_args,
    in_flags,
    negatives_joined,
    os_error,
    parse_weights,
    planner_params,
    problem_from_args,
    unmapped_hint,
)
from .errors import ResourceError, UavpathError


def cmd_grid(args) -> int:
    from .io import check_output_file
    from .summary import grid_line, grid_summary, grid_title

    t0 = time.perf_counter()
    for flag, path in (("--out", args.out), ("--png", args.png)):
        if path is not None:  # refused before the map is read: '', a folder, a file's child
            check_output_file(path, flag=flag)
    if args.png is not None and not str(args.png).lower().endswith(".png"):
        raise UavpathError(
            f"--png writes a PNG picture: give a name ending in .png, not {args.png}"
        )
    if args.out and args.png and os.path.abspath(args.out) == os.path.abspath(args.png):
        raise UavpathError(f"--out and --png name one file ({args.png}): the grid would be lost")
    grid = grid_from_args(args)
    if args.out:
        grid.save(args.out)
    if args.png:
        from .viz import save_grid_png

        save_grid_png(grid, args.png, title=grid_title(grid))
    _finishing()
    summary = grid_summary(grid)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{grid_line(summary)} in {time.perf_counter() - t0:.2f} s")
        for label, path in (("grid", args.out), ("picture", args.png)):
            if path:
                print(f"  {label}: {path}")
    return EXIT_OK


class _Progress:
    """``label [####....] done/total`` on one stderr line, cleared at the end; silent when
    stderr is not a terminal (or under --json)."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        width = 30
        bar = int(width * done / total)
        sys.stderr.write(f"\r{self.label:<10} [{'#' * bar}{'.' * (width - bar)}] {done}/{total}")
        if done >= total:
            sys.stderr.write("\r" + " " * (width + 30) + "\r")
        sys.stderr.flush()


def cmd_plan(args) -> int:
    from .io import check_output_dir
    from .options import make_options
    from .pipeline import check_outputs, plan_run
    from .planners import warmup
    from .planners.common import check_dimensions
    from .summary import grid_title, plan_messages, unmapped_message

    if args.out is not None:  # refused before any work: '' or a file where the folder goes
        check_output_dir(args.out)
    params = planner_params(args)
    if args.altitude_frame == "amsl" and args.terrain is None:
        raise UavpathError(
            "--altitude-frame amsl needs --terrain: without a DEM, home's altitude above sea "
            "level is unknown"
        )
    if args.out is not None:  # and a file of the user's (or a folder) where the run's go
        check_outputs(args.out, list(params))
    for algo, p in params.items():  # a bad parameter is reported before any map is read
        make_options(algo, p)
        if args.terrain is not None:  # (without one, --agl is refused with the map options)
            with flag_errors("algorithm"):
                check_dimensions(algo, args.agl)
    weights = parse_weights(args.risk_weight)
    if args.out is not None:
        # the figures' module (matplotlib: about 1.5 s of imports) loads in a second thread
        # while the map is read, much of which (shapely, numba) releases the GIL
        threading.Thread(target=importlib.import_module, args=("uavpath.viz",), daemon=True).start()
    with warnings.catch_warnings():
        if args.unmapped == "empty":  # the user knows: no warning that buildings are unknown
            from .world.load import UnmappedWarning

            warnings.simplefilter("ignore", UnmappedWarning)
        grid = grid_from_args(args)
    if weights is not None and grid.cost is None:
        raise UavpathError("--risk-weight needs a cost layer: give --risk or --cost-raster")
    problem = problem_from_args(args, grid)
    bad, msg = problem.check()
    if bad is not None:
        raise UavpathError(msg)
    tty = sys.stderr.isatty() and not args.json
    # no planner's time includes numba's start-up (over levels, only the kernels it runs)
    warmup(params, layered=grid.options.agl is not None and grid.envelope is not None)

    def notice(n) -> None:  # without --out, no mission file was to be written anyway
        if args.out or n.code != "missions_skipped":
            print(f"uavpath: notice: {n}", file=sys.stderr)

    run = plan_run(
        problem,
        params,
        weights=weights,
        seed=args.seed,
        progress=lambda a: _Progress(a.upper(), tty),
        notice=notice,
        # a saved grid keeps the altitude it was built for (--altitude is refused there)
        altitude_m=args.altitude if args.altitude is not None else grid.options.altitude,
        smooth=args.smooth,
        frame=args.altitude_frame,
        end=args.end,
        speed_m_s=args.speed,
        unmapped=args.unmapped,
    )
    cmd, title = command_line(args), grid_title(run.problem.grid)
    written = run.write(args.out, title=title, command=cmd, notice=notice) if args.out else []
    _finishing()
    print(json.dumps(run.to_json()) if args.json else "\n".join(run.table(written)))
    for line in plan_messages(run.missions):
        print(f"uavpath: {line}", file=sys.stderr)
    beyond = unmapped_message(run.problem, run.missions)
    if beyond:  # the run asked for an area without data: bad input, said last
        raise UavpathError(f"{beyond}; {UNMAPPED_HINT}")
    return EXIT_OK if run.ok else EXIT_NO_PATH


def cmd_check(args) -> int:
    from .mission.read import read_mission
    from .pipeline import check_file

    opts, margin = check_options(args)
    flight = read_mission(args.mission)
    if opts.terrain is None and opts.clearance is not None and flight.altitude_guesses:
        raise UavpathError(
            f"{args.mission}: --clearance compares altitudes above home with building heights, "
            f"and the file has {flight.altitude_guesses[0]}: unverifiable until terrain data "
            "is used; check without --clearance (every building an obstacle at every altitude)"
        )
    with unmapped_hint(), flag_errors("margin", "clearance", "default_height", "terrain"):
        run = check_file(
            args.mission,
            flight,
            args.map,
            margin,
            no_fly=opts.no_fly,
            unmapped=args.unmapped,
            terrain=opts,
            assume_flat=bool(opts.assume_flat),
            overfly_clearance_m=opts.clearance,
            default_height_m=opts.default_height,
        )
    _finishing()
    if opts.terrain is not None and opts.clearance is None:
        # plan's default too; said (after the check: an error stays one line), as a check
        # that asks for no room above the ground and the roofs is rarely what one means
        print(
            "uavpath: notice: no --clearance: legs are checked to stay above the ground and "
            "the roofs, with no vertical clearance (0 m)",
            file=sys.stderr,
        )
    print(json.dumps(run.to_json()) if args.json else "\n".join(run.lines()))
    return EXIT_OK if run.report.safe else EXIT_NO_PATH


def cmd_experiment(args) -> int:
    from .experiments.report import REPORT_MANIFEST, report_names
    from .experiments.runner import run_spec
    from .experiments.spec import load_spec
    from .io import check_output_dir, check_output_file, check_output_set

    check_output_dir(args.out)
    if args.db is not None:  # a folder, or a path through a file: bad input, before any run
        check_output_file(args.db, flag="--db")
    spec = load_spec(args.spec)
    # a file of the user's where the report goes: refused before the runs, not after them
    check_output_set(
        args.out, report_names(s.name for s in spec.scenarios), manifest=REPORT_MANIFEST
    )
    t0 = time.perf_counter()
    with flag_errors("workers", mismatch=True):
        ran, skipped, db, files = run_spec(
            spec,
            args.out,
            db=args.db,
            workers=args.workers,
            scheduler=args.scheduler,
            force=args.force,
            progress=_Progress("runs"),
        )
    _finishing()
    # skipped: the runs this process did not do, found done or done meanwhile by another
    # process on the same database, so the "now" counts of several processes add up
    print(
        f"{spec.name}: {ran} runs now, {skipped} done before or by another process, in {db}, "
        f"{time.perf_counter() - t0:.1f} s"
    )
    for f in files:
        print(f"  wrote {f}")
    return EXIT_OK


def cmd_view(args) -> int:
    import webbrowser

    from .webreport import report_page

    page = report_page(args.dir)
    uri = page.resolve().as_uri()
    if not webbrowser.open(uri):
        print(uri)  # no browser here: the address, to open elsewhere
        raise ResourceError(f"no browser could be started; open {uri}")
    print(f"opened {uri}")
    return EXIT_OK


def cmd_report(args) -> int:
    from .experiments import report
    from .experiments.store import Store
    from .io import check_output_dir

    check_output_dir(args.out)
    if not Path(args.db).is_file():
        raise UavpathError(f"results database not found: {args.db}")
    # read-only: a report never changes the database, nor makes one of a foreign file
    with Store(args.db, readonly=True, timeout=report.LOCK_TIMEOUT) as store:
        files = report.write_report(store, args.out, args.spec_hash)
    _finishing()
    for f in files:
        print(f"  wrote {f}")
    return EXIT_OK


def cmd_tune(args) -> int:
    from .experiments.spec import load_spec
    from .experiments.tune import tune, write_tune
    from .io import check_output_dir

    check_output_dir(args.out)
    spec = load_spec(args.spec)
    with flag_errors("budget", "algorithm"):
        rep = tune(
            spec,
            args.budget,
            storage=args.storage,
            out_dir=args.out,
            progress=_Progress("trials"),
            objective=args.objective,
            algorithm=args.algorithm,
        )
    files = write_tune(rep, args.out)
    _finishing()
    print(rep.text())
    print("\n".join(f"  wrote {f}" for f in files))  # the manifest last
    return EXIT_OK


class _StdoutError(OSError):
    """Writing to stdout failed (a full disk or device, a closed pipe)."""


class _Stdout:
    """``sys.stdout`` for the length of a command, whose write errors are
    :class:`_StdoutError`: the one line then says that stdout failed, not only why (the
    error names no file)."""

    def __init__(self, f) -> None:
        self._f = f

    def write(self, text: str) -> int:
        try:
            return self._f.write(text)
        except OSError as e:
            raise _StdoutError(e.errno, e.strerror or os.strerror(e.errno or 0)) from None

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as e:
            raise _StdoutError(e.errno, e.strerror or os.strerror(e.errno or 0)) from None

    def __getattr__(self, name: str):
        return getattr(self._f, name)


def _quiet_stdout() -> None:
    """stdout failed (a full disk, a closed pipe): point it at /dev/null, so that the
    interpreter's last flush cannot fail again with a traceback."""
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


class _Final:
    """Where the command is: finishing (its files written, its result being printed; a stop
    came meanwhile), or settled (its output flushed: nothing is left to stop); and which
    command it is, as parsed (None until the command line is)."""

    finishing = False
    stopped = False
    settled = False
    command: str | None = None
    #: stops sent again in a row (see :func:`_terminate`), and the last timer sending one
    again = 0
    timer: threading.Timer | None = None
    #: the signal of the last stop raised, and the unraisable hook the command found
    signum: int | None = None
    unraisable = sys.unraisablehook
    #: a stop sent again has not come back yet; stops lost in finalisers (see _unraisable)
    pending = False
    lost = False


def _finishing() -> None:
    """Called by a command once its files are written and only its result is left to print
    (see :func:`_terminate`)."""
    _Final.finishing = True


def _terminate(signum, frame) -> None:
    """SIGTERM and Ctrl-C: a clean stop (``KeyboardInterrupt``), except once the command's
    result is settled, and for the first one that comes while it is finishing: its files
    are written, and the printing of its result goes on, so the exit is the command's (a
    second stop interrupts a print that hangs, on a pipe nobody reads). Python runs a
    handler some bytecodes after the signal came, and under ``PYTHONUNBUFFERED`` each
    ``print`` reaches a reader at once, so a stop sent on reading the last line may be
    handled while that ``print`` returns."""
    if _Final.settled or (_Final.finishing and not _Final.stopped):
        _Final.stopped = True
        return
    resent, _Final.pending = _Final.pending, False
    code = frame.f_code if frame is not None else None
    if (
        code is not None
        and code.co_filename.startswith("<frozen importlib")
        and code.co_name in _IMPORT_LOCK_CODE
        and _Final.again < _AGAIN_TIMES
    ):
        # Raised inside importlib's handling of its global lock (a module lock's weakref
        # callback, run by the main thread while warm-up threads load numba's cache), the
        # exception is swallowed there ("Exception ignored in ... cb") and that lock stays
        # held: the stop was lost and every thread that imported next waited for ever (1
        # SIGTERM in ~70 in the first two seconds of a plan). Sent again a moment later, it
        # is handled once the main thread has left that code, which holds the lock for
        # microseconds (elsewhere in importlib, as waiting for another thread's import,
        # raising is safe and stops at once).
        _send_again(signum)
        return
    if not resent:  # a new stop: it may be sent again as many times as the last one
        _Final.again = 0
    _Final.signum = signum
    raise KeyboardInterrupt


def _send_again(signum) -> None:
    """Send the stop ``signum`` to this process again in :data:`_AGAIN_S` seconds."""
    _Final.again += 1
    _Final.pending = True
    timer = threading.Timer(_AGAIN_S, os.kill, (os.getpid(), signum))
    timer.daemon = True
    _Final.timer = timer
    timer.start()


def _unraisable(args) -> None:
    """``sys.unraisablehook`` while a command runs: a stop :func:`_terminate` raised where
    Python swallows exceptions (a ``__del__``, a weakref callback such as the one a
    ``ThreadPoolExecutor`` leaves, a garbage collector callback) would be lost, printed as
    "Exception ignored in ..." and the command would run on as if never stopped; it is sent
    again instead, at most :data:`_AGAIN_TIMES` times in a row (a stop sent again that is
    swallowed again counts on); past that it is lost, and :func:`main` says so. Anything
    else goes to the hook that was there."""
    if isinstance(args.exc_value, KeyboardInterrupt) and _Final.signum is not None:
        if _Final.again < _AGAIN_TIMES:
            _send_again(_Final.signum)
            return
        _Final.lost = True
    _Final.unraisable(args)


#: importlib's functions that take its global lock (``_imp.acquire_lock``) before their
#: ``try``: a stop is not raised in them (see :func:`_terminate`).
_IMPORT_LOCK_CODE = frozenset({"cb", "_get_module_lock"})
#: Seconds after which such a stop is sent again, and how many times at most in a row
#: before it is raised wherever it lands (a bound, should the main thread stay there).
_AGAIN_S = 0.01
_AGAIN_TIMES = 50


def _run(argv) -> tuple[int, str | None]:
    """Parse ``argv`` and run the command; return its exit code and the one line to end
    stderr with, if any. The parser is built in here too: it loads the planners' options and
    the mission module (numba, 0.5 s), and a Ctrl-C or SIGTERM then is a stop like any other,
    not an import's traceback."""
    flags = True  # until a command whose options are a spec's keys says otherwise
    _Final.finishing = _Final.stopped = _Final.settled = False
    _Final.command = None
    try:
        given = list(sys.argv[1:] if argv is None else argv)
        args = build_parser().parse_args(negatives_joined(given))
        flags = args.command in ("grid", "plan", "check", "view")
        _Final.command = args.command
        args.argv = given  # the report's command line
        code = globals()[f"cmd_{args.command}"](args)
        _finishing()
        sys.stdout.flush()
        _Final.settled = True
        return code, None
    except ResourceError as e:
        return EXIT_SYSTEM, f"uavpath: error: {in_flags(e, flags=flags)}"
    except UavpathError as e:
        return EXIT_BAD_INPUT, f"uavpath: error: {in_flags(e, flags=flags)}"
    except KeyboardInterrupt:
        return 130, "uavpath: interrupted"
    except MemoryError:
        return (
            EXIT_SYSTEM,
            "uavpath: error: out of memory (try a smaller --bbox or a larger --cell)",
        )
    except _StdoutError as e:
        _quiet_stdout()
        return os_error(e)[0], f"uavpath: error: stdout: {os_error(e)[1]}"
    except OSError as e:
        code, why = os_error(e)
        return code, f"uavpath: error: {why}"
    except ImportError as e:
        # A SIGTERM (or Ctrl-C) that lands while a C extension is being imported comes out
        # as an ImportError caused by the KeyboardInterrupt: it is still a stop. Otherwise a
        # module that cannot load here is the system failing (often memory, under ulimit -v).
        if _interrupted(e):
            return 130, "uavpath: interrupted"
        return EXIT_SYSTEM, f"uavpath: error: cannot load {e.name or 'a module'}: {e}"
    except Exception as e:  # a bug: still one line, and an exit code that is not "no path"
        if _interrupted(e):
            return 130, "uavpath: interrupted"
        where = e.__traceback__
        while where is not None and where.tb_next is not None:
            where = where.tb_next
        at = (
            f" at {Path(where.tb_frame.f_code.co_filename).name}:{where.tb_lineno}" if where else ""
        )
        return EXIT_SYSTEM, (
            f"uavpath: internal error ({type(e).__name__}{at}: {e}); please report it"
        )


def _interrupted(e: BaseException) -> bool:
    """Whether ``e`` was caused by a Ctrl-C or SIGTERM: numba turns one that lands while it
    loads a kernel from its cache into "RuntimeError: no compiled object yet"."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _start(argv) -> tuple[int, str | None]:
    """:func:`_run`, once the process is known fit to load the libraries (``ulimit -v``)."""
    from .world.resources import check_start

    try:
        check_start()
    except ResourceError as e:
        return EXIT_SYSTEM, f"uavpath: error: {e}"
    return _run(argv)


_STOPS = (signal.SIGINT, signal.SIGTERM)


def main(argv=None) -> int:
    in_main = threading.current_thread() is threading.main_thread()
    # not when already ours (a main() inside a running one): the hook it found stays kept
    hooked = in_main and sys.unraisablehook is not _unraisable
    if hooked:
        _Final.unraisable, sys.unraisablehook = sys.unraisablehook, _unraisable
    previous = {s: signal.getsignal(s) for s in _STOPS} if in_main else {}
    if in_main:
        for s in _STOPS:  # SIGINT only where Python's own handler has it (not ignored)
            if s == signal.SIGTERM or previous[s] is signal.default_int_handler:
                signal.signal(s, _terminate)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            stdout = sys.stdout
            try:
                if stdout is not None:
                    sys.stdout = _Stdout(stdout)
                code, last = _start(argv)
            finally:
                sys.stdout = stdout
                # The command's result is settled (its files written, its output flushed,
                # or its error known): a Ctrl-C or SIGTERM from here on changes nothing and
                # is ignored, so that the exit is the command's, not 130, nor 143 from a
                # SIGTERM while the interpreter shuts down (which takes a few tenths of a
                # second after a plan, and restores the default action of a Python
                # handler, not of an ignored signal). An in-process caller (tests,
                # notebooks) gets its handlers back.
                for s in previous:
                    signal.signal(s, signal.SIG_IGN if argv is None else previous[s])
                if argv is not None:  # the handler, if used again directly, starts afresh
                    _Final.finishing = _Final.stopped = _Final.settled = False
                    if _Final.timer is not None:  # no stop sent again to the caller's handler
                        _Final.timer.cancel()
                    _Final.again, _Final.timer, _Final.signum = 0, None, None
                    _Final.pending = False
                if hooked:
                    sys.unraisablehook = _Final.unraisable
        except KeyboardInterrupt:  # arrived between the command's end and the line above
            code, last = 130, "uavpath: interrupted"
    for w in caught:  # warnings first: the error, when there is one, is the last line
        if code not in (EXIT_OK, EXIT_NO_PATH) and w.category.__name__ == "HazardWarning":
            continue  # what the map holds beside buildings is for a flight, not a failed run
        if issubclass(w.category, UserWarning | RuntimeWarning):
            print(f"uavpath: warning: {w.message}", file=sys.stderr)
    if _Final.lost:
        _Final.lost = False
        print(
            f"uavpath: warning: a stop came inside finalisers {_AGAIN_TIMES + 1} times in a row, "
            "where Python cannot raise it: the command ran on",
            file=sys.stderr,
        )
    if last is not None:
        print(last, file=sys.stderr)
    if argv is None and (code == 130 or _Final.command in _LEAVE_AT_ONCE):
        # From the console script, with every file committed or rolled back on the way
        # here. Interrupted: leave without joining the worker threads a kernel may still be
        # running in (uavpath.pool), which the interpreter's exit would wait for. Done: leave
        # without the interpreter's teardown, which frees every array and object one by one
        # and runs numba's finalizers (0.6-1.1 s after a plan over Monaco) for a process
        # whose memory the system takes back at once.
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except (OSError, ValueError):  # a closed pipe: what could be said was said
                pass
        os._exit(code)
    return code


#: Commands that leave nothing to clean up once they return (no child process, no pool
#: running, every file committed and closed): the console script ends them with
#: ``os._exit``. ``experiment`` and ``tune`` (process pools, Dask, optuna's database) and
#: ``report`` end the usual way.
_LEAVE_AT_ONCE = ("grid", "plan", "check", "view")


if __name__ == "__main__":
    sys.exit(main())
