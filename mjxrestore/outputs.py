"""Where a command writes: one policy for every command, checked before any loading or compiling.

- The kind of an output follows from its name; an unknown extension is an error listing the
  supported ones (an npz written under `x.fbx` is worse than no file).
- Writing over an input is refused, whatever the flags.
- Writing over an existing output needs `force` (`--force`); an output folder that is not empty
  needs `force`, or `skip_existing` where a command can go on with an earlier run.
- Every output folder is created and checked writable (a file is made and removed there) before
  the command loads, traces or compiles anything, so minutes of adaptation are never lost to a
  bad `--out`. Folders made by these checks that are still empty when a command fails are
  removed again (`remove_created`).

The writers themselves write through a temporary file in the target folder and a rename
(`atomic_savez`, `atomic_write_text`, here), so a failure or an abort leaves no half-written file.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

CLIP_KINDS = {".amass.npz": "amass", ".npz": "clip", ".bvh": "bvh"}
VIDEO_KINDS = {".mp4": "mp4", ".gif": "gif"}
PLOT_KINDS = {".png": "png"}
JSON_KINDS = {".json": "json"}
POLICY_KINDS = {".msgpack": "policy"}

_created: list[pathlib.Path] = []  # folders the checks made, for `remove_created`


class OutputError(ValueError):
    """An output that must not be written. The message names the path, what is wrong and the
    flag or change that allows it."""


def kind_of(path: str | os.PathLike, kinds: Mapping[str, str], what: str = "output") -> str:
    """The kind of `path` by its extension (the longest match of `kinds`, case-insensitive);
    an unknown one is an error listing the supported extensions."""
    name = os.fspath(path).lower()
    for ext in sorted(kinds, key=len, reverse=True):
        if name.endswith(ext):
            return kinds[ext]
    got = pathlib.Path(name).suffix or "none"
    raise OutputError(f"{path}: unknown {what} extension '{got}'; supported: "
                      f"{', '.join(kinds)}")


def _same(a: pathlib.Path, b: pathlib.Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _make_folder(folder: pathlib.Path) -> None:
    """Create `folder` (and its parents, each remembered for `remove_created`) and check that a
    file can be written there."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        raise OutputError(f"{p}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{folder}: exists and is not a folder") from None
    except OSError as e:
        raise OutputError(f"{folder}: cannot create the folder ({e.strerror or e})") from None
    _created.extend(reversed(missing))
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-check-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"{folder}: cannot write there ({e.strerror or e})") from None


def check_file(path: str | os.PathLike, inputs: Iterable = (), force: bool = False,
               kinds: Mapping[str, str] | None = None, what: str = "output") -> pathlib.Path:
    """An output file, checked before any work: its extension (one of `kinds`, when given), not
    one of `inputs`, not an existing file unless `force`, never a folder; its folder is created
    and checked writable."""
    p = pathlib.Path(path)
    for i in inputs:
        if i is not None and _same(p, pathlib.Path(i)):
            raise OutputError(f"{p}: is an input of this command; write the {what} to another "
                              f"name")
    if p.is_dir():
        raise OutputError(f"{p}: is a folder; the {what} must be a file name")
    if kinds is not None:
        kind_of(p, kinds, what)
    if p.exists() and not force:
        raise OutputError(f"{p}: exists; pass --force to replace it")
    _make_folder(p.parent if str(p.parent) else pathlib.Path("."))
    return p


def check_folder(path: str | os.PathLike, inputs: Iterable = (), force: bool = False,
                 skip_existing: bool | None = None, writes: Iterable[str] = (),
                 what: str = "output folder") -> pathlib.Path:
    """An output folder, checked before any work: not an existing file, not one of `inputs` and
    holding none of them among the files it `writes`; if it is not empty, `force` (write into
    it, files of the same names replaced) or `skip_existing` (go on with an earlier run; None:
    the command has no such flag) is needed. Created and checked writable."""
    p = pathlib.Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{p}: exists and is not a folder; the {what} (--out) must be a "
                          f"folder")
    writes = list(writes)
    for i in inputs:
        if i is None:
            continue
        i = pathlib.Path(i)
        if _same(p, i) or any(_same(p / w, i) for w in writes):
            raise OutputError(f"{i}: is an input of this command and would be written over in "
                              f"{p}; choose another --out")
    if p.is_dir() and not (force or skip_existing):
        entries = sorted(e.name for e in p.iterdir())
        if entries:
            shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            flags = "--force to write into it (files of the same names are replaced)"
            if skip_existing is not None:
                flags += " or --skip-existing to go on with the earlier run"
            n = f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'}"
            raise OutputError(f"{p}: not empty ({n}: {shown}); pass {flags}, or choose another "
                              f"--out")
    _make_folder(p)
    return p


def remove_created() -> None:
    """Remove the folders the checks created that are still empty (a command that failed
    leaves no empty output folder behind)."""
    while _created:
        p = _created.pop()
        try:
            p.rmdir()
        except OSError:  # not empty (the command wrote there) or gone: it stays as it is
            continue


def forget_created() -> None:
    """Start a new command: the folders earlier checks made are no longer its to remove."""
    _created.clear()


def claim_run_dir(run_dir, resume: bool, force: bool, files: Callable[[pathlib.Path], list],
                  key: str = "train.resume") -> None:
    """A trainer's run folder, before anything compiles: one that holds a run (`files(run_dir)`
    lists its files) is refused unless `resume` (`key`=true: go on with it) or `force` (those
    files are deleted first); else a new run would append to the old logs, overwrite its
    config and then fail on its checkpoints."""
    old = files(pathlib.Path(run_dir))
    if not old or resume:
        return
    if not force:
        names = ", ".join(p.name for p in old[:4]) + (", ..." if len(old) > 4 else "")
        raise OutputError(f"{run_dir}: holds a run ({names}); pass {key}=true to go on with "
                         f"it, --force to replace it (its checkpoints, logs and exports are "
                         f"deleted), or choose another run folder")
    for p in old:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


def _publish(tmp: str, path: str) -> None:
    """Give a finished temporary file the mode a plainly created file would have (mkstemp makes
    it 0600, owner only, whatever the umask) and rename it over `path`."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    os.replace(tmp, path)


def _atomic_write(path: str, write, mode: str, suffix: str = "") -> None:
    """`write(file)` into a temporary file in the target folder, then renamed over `path`: a
    reader never sees a half-written file, and a failed write leaves none behind."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
        _publish(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_savez(path: str, arrays: Mapping[str, Any], compressed: bool = False) -> None:
    """np.savez (np.savez_compressed with `compressed`: e.g. masks, ~20x smaller), atomically."""
    _atomic_write(path, lambda f: (np.savez_compressed if compressed else np.savez)(f, **arrays),
                  "wb", ".npz")


def atomic_write_text(path: str, text: str) -> None:
    """`text` to `path`, atomically."""
    _atomic_write(path, lambda f: f.write(text), "w")


def atomic_write_bytes(path: str, blob: bytes) -> None:
    """`blob` to `path`, atomically (a policy export, a discriminator)."""
    _atomic_write(path, lambda f: f.write(blob), "wb")
