"""What users see: one-line errors, progress on stderr, data on stdout."""
from __future__ import annotations

import contextlib
import errno
import functools
import math
import os
import signal
import sys
import time
import warnings

import click

from dlord.formats.errors import FormatError, FormatWarning


class UserError(click.ClickException):
    """A mistake the user can fix; printed as one line, exit 1, never a traceback."""

    def show(self, file=None):
        click.echo(f"dlord: error: {self.format_message()}", err=True)


@contextlib.contextmanager
def _exit_on_sigterm():
    """SIGTERM unwinds like Ctrl-C (temp files removed, worker processes stopped) and exits 143."""
    import threading

    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stdout_gone() -> None:
    """The reader of our stdout left (`dlord ... -o - | head`): exit quietly, as `yes | head` does."""
    with open(os.devnull, "w") as devnull, contextlib.suppress(OSError, ValueError):
        os.dup2(devnull.fileno(), sys.stdout.fileno())  # so that the flush at exit does not complain
    sys.exit(128 + signal.SIGPIPE)


def os_error_message(exc: OSError) -> str:
    """'PATH: reason' for an OSError, e.g. 'out/a.csv: permission denied'."""
    reason = (exc.strerror or str(exc)).lower()
    if exc.errno == errno.ENOSPC:
        reason = "no space left on the device"
    return f"{exc.filename}: {reason}" if exc.filename else reason


