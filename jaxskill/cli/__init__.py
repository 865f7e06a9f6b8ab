"""The ``jaxskill`` command.

Subcommands:
    pipeline     Zhang et al. 2025 end to end on the built-in synthetic human: identification, sEMG map, band
                 demonstration, DMP, MJX reproduction (10 lb) and generalization (20 lb: original, doubled,
                 tuned stiffness); writes report.md, results.json and the figures
    simulate     write a synthetic perturbation recording (.npz or .csv, and a ROS 2 bag with --bag) of the
                 built-in or a sampled human
    identify     identify per-axis endpoint impedance from a recording (jaxskill .npz/.csv, ROS bag, C3D, CSV
                 export); writes per-window and per-axis CSV tables, plots and the import report
    fit-dmp      fit a DMP to a trajectory (.csv/.npz, a ROS bag, C3D); writes .npz and the reproduction plot
    tune         tune the elastic-band stiffness profile for a heavier band by gradient through MJX
    train-pinn   train a TCN-PINN or TCN-MLP impedance estimator (Srivastava 2025) on windows; writes an orbax estimator
    experiments  run the experiments/*.py scripts and collect a summary table of their results.json
    bench        run the benchmarks/*.py scripts

Run `jaxskill COMMAND --help` for a command's options.
"""

from __future__ import annotations

import re
import sys

from ..platform import use_fast_cpu_flags
from .parser import build_parser as build_parser

__all__ = ["main", "build_parser"]


_SHARDED = {"pipeline", "tune"}  # batched MJX rollouts: one XLA:CPU device per core
_NETWORKS_ONLY = {"train-pinn"}  # no MJX: XLA's fusion emitters stay on (faster for the TCN)

# What a user can cause: the library raises these with a message naming the file or option. Anything else
# (AttributeError, KeyError, IndexError, a TypeError of Python's own) is a bug and keeps its traceback.
_USER_ERRORS = (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError, FileExistsError,
                PermissionError, MemoryError)
# The library's TypeErrors name what is wrong first ("path: ..." or "name must ..."); Python's own ("unsupported
# operand type(s) for +: ...", "'NoneType' object is not subscriptable") and beartype's do not: those are bugs.
_NAMED_TYPE_ERROR = re.compile(r"^(\S+: |[A-Za-z_][\w.\[\]'\"]* must )")


def _message(err: BaseException) -> str:
    """One line: the library's message, or for an OS error ``<file>: <what happened>``."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        text = f"{err.filename}: {err.strerror}"
    elif isinstance(err, MemoryError):
        text = f"out of memory{': ' + str(err) if str(err) else ''}; use smaller sizes"
    else:
        text = str(err) or type(err).__name__
    return " ".join(text.split())


def main(argv=None) -> int:
    """Run one command; a user's mistake ends in one line ``error: ...`` and exit code 2, Ctrl-C in 130."""
    try:
        args = build_parser().parse_args(argv)
        use_fast_cpu_flags(host_devices=-1 if args.command in _SHARDED else None,
                           mjx=args.command not in _NETWORKS_ONLY)
        from .common import _check_outputs

        _check_outputs(args)
        return args.func(args)
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C); nothing more was written", file=sys.stderr)
        return 130
    except TypeError as err:
        if not _NAMED_TYPE_ERROR.match(str(err)):
            raise
        print(f"error: {_message(err)}", file=sys.stderr)
        return 2
    except _USER_ERRORS as err:
        print(f"error: {_message(err)}", file=sys.stderr)
        return 2
