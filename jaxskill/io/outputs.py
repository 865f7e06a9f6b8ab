"""Where a command may write: the one rule every ``jaxskill`` command follows for its outputs.

Nothing the program did not create is ever replaced. :func:`check_output` refuses an output path that is (or
holds) one of the inputs, an existing path that is not recognisably jaxskill's own earlier output of the same
kind, and even an own earlier output unless the user passed ``--force``. The folders jaxskill writes (identify's
tables, bags, run folders) carry a :data:`MARKER` file naming their kind, which is how an earlier output is
recognised; a single file is recognised by loading as its kind (a recording, a DMP).

Multi-file outputs are built in a temporary sibling (:func:`staged_dir`, :func:`staged_files`) and renamed into
place, so an interrupted write leaves the old output whole, or no output, never a mix. The temporaries are named
``.jaxskill-tmp-<name>.<pid>.<random>`` and removed in ``finally``; a SIGKILL cannot run ``finally``, so the next
write of the same output removes those whose process is gone (restoring an old output that was set aside but not
yet replaced).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

__all__ = ["OutputExistsError", "MARKER", "TMP_PREFIX", "check_output", "is_own_dir", "staged_dir", "staged_files",
           "write_marker", "clean_stale"]

MARKER = ".jaxskill-output.json"


class OutputExistsError(FileExistsError, ValueError):
    """An output path that exists and may not be replaced (a FileExistsError, and a ValueError so that every
    caller that turns a user's mistake into one line of error catches it)."""

TMP_PREFIX = ".jaxskill-tmp-"


def _same(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name the same file or folder (through symlinks, ``..`` or hard links)."""
    try:
        if a.exists() and b.exists() and os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _inside(inner: Path, outer: Path) -> bool:
    return outer.resolve() in inner.resolve().parents


def is_own_dir(path: str | os.PathLike, kind: str) -> bool:
    """``path`` is a folder that jaxskill wrote as a ``kind`` output (its :data:`MARKER` says so)."""
    marker = Path(path) / MARKER
    try:
        meta = json.loads(marker.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("kind") == kind


def write_marker(folder: str | os.PathLike, kind: str) -> None:
    """Mark ``folder`` as jaxskill's own ``kind`` output (what :func:`is_own_dir` recognises)."""
    (Path(folder) / MARKER).write_text(json.dumps({"format": "jaxskill.output/1", "kind": kind}))


def check_output(out: str | os.PathLike, *, kind: str, inputs: Sequence[str | os.PathLike | None] = (),
                 force: bool = False, own: Callable[[Path], bool] | None = None,
                 members: Sequence[str | os.PathLike] = (), what: str = "output") -> Path:
    """Refuse ``out`` (and each of the extra files ``members`` written with it) unless writing there destroys
    nothing of the user's; return ``out``.

    Args:
        out: the output path (a file or a folder).
        kind: what the command writes there (e.g. ``"identify"``, ``"rosbag"``); folders are recognised by
            their marker of this kind.
        inputs: the command's input paths: an output equal to one (or a folder holding one) is refused.
        force: the user passed ``--force``: an own earlier output of the same kind may be replaced.
        own: for a single-file output, whether an existing file is an own earlier one (it loads as ``kind``);
            default: a folder with this kind's marker.
        members: the other files of a multi-file output (a CSV recording's side files, a model's plot), each
            checked the same way.
        what: the option or argument naming ``out``, for the message.

    Raises:
        ValueError: ``out`` is an input, holds one, or is the working folder (or a folder above it).
        OutputExistsError: ``out`` exists and is not an own earlier output of this kind, or is one but not
            ``force``.
    """
    out = Path(out)
    clean_stale(out)  # a killed earlier write: its old output put back first, so the decision sees it
    recognise = own or (lambda p: p.is_dir() and is_own_dir(p, kind))
    for path in [out, *map(Path, members)]:
        for src in (Path(s) for s in inputs if s is not None):
            if _same(path, src):
                raise ValueError(f"{path}: {what} is the input {src}; choose another output path.")
            if path.is_dir() and _inside(src, path):
                raise ValueError(f"{path}: {what} holds the input {src}; choose another output path.")
        cwd = Path.cwd()
        if path.resolve() == cwd.resolve() or _inside(cwd, path):
            raise ValueError(f"{path}: {what} is the working folder (or holds it); name a new folder.")
        if not (path.exists() or path.is_symlink()):
            continue
        if path.is_dir() and not path.is_symlink() and not any(path.iterdir()):
            continue  # an empty folder: replacing it loses nothing
        if not recognise(out):  # a member belongs to the set only where the set's main path is own
            raise OutputExistsError(f"{path}: exists and is not an earlier jaxskill {kind} output; refusing to "
                                  f"replace it (choose another {what} path).")
        if not force:
            raise OutputExistsError(f"{path}: exists (an earlier jaxskill {kind} output); pass --force to replace "
                                  f"it, or choose another {what} path.")
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def clean_stale(out: str | os.PathLike) -> None:
    """Remove the temporaries an interrupted (killed) earlier write of ``out`` left beside it. An old output that
    write had set aside (``old``) but not yet replaced is put back first."""
    out = Path(out)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        return
    prefix = f"{TMP_PREFIX}{out.name}."
    for tmp in parent.iterdir():
        rest = tmp.name[len(prefix):] if tmp.name.startswith(prefix) else ""
        pid = rest.split(".")[0]
        if not pid.isdigit() or _alive(int(pid)) and int(pid) != os.getpid():
            continue
        if tmp.is_file() or tmp.is_symlink():  # an atomic_write's temporary file
            tmp.unlink(missing_ok=True)
            continue
        old = tmp / "old"
        if old.exists() and not out.exists():
            os.rename(old, out)
        shutil.rmtree(tmp, ignore_errors=True)


def _holder(out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(out)
    return Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{out.name}.{os.getpid()}.", dir=out.parent))


@contextlib.contextmanager
def staged_dir(out: str | os.PathLike, kind: str, *, create: bool = True) -> Iterator[Path]:
    """Build the folder ``out`` in a temporary sibling (yielded; ``create=False`` yields a path that does not
    exist yet, for writers that make it themselves) and, when the block ends without error, mark it as a
    ``kind`` output and rename it into place. An existing ``out`` (which :func:`check_output` let through) is
    first moved aside and deleted only once the new one is in place. Call :func:`check_output` first."""
    out = Path(out)
    holder = _holder(out)
    (holder / "new").mkdir()
    new = holder / "new" / out.name  # out's own name: a bag writer names its files after the folder
    try:
        if create:
            new.mkdir()
        yield new
        write_marker(new, kind)
        if out.exists() or out.is_symlink():
            os.rename(out, holder / "old")
        os.rename(new, out)
    finally:
        shutil.rmtree(holder, ignore_errors=True)


@contextlib.contextmanager
def staged_files(paths: Sequence[str | os.PathLike], *, remove: Sequence[str | os.PathLike] = ()
                 ) -> Iterator[list[Path]]:
    """Temporary paths (yielded, one per entry of ``paths``, all in one temporary sibling folder) to write a set
    of files that go together; when the block ends without error each is renamed over its path, in the order
    given (so the one renamed last, e.g. a manifest of the others' hashes, completes the set), then the files of
    ``remove`` (an old set's members the new one lacks) are deleted. The files must share one folder."""
    paths = [Path(p) for p in paths]
    holder = _holder(paths[-1])
    tmps = [holder / p.name for p in paths]
    try:
        yield tmps
        for tmp, path in zip(tmps, paths):
            os.replace(tmp, path)
        for p in map(Path, remove):
            if p not in paths and p.exists():
                p.unlink()
    finally:
        shutil.rmtree(holder, ignore_errors=True)
