"""What every ``imusim`` command shares: the one-paragraph errors, the command classes, the
group, the dataset opener and the plot checks.

Heavy modules are imported inside the commands: ``imusim --help`` and a bad flag answer at once,
and ``imusim generate`` pays only for what it uses.  Every expected failure (a bad profile, an
existing output, a bad flag) is one paragraph on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import json
import math
import os
import sys

import click

EXIT_USAGE = 2
#: Relative spread of the sampling interval that still counts as uniform for the Allan
#: deviation: the rounding of t = k / rate is below 2.2e-16 * k, i.e. 2.2e-8 of the interval for
#: the longest run imusim writes (1e8 epochs), while a real timing jitter or a gap is far above.
UNIFORM_STEP_TOLERANCE = 1e-6


def _json(obj) -> str:
    """Strict JSON: a NaN or infinity (an undefined estimate) is written as null."""

    def clean(x):
        if hasattr(x, "item") and not isinstance(x, (list, tuple, dict)):
            x = x.item()  # a numpy scalar
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(obj), allow_nan=False)


def _fail(message: str) -> None:
    click.echo(f"error: {message}", err=True)
    sys.exit(EXIT_USAGE)


def _fail_flag(flag: str, message: str) -> None:
    """``error: <command> <flag>: <message>``, as click's own usage errors read here."""
    ctx = click.get_current_context(silent=True)
    command = ctx.info_name if ctx is not None and ctx.parent is not None else "imusim"
    _fail(f"{command} {flag}: {message}")


# --------------------------------------------------------------------------------------------
# Usage errors: click's own checks (a flag that is not a number, an unknown flag, a missing
# one) speak the project's one paragraph too, instead of click's Usage / Try / Error block.


class _UsageLine(click.UsageError):
    """A usage error already worded as the one-line paragraph; exit status 2."""

    def show(self, file=None) -> None:
        click.echo(f"error: {self.message}", err=True)


def _expects(param: click.Parameter) -> str:
    """What a parameter accepts, in words."""
    kind = param.type
    if isinstance(kind, click.Choice):
        return "one of " + ", ".join(str(c) for c in kind.choices)
    if isinstance(kind, click.types.IntParamType):
        return "an integer"
    if isinstance(kind, click.types.FloatParamType):
        return "a number"
    if isinstance(kind, click.Path):
        return "a path"
    return kind.name


def _param_name(param: click.Parameter) -> str:
    if isinstance(param, click.Option):
        return max(param.opts, key=len)
    return (param.metavar or param.name or "argument").upper()


def _usage_line(exc: click.UsageError, command: str) -> str:
    """``"<command> <flag>: <what is wrong> (expected <what>: <help>)"`` for a usage error.

    ``command`` names the command being parsed when the error carries no context of its own.
    """
    ctx = exc.ctx
    if ctx is not None:
        command = "imusim" if ctx.parent is None else str(ctx.info_name)
    text = " ".join(exc.message.split()).rstrip(".")
    if isinstance(exc, click.NoSuchOption):
        options = []
        if ctx is not None:
            options = [
                max(p.opts, key=len) for p in ctx.command.params if isinstance(p, click.Option)
            ]
        hint = f"did you mean {' or '.join(exc.possibilities)}? " if exc.possibilities else ""
        helpcmd = "imusim --help" if command == "imusim" else f"imusim {command} --help"
        return (
            f"{command} {exc.option_name}: no such option; {hint}the options of {command} are "
            f"{', '.join(options)} ({helpcmd})"
        )
    if isinstance(exc, click.BadOptionUsage):
        return f"{command} {exc.option_name}: {text[:1].lower()}{text[1:]}"
    param = getattr(exc, "param", None)
    if isinstance(exc, click.MissingParameter) and param is not None:
        helptext = getattr(param, "help", None)
        what = f" ({' '.join(helptext.split()).rstrip('.')})" if helptext else ""
        return f"{command} {_param_name(param)}: required, and not given{what}"
    if isinstance(exc, click.BadParameter) and param is not None:
        helptext = getattr(param, "help", None)
        helptext = f": {' '.join(helptext.split()).rstrip('.')}" if helptext else ""
        return f"{command} {_param_name(param)}: {text} (expected {_expects(param)}{helptext})"
    if ctx is not None and isinstance(ctx.command, click.Group) and "No such command" in text:
        from ..core.messages import with_choices

        name = text.split("'")[1] if text.count("'") >= 2 else ""
        commands = ctx.command.list_commands(ctx)
        return "imusim " + with_choices(f"{name}: no such command", name, commands, "commands")
    return f"{command}: {text[:1].lower()}{text[1:]}"


def _one_line(exc: click.UsageError, command: str) -> click.UsageError:
    if isinstance(exc, (_UsageLine, click.exceptions.NoArgsIsHelpError)):
        return exc  # already worded, or "imusim" alone: its help is the answer
    return _UsageLine(_usage_line(exc, command), exc.ctx)