def user_errors(func):
    """Turn what the library raises on bad input and failed writes into one-line UserErrors (exit 1):
    FormatError, OSError (permission denied, disk full, missing file), MemoryError; a closed stdout exits 141
    silently, Ctrl-C exits 130 and SIGTERM 143, never with a traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            with _exit_on_sigterm(), warnings.catch_warnings():
                show_other = warnings.showwarning

                def show(message, category, *rest, **kw):
                    if issubclass(category, FormatWarning):
                        warn(f"warning: {message}")
                    else:
                        show_other(message, category, *rest, **kw)

                warnings.simplefilter("default", FormatWarning)
                warnings.showwarning = show
                return func(*args, **kwargs)
        except FormatError as exc:
            raise UserError(str(exc)) from None
        except BrokenPipeError:
            _stdout_gone()
        except FileNotFoundError as exc:
            raise UserError(f"{exc.filename}: no such file") from None
        except OSError as exc:
            if exc.errno == errno.EPIPE:
                _stdout_gone()
            raise UserError(os_error_message(exc)) from None
        except MemoryError:
            raise UserError("out of memory (the inputs or the requested sizes are too large for this machine)"
                            ) from None
        except KeyboardInterrupt:
            click.echo("dlord: interrupted", err=True)
            sys.exit(130)

    return wrapper


# The first line of a motion file's own text: what '-' (file names on stdin) does not take for a file name.
_MOTION_TEXT = {"HIERARCHY": "a BVH file's text", "PathFileType": "a TRC file's text",
                "# dlord markers": "a dlord CSV file's text"}


def stdin_paths() -> list[str]:
    """The file names '-' stands for: one a line on stdin (blank lines skipped), bytes decoded as the file system
    does. A motion file piped in itself (`cat take.bvh | dlord convert - ...`: a BVH's or TRC's text, a C3D's or
    FBX's bytes) is refused in one line: each of its lines was taken for a file name (a 'no such file' for every
    line of a BVH, a traceback for a C3D's NUL bytes, its bytes printed back)."""
    stream = getattr(sys.stdin, "buffer", None)
    data = stream.read() if stream is not None else sys.stdin.read().encode("utf-8", "surrogateescape")
    lines = [line.strip() for line in os.fsdecode(data).splitlines() if line.strip()]
    what = "binary data (a C3D, FBX or NPZ file?)" if b"\0" in data else \
        next((kind for start, kind in _MOTION_TEXT.items() if lines and lines[0].startswith(start)), None)
    if what is not None:
        raise UserError(f"-: stdin holds {what}, not file names: '-' reads one file name a line "
                        "(e.g. ls *.bvh | dlord ... -); give the file itself as an argument")
    return lines


def check_outputs(inputs, outputs, made_from=None, force: bool = False) -> None:
    """Refuse, before any work, an output path that is one of the run's inputs, that two jobs share, that is a
    folder, or (without --force) that exists: an earlier output is never overwritten unasked.

    made_from[i] names the job that writes outputs[i] (e.g. its input), for the message. Paths are compared after
    resolving links ('-' = stdout is never compared nor refused). An input is never overwritten, even with force.
    """
    def key(path) -> tuple:
        real = os.path.realpath(path)
        try:
            info = os.stat(real)
            return ("inode", info.st_dev, info.st_ino)  # hard links and case-insensitive file systems too
        except OSError:
            return ("path", real)

    given_inputs = {}
    for path in inputs:
        if str(path) != "-":
            given_inputs.setdefault(key(path), str(path))
    seen = {}
    files = [(i, path) for i, path in enumerate(outputs) if path is not None and str(path) != "-"]
    for i, path in files:
        k = key(path)
        if k in given_inputs:
            raise UserError(f"{path}: the output would overwrite the input {given_inputs[k]}")
        job = str(made_from[i]) if made_from is not None else str(path)
        if k in seen:
            raise UserError(f"{path}: two jobs of this run would write this one file ({seen[k]} and {job})")
        seen[k] = job
        if os.path.isdir(path):
            raise UserError(f"{path}: is a folder; give an output file name")
    existing = [path for _, path in files if os.path.lexists(path)]
    if existing and not force:
        count = (f"{len(existing)} of the {len(files)} outputs {'exists' if len(existing) == 1 else 'exist'}; "
                 if len(files) > 1 else "")
        raise UserError(f"{existing[0]} exists ({count}pass --force to overwrite)")


def split_counts(split) -> dict:
    """Clips per split, train first and test next (then any other), whichever split the cache's first clip is in:
    one order in every summary line and table."""
    from collections import Counter

    order = {"train": 0, "test": 1}
    return dict(sorted(Counter(split).items(), key=lambda item: order.get(item[0], 2)))


def folder_not_stdout(ctx, param, value):
    """Click callback of an option that names a folder: '-', which is stdout for a file output, made a folder named
    '-' there (`sample -o -`, `convert --out-dir -`); refused in one line instead."""
    if value == "-":
        option = max(param.opts, key=len)
        raise UserError(f"-: {option} names a folder (of files), not stdout; give a folder name")
    return value


def force_option(func):
    """-f / --force of every command that writes output files (`check_outputs`)."""
    return click.option("-f", "--force", is_flag=True,
                        help="Overwrite output files that exist (without it the command stops, before any work, "
                             "rather than replace an earlier output).")(func)


def finite_floats(text: str, option: str) -> list[float]:
    """'0.7,0.3' -> [0.7, 0.3]; refuses words, nan and inf with a one-line error naming the option."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise UserError(f"{option}: expected numbers like 0.7,0.3, got '{text}'") from None
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"{option}: expected finite numbers, got '{text}'")
    return values


# Upper limits on what a user may ask for, so that a typo cannot take all the memory (stated in --help).
MAX_FRAMES = 250_000  # output frames of a generated clip (35 minutes at 120 fps, over 2 hours at 30 fps)
MAX_SIDE = 8192  # pixels, either side of a rendered picture


def engine_options(func):
    """--device, --threads and --runtime: where and on what the networks of a loaded model run (`compute_options`
    plus the inference backend)."""
    from dlord.models.runtime import RUNTIMES

    func = click.option("--runtime", type=click.Choice(RUNTIMES), envvar="DLORD_RUNTIME", default="auto",
                        show_default=True,
                        help="Inference backend: numpy (starts without importing torch; CPU, one BLAS thread), torch, "
                             "or auto = numpy unless --device cuda. Also $DLORD_RUNTIME.")(func)
    return compute_options(func)


def progress(quiet: bool = False, transient: bool = False, say_start: bool = False):
    """Progress on stderr: a rich bar on a terminal; on a redirected stderr (a log, nohup, a batch job), where a bar
    is not drawn, plain lines (`_PlainProgress`: a long task's heartbeat; a short run's log gets errors and warnings
    only); --quiet silences it (without importing rich: ~50 ms of a one-pair run)."""
    if quiet:
        return _Silent()
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    console = Console(stderr=True)
    if not console.is_terminal:
        return _PlainProgress(say_start)
    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=transient,
    )


class _Silent:
    """A disabled progress bar: the calls of rich's Progress that the commands make, doing nothing; its console
    (messages printed above a bar) is rich's, on stderr, made when first used."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def add_task(self, *args, **kwargs) -> int:
        return 0

    def update(self, *args, **kwargs) -> None:
        pass

    def advance(self, *args, **kwargs) -> None:
        pass

    @functools.cached_property
    def console(self):
        from rich.console import Console

        return Console(stderr=True)


PLAIN_EVERY = 30.0  # seconds between the plain progress lines of one task on a redirected stderr


class _PlainProgress(_Silent):
    """Progress as plain lines on stderr, for a log: a task says where it is at most every PLAIN_EVERY s, the first
    time once it has run that long (a quick run says nothing); with `say_start`, also when it starts (a training
    stage). A line: 'dlord: stage 1: 12/150 epochs, loss 0.0123; 6m02s elapsed, ~1h05m left', from the task's
    description, counts, `unit` field and `brief` field (else its `info`)."""

    def __init__(self, say_start: bool = False):
        self.say_start = say_start
        self.tasks: list[dict] = []

    def add_task(self, description: str, total=None, completed=0, **fields) -> int:
        now = time.monotonic()
        self.tasks.append({**fields, "description": description, "total": total, "completed": completed,
                           "first": completed, "started": now, "said": now})
        if self.say_start:
            warn(_plain_line(self.tasks[-1], now))
        return len(self.tasks) - 1

    def update(self, task_id: int, total=None, completed=None, advance=None, **fields) -> None:
        task, now = self.tasks[task_id], time.monotonic()
        if completed is not None and completed < task["completed"]:  # counted again (a second pass): a new rate
            task["first"], task["started"] = completed, now
        task.update(fields, completed=task["completed"] if completed is None else completed)
        task["completed"] += advance or 0
        if total is not None:
            task["total"] = total
        if now - task["said"] >= PLAIN_EVERY:
            task["said"] = now
            warn(_plain_line(task, now))

    @functools.cached_property
    def console(self):
        """Messages printed as the lines are: whole (rich wraps a file's lines at 80 columns), no markup."""
        from rich.console import Console

        return Console(stderr=True, soft_wrap=True, markup=False, highlight=False)


def _plain_line(task: dict, now: float) -> str:
    """'DESCRIPTION: DONE/TOTAL UNIT, INFO; ELAPSED elapsed, ~LEFT left', the time left at the rate since the task
    (re)started: a resumed stage's earlier epochs took no time of this run."""
    done, total, elapsed = task["completed"], task["total"], now - task["started"]
    line = f"{task['description']}: {done:g}" + (f"/{total:g}" if total else "")
    line += f" {task['unit']}" if task.get("unit") else ""
    said = task.get("brief") or task.get("info")
    line += f", {said}" if said else ""
    if elapsed > 0:
        line += f"; {_clock(elapsed)} elapsed"
    if total and done > task["first"] and done < total:
        line += f", ~{_clock(elapsed / (done - task['first']) * (total - done))} left"
    return line


def _clock(seconds: float) -> str:
    """45 s, 6m02s, 1h05m."""
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


def warn(message: str) -> None:
    click.echo(f"dlord: {message}", err=True)


class FiniteFloatRange(click.FloatRange):
    """click.FloatRange that also refuses nan and inf: nan passes its comparisons (then a traceback deep inside, or a
    file with a nan frame rate), and inf passes an open upper end."""

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"expected a finite number, got '{value}'", param, ctx)
        return number


