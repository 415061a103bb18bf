"""The outputs of the ``jelly-sim`` commands: checked before any work starts, written under a
partial name beside the final one and renamed into place when complete.

:func:`check_outputs` is the one guard every subcommand calls for its output paths: it refuses
(with a one-line :class:`OutputError`) an existing file without ``--overwrite``, a path that is
a folder, an output equal to an input or to another output, and a folder that cannot be
written (probed by creating a file, which also catches read-only mounts). :func:`staged` then
writes each output as ``<stem>.partial<suffix>`` (the suffix kept, so that the writers that
choose a format by it still do) and renames it when the work succeeds; a file already at the
final path is untouched until then. On failure the partial files are removed, or kept (a run
interrupted keeps the frames written so far) when asked; a failure on a full disk (netCDF4
says "NetCDF: HDF error") is raised as ENOSPC naming the file.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

OVERWRITE_HELP = "replace existing output files"
#: Free space [bytes] below which a failed write is taken for a full disk (and a writer's
#: block must leave free: HDF5's metadata and chunk overhead).
SPACE_MARGIN = 1 << 20


class OutputError(ValueError):
    """An output path that cannot be used: names the path and why."""


def free_bytes(folder: Path) -> int:
    """Free space [bytes] of the file system holding ``folder``."""
    return shutil.disk_usage(folder).free


def no_space(path: str | Path) -> OSError:
    """The error a writer raises when the disk is full, naming the file."""
    return OSError(errno.ENOSPC, "no space left", str(path))


def describe_os_error(err: OSError) -> str:
    """One line for an OSError of writing an output: the full disk named as such."""
    where = err.filename or "the output"
    if err.errno == errno.ENOSPC:
        return f"no space left on {where}"
    return f"{where}: {err.strerror or err}"


def partial_path(path: Path) -> Path:
    """Where ``path`` is written until complete: ``<stem>.partial<suffix>`` beside it."""
    return path.with_name(f"{path.stem}.partial{path.suffix}")


def _same(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _existing_folder(path: Path) -> Path:
    """The nearest existing ancestor of ``path`` (its folder, or the folder it will be made
    in)."""
    folder = path.absolute().parent
    while not folder.exists():
        folder = folder.parent
    return folder


def _check_writable(folder: Path, what: str) -> None:
    if not folder.is_dir():
        raise OutputError(f"{what}: {folder} is not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".jelly-write-test-"):
            pass
    except OSError as err:
        raise OutputError(f"{what}: cannot write in the folder {folder} "
                          f"({err.strerror or err})") from err


def check_outputs(outputs: Mapping[str, str | Path | None],
                  inputs: Mapping[str, str | Path | None] | None = None,
                  overwrite: bool = False, folders: Iterable[str] = ()) -> dict[str, Path]:
    """Check the outputs of a command before it starts; return them as paths (None dropped).

    Args:
        outputs: option name (``--out``, ``--png`` ...) -> path, or None if not asked for.
        inputs: what the command reads (``config``, ``run file`` ...) -> path, or None.
        overwrite: existing files may be replaced (``--overwrite``).
        folders: the option names among ``outputs`` that are output folders (their files
            are checked by the command that names them); a folder may exist.

    Raises:
        OutputError: one line naming the option, the path and the reason.
    """
    folders = set(folders)
    given = {name: Path(p) for name, p in outputs.items() if p not in (None, "")}
    read = {name: Path(p) for name, p in (inputs or {}).items() if p not in (None, "")}
    for name, path in given.items():
        what = f"{name} {path}"
        if name in folders:
            if path.exists() and not path.is_dir():
                raise OutputError(f"{what} is a file, not a folder")
        elif path.is_dir():
            raise OutputError(f"{what} is a folder; give a file name")
        elif path.exists() and not overwrite:
            raise OutputError(f"{what} exists; pass --overwrite to replace it")
        for input_name, input_path in read.items():
            if _same(path, input_path):
                raise OutputError(f"{what} is the input {input_name}; choose another output")
        for other, other_path in given.items():
            if other < name and _same(path, other_path):
                raise OutputError(f"{what} is also {other}; give two paths")
        _check_writable(path if path.is_dir() else _existing_folder(path), what)
    return given


@contextmanager
def staged(outputs: Mapping[str, Path | None], keep_partial: bool = False
           ) -> Iterator[dict[str, Path | None]]:
    """Yield a partial path for each output (None stays None); rename them into place when
    the block ends without an error, else remove them (or keep them, ``keep_partial``)."""
    partial = {name: None if path is None else partial_path(path)
               for name, path in outputs.items()}
    for path in partial.values():
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
    try:
        yield partial
    except BaseException as err:
        if not keep_partial:
            for path in partial.values():
                if path is not None:
                    path.unlink(missing_ok=True)
        written = [path for path in partial.values() if path is not None]
        if (isinstance(err, (OSError, RuntimeError)) and written
                and getattr(err, "errno", None) != errno.ENOSPC
                and free_bytes(written[0].parent) < SPACE_MARGIN):
            raise no_space(written[0]) from err
        raise
    for name, path in partial.items():
        if path is not None and path.exists():
            os.replace(path, outputs[name])


@contextmanager
def staged_folder(out: Path, command: str, overwrite: bool = False) -> Iterator[Path]:
    """A fresh folder ``out/.partial-<command>`` to write a command's pictures into, whose
    names are known only once drawn; when the block ends without an error its files move
    into ``out``. An existing file there is replaced only with ``overwrite``: otherwise
    :class:`OutputError` names it, and the new files stay in the staging folder (nothing
    drawn is lost, nothing there is replaced). On an error the staging folder is removed."""
    staging = Path(out) / f".partial-{command}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    made = sorted(p for p in staging.rglob("*") if p.is_file())
    clash = [Path(out) / p.relative_to(staging) for p in made
             if (Path(out) / p.relative_to(staging)).exists()]
    if clash and not overwrite:
        more = f" and {len(clash) - 1} more" if len(clash) > 1 else ""
        raise OutputError(f"{clash[0]}{more} exist: pass --overwrite to replace them (the new "
                          f"pictures are kept in {staging})")
    for p in made:
        target = Path(out) / p.relative_to(staging)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(p, target)
    shutil.rmtree(staging, ignore_errors=True)