class _Command(click.Command):
    """A command whose usage errors (its flags, parsed here) are one line."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as exc:
            raise _one_line(exc, str(info_name or self.name)) from None


class _Group(click.Group):
    """The command group: every usage error, of the group or of a command, is one line."""

    command_class = _Command

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as exc:
            raise _one_line(exc, "imusim") from None

    def invoke(self, ctx):
        # The command is resolved here (an unknown one is a usage error), then run.
        try:
            return super().invoke(ctx)
        except click.UsageError as exc:
            raise _one_line(exc, "imusim") from None


class _NonEmptyPath(click.Path):
    """A path that may not be empty ("" is the working directory to the file system).

    Whether it is a file or a folder is left to the command, which says so in its own words.
    """

    def convert(self, value, param, ctx):
        if isinstance(value, str) and value == "":
            self.fail("the path is empty", param, ctx)
        return super().convert(value, param, ctx)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="imusim")
def main():
    """imusim: inertial-navigation test data you can trust."""
    from ..core.interrupt import handle_signals

    handle_signals()  # SIGINT/SIGTERM/SIGHUP: clean up, one line, exit 128 + signum


class _NoProgress:
    """What :func:`progress` gives when no bar is shown: every call does nothing."""

    def __call__(self, n=1) -> None:
        pass

    def close(self) -> None:
        pass


class _Bar:
    def __init__(self, bar) -> None:
        self._bar = bar

    def __call__(self, n=1) -> None:
        self._bar.update(n)

    def close(self) -> None:
        self._bar.close()


def progress(total, desc, unit="it", quiet=False):
    """A progress callback ``update(n=1)`` with ``close()``: a tqdm bar on stderr, or a no-op.

    The bar is shown only when stderr is a terminal, tqdm is installed and neither ``--quiet``
    nor ``--json`` asked for silence (``quiet``), so that logs, pipes and the JSON of scripts
    never carry it; it is cleared when closed (``leave=False``), as the export's bar is
    (:class:`imusim.formats.progress.Progress`).  tqdm because it is already what the export
    draws, computes the rate and the time left, redraws at a bounded rate whatever the calls'
    frequency and degrades on narrow terminals.
    """
    if quiet or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return _NoProgress()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoProgress()
    # No monitor thread: a run forks its truth-window workers only from a single-threaded
    # process (imusim.windows), and the bar is updated often enough not to need one.
    tqdm.monitor_interval = 0
    return _Bar(tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr))


def _open_dataset(dataset, names, require=None):
    """The manifest and the named tables (column -> array) of a checked dataset, or exit 2.

    Every command that reads a dataset goes through :func:`imusim.dataset.check.check_dataset`
    first: a damaged or changed dataset is refused, naming the file and the reason, before any
    number is computed from it.
    """
    from ..dataset.arrays import read_table
    from ..dataset.check import DatasetError, check_dataset

    try:
        manifest = check_dataset(dataset, require=names if require is None else require)
        return manifest, {name: read_table(dataset, name) for name in names}
    except DatasetError as exc:
        _fail(str(exc))
    except (OSError, ValueError) as exc:  # changed between the check and the read
        _fail(f"{dataset}: cannot read the dataset: {exc}")


def _check_plot_path(plot_path):
    """Refuse a --plot that cannot be honoured (no matplotlib, a file that cannot be written or
    whose extension matplotlib does not know), before any computation."""
    if plot_path is None:
        return
    from pathlib import Path

    path = Path(plot_path)
    if path.is_dir():
        _fail_flag("--plot", f"{plot_path} is a folder; give a file such as allan.png")
    parent = path.resolve().parent
    if not parent.is_dir():
        _fail_flag("--plot", f"folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        _fail_flag("--plot", f"folder {parent} is not writable")
    formats = _plot_formats()
    if formats is None:
        _fail_flag(
            "--plot",
            f"saving {plot_path} needs matplotlib, which is not installed; install the plot "
            "extra with pip install 'imusim[plot]', or leave out --plot",
        )
    suffix = path.suffix.lower().removeprefix(".")
    if suffix not in formats:
        got = f"'.{suffix}'" if suffix else "no extension"
        _fail_flag(
            "--plot",
            f"{plot_path} has {got}; the file's extension chooses the format, one of "
            f"{', '.join(sorted(formats))}",
        )


def _plot_formats():
    """The file extensions matplotlib can save to, or None when it is not installed."""
    try:
        from matplotlib.backend_bases import FigureCanvasBase
    except ImportError:
        return None
    return set(FigureCanvasBase.get_supported_filetypes())


def _save_figure(fig, plot_path):
    try:
        fig.savefig(plot_path, dpi=100)
    except (OSError, ValueError, RuntimeError) as exc:
        _fail_flag("--plot", f"cannot save {plot_path}: {exc}")


def _read_stdin_profile():
    """The profile on standard input, read within the size limit (its name: ``stdin``)."""
    from ..profile.read import MAX_PROFILE_BYTES, ProfileError, profile_from_text

    data = sys.stdin.buffer.read(MAX_PROFILE_BYTES + 1)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProfileError(
            "<stdin>", "", f"not UTF-8 text (byte {exc.start} cannot be decoded)"
        ) from None
    return profile_from_text(text, source="<stdin>", default_name="stdin")


def _profile_argument(profile_path):
    """The profile of ``--profile``: a file, a shipped profile's name, or ``-`` (stdin).

    Returns the validated profile and its source (for messages and the manifest).
    """
    if profile_path == "-":
        profile = _read_stdin_profile()
        return profile, profile.source
    from ..pipeline import resolve

    return resolve(profile_path)