MAX_SAMPLES = 1000  # --samples / sample -n: outputs of one command's one pair (each held until written)
MAX_SMOOTH = 64.0  # --smooth sigma, generator frames (of 256): beyond it every clip is a straight line


class SmoothParam(click.ParamType):
    """--smooth: "auto" (the sigma the model measured for itself when trained) or a sigma from 0 to MAX_SMOOTH."""

    name = "auto|SIGMA"

    def convert(self, value, param, ctx):
        if isinstance(value, float) or value == "auto":
            return value
        try:
            sigma = float(value)
        except ValueError:
            self.fail(f"expected 'auto' or a number >= 0, got '{value}'", param, ctx)
        if not 0 <= sigma <= MAX_SMOOTH:  # (nan too)
            self.fail(f"expected 'auto' or a number from 0 to {MAX_SMOOTH:g}, got '{value}'", param, ctx)
        return sigma


SMOOTH = SmoothParam()


class CountParam(click.ParamType):
    """--workers: "auto" or a whole number >= 1."""

    name = "auto|N"

    def convert(self, value, param, ctx):
        if value == "auto":
            return value
        count = whole_count(value)
        if count is None:
            self.fail(f"expected 'auto' or a whole number >= 1, got '{value}'", param, ctx)
        return count


def whole_count(value) -> int | None:
    """`value` as a whole number >= 1 (an int, or text of one), else None."""
    try:
        count = int(value)
    except (TypeError, ValueError):
        return None
    return count if count >= 1 else None


WORKERS = CountParam()


def _threads(ctx, param, value):
    """--threads checked as it is parsed, one line and exit 1 as `set_threads` says it: the numpy runtime (stylize,
    sample and encode by default) never reads it, so 'abc' or 0 went unsaid."""
    if value == "auto":
        return value
    count = whole_count(value)
    if count is None:
        raise UserError(f"--threads {value!r}: give auto or a positive number")
    return count


# ------------------------------------------------------------------ reading options (every command that reads motion)
def reading_options(func):
    """Add --allow-truncated, --markers, --units and --up; the command gets them as `read_options` (a ReadOptions,
    whose .read(path) reads a file with them)."""
    from dlord.formats.motion import UNIT_TO_METRES

    @functools.wraps(func)
    def wrapper(*args, allow_truncated, markers, units, up, **kwargs):
        from dlord.formats.files.read_options import ReadOptions

        return func(*args, read_options=ReadOptions(allow_truncated, markers, units, up), **kwargs)

    options = [
        click.option("--allow-truncated", is_flag=True,
                     help="Read the frames a C3D / TRC file holds when its header promises more."),
        click.option("--markers", metavar="all|A,B,..", help="C3D: 'all' keeps model outputs (angles, forces ...) "
                                                             "as points too; or the labels to keep, in order."),
        click.option("--units", type=click.Choice(sorted(UNIT_TO_METRES)), help="Units of the input, overriding "
                                                                                "what the file says or dlord guesses."),
        click.option("--up", type=click.Choice(["x", "y", "z"]), help="Up axis of the input, overriding what the "
                                                                       "file says or dlord reads off its body."),
    ]
    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


# ------------------------------------------------------------- --joint-map (the commands that read clips for a model)
def joint_map_option(func):
    """--joint-map FILE of `stylize`, `encode` and `sample`, one option with one meaning (`JointMapUse`)."""
    return click.option("--joint-map", metavar="FILE",
                        help="CSV 'canonical,source' (or JSON) naming your rig's joints, for rigs the automatic "
                             "mapping does not find (models of the canonical humanoid body; used for each clip that "
                             "has those joints).")(func)


class JointMapUse:
    """A --joint-map FILE as a run of many clips uses it: read once, before any work (a bad map stops the run in one
    line naming it); given to each clip it reads; not used, with a word, by a model of one rig's own joints; and
    said in one line where it names no joint of any clip read (the wrong file, another rig's map)."""

    def __init__(self, path: str | None):
        from dlord.formats.body.humanoid import read_joint_map

        self.path = path
        self.names = read_joint_map(path) if path else None
        self.fits: list[bool] = []  # per clip read: whether the map names one of its joints

    def for_model(self, engine) -> None:
        """Drop the map, saying so, for a model that reads clips by its training rig's joint names."""
        if self.names is not None and not engine.canonical:
            warn(f"--joint-map {self.path}: not used: this model reads clips by its training rig's joint names (a "
                 "joint map is for models of the canonical humanoid body)")
            self.names = None

    def prepare(self, engine, motion):
        """`engine.prepare` of one clip read, with the map."""
        from dlord.formats.body.humanoid import names_a_joint

        if self.names is not None:
            self.fits.append(names_a_joint(motion, self.names))
        return engine.prepare(motion, self.names)

    def say_if_unused(self) -> None:
        """One line where the map named no joint of any clip read (a map may be meant for one rig of several:
        silent where one fits)."""
        from dlord.formats.body.humanoid import names_no_joint

        if self.fits and not any(self.fits):
            clips_read = "the clip" if len(self.fits) == 1 else f"any of the {len(self.fits)} clips"
            warn(f"--joint-map {self.path} {names_no_joint(self.names, clips_read)}: not used")


def compute_options(func):
    """--device and --threads for a command that runs a model; resolve them with
    dlord.models.device.resolve_device / set_threads inside the command (torch stays unimported for --help)."""
    func = click.option("--threads", callback=_threads, default="auto", show_default=True, metavar="auto|N",
                        help="CPU threads for torch. auto: OMP_NUM_THREADS when set, else 1 on machines of 2 cores "
                             "or fewer (`train`: both cores for each epoch after one in which nothing else ran) or "
                             "when the load average says other work holds the cores, else the free cores "
                             "(benchmarks/bench_threads.py).")(func)
    return click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True,
                        help="auto = CUDA when present, else CPU.")(func)
