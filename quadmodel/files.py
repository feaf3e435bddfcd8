"""Safe output: every file the package writes is written whole or not at all, JSON is strict,
and a folder is emptied only of what the package itself wrote there.

Why atomic: streaming into the target (``open(path, "w")``) truncates the user's previous
file first, so a write that fails halfway (a full disk, a file-size limit, an interrupt)
leaves neither the old file nor the new one. Here the bytes go to a temporary file in the
target's own folder (same file system, so the rename is atomic), which is flushed, synced
and then renamed over the target with `os.replace`. A target that exists and is not a
regular file (``/dev/stdout``, ``/dev/full``, a pipe) cannot be replaced and is written
directly: replacing a device node by a file would be worse than any error.

Why strict JSON: ``json.dumps`` writes ``NaN`` and ``Infinity`` by default, which no strict
JSON parser (JavaScript, jq, Go, Rust) accepts; here non-finite floats become ``null``
(an order-1 fit has no natural frequency, an undetermined parameter an infinite standard
error) and the encoder runs with ``allow_nan=False`` so nothing slips through.

`OwnedFolder` keeps a manifest (``.quadmodel-manifest``) of the files the package wrote into
a folder; `OwnedFolder.clear` deletes those and nothing else, and a non-empty folder without
a manifest is refused by name instead of being emptied.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import stat
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from quadmodel.errors import QuadmodelError

__all__ = ["MANIFEST", "OutputError", "json_safe", "dumps_json", "check_output",
           "check_figure_path", "atomic_path", "write_bytes", "write_text", "write_json",
           "save_figure", "OwnedFolder", "describe_os_error"]

MANIFEST = ".quadmodel-manifest"


class OutputError(QuadmodelError):
    """An output path that cannot be written safely (a folder, a missing folder, a folder
    holding files the package did not write, an unknown image type)."""


# --------------------------------------------------------------------------------- JSON


def json_safe(value):
    """`value` with NaN and infinite floats as ``None``, numpy scalars and arrays as Python
    numbers and lists, complex numbers as ``{"re": .., "im": ..}`` and tuples as lists."""
    if isinstance(value, dict):
        return {str(k) if not isinstance(k, str) else k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and type(value).__module__ == "numpy":
        return json_safe(value.tolist())  # numpy scalar or array
    if isinstance(value, complex):
        return {"re": json_safe(value.real), "im": json_safe(value.imag)}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps_json(value, indent: int | None = 2) -> str:
    """Strict JSON text of `value` (see `json_safe`); never ``NaN`` or ``Infinity``."""
    return json.dumps(json_safe(value), indent=indent, ensure_ascii=False, allow_nan=False)


# ------------------------------------------------------------------------- checking paths


def _is_special(path: Path) -> bool:
    """An existing target that is not a regular file nor a folder (device, pipe, socket)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def check_output(path: str | os.PathLike, what: str = "output file", probe: bool = False
                 ) -> Path:
    """`path` as a `Path` if a file can be written there, else `OutputError` naming it:
    a folder, a missing parent folder or a parent that is a file; with `probe`, also a
    folder where no file can be created (read-only, no permission: a temporary file is
    created and removed to find out). Called before long computations so a typo in the
    output path fails at once."""
    if str(path) in ("", "."):
        raise OutputError(f"{what} {str(path)!r} is empty; give a file name such as model.json")
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, not a file; give the {what} a name inside "
                          f"it, such as {path / 'NAME'}")
    parent = path.parent
    if not parent.exists():
        raise OutputError(f"{path}: the folder {parent} does not exist; create it first "
                          f"(mkdir -p {parent}) or write elsewhere")
    if not parent.is_dir():
        raise OutputError(f"{path}: {parent} is a file, not a folder; choose another path")
    if probe:
        try:
            tempfile.TemporaryFile(dir=parent).close()
        except OSError as exc:
            raise OutputError(f"{path}: no file can be written in {parent} "
                              f"({exc.strerror or exc}); choose a writable folder") from None
    return path


def check_figure_path(path: str | os.PathLike, probe: bool = False) -> Path:
    """`check_output` (with `probe`) plus an image type matplotlib can write, read from
    the extension (a name without one would silently get ``.png`` appended by
    ``savefig``)."""
    from matplotlib.backend_bases import FigureCanvasBase

    path = check_output(path, "image file", probe)
    kinds = FigureCanvasBase.get_supported_filetypes()
    ext = path.suffix[1:].lower()
    if ext not in kinds:
        have = ", ".join(f".{k}" for k in ("png", "pdf", "svg"))
        why = "has no extension" if not ext else f"has the unknown image type .{ext}"
        raise OutputError(f"{path}: {why}; name the file {path.stem or 'plot'}.png "
                          f"(or {have}; matplotlib writes {', '.join(sorted(kinds))})")
    return path


# -------------------------------------------------------------------------- atomic writes


@contextlib.contextmanager
def _named(path: Path, tmp: Path | None = None, always: bool = False) -> Iterator[None]:
    """An OSError while writing `path` names `path` (a failed ``write`` names no file, and
    the temporary file's name would mean nothing to the user); `always`: whatever it named."""
    try:
        yield
    except OSError as exc:
        if always or exc.filename is None or (
                tmp is not None and os.fsdecode(exc.filename) == str(tmp)):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path` (same extension); on a normal exit it replaces
    `path` atomically, on any exception (an interrupt included) it is deleted and `path` is
    left as it was. A symlink is followed (its target is replaced, the link stays); an
    existing non-regular file (``/dev/stdout``) is yielded as is and written directly."""
    path = Path(check_output(path))
    if _is_special(path):
        with _named(path):
            yield path
        return
    target = Path(os.path.realpath(path))
    with _named(path, always=True):  # e.g. no permission to create a file in the folder
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.",
                                        suffix=f".tmp{target.suffix}", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with _named(path, tmp):
            yield tmp
        try:
            mode = stat.S_IMODE(os.stat(target).st_mode)  # keep the old file's permissions
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask  # what open(path, "w") would have given
        os.chmod(tmp, mode)
        with open(tmp, "rb+") as fh:  # the bytes are on disk before the name points at them
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically (see `atomic_path`); return `path`."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` as UTF-8 to `path` atomically; return `path`."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, value, indent: int | None = 2) -> Path:
    """Write `value` as strict JSON (`dumps_json`) with a final newline, atomically."""
    return write_text(path, dumps_json(value, indent=indent) + "\n")


def save_figure(fig, path: str | os.PathLike, **kwargs) -> Path:
    """``fig.savefig`` to `path` atomically, in the format named by its extension
    (`check_figure_path`); return `path`."""
    path = check_figure_path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix[1:].lower(), **kwargs)
    return path


# ------------------------------------------------------------------------ owned folders


class OwnedFolder:
    """A folder the package writes into and may later empty, with the manifest of what it
    wrote (relative paths, one JSON list in ``MANIFEST``).

    `claim` creates the folder or adopts an empty one; a non-empty folder is accepted only
    with a manifest. `clear` deletes the listed files (and folders left empty by that) and
    keeps anything else. `record` adds paths *before* they are written, so an interrupted
    build still knows what is its own; writing over an existing file that is not listed
    is refused (`target`)."""

    def __init__(self, root: Path, files: Iterable[str] = ()):
        self.root = Path(root)
        self.files: set[str] = set(files)

    @classmethod
    def check(cls, root: str | os.PathLike, option: str = "--out") -> list[str] | None:
        """The manifest of `root` (``None`` when it has none and is missing or empty), or
        `OutputError` naming it: a file, a non-empty folder without a manifest, an
        unreadable manifest. Creates nothing."""
        root = Path(root)
        if root.exists() and not root.is_dir():
            raise OutputError(f"{root}: is a file, not a folder; move it away or choose "
                              f"another {option}")
        manifest = root / MANIFEST
        if manifest.is_file():
            try:
                files = json.loads(manifest.read_text(encoding="utf-8"))
                if not (isinstance(files, list) and all(isinstance(f, str) for f in files)):
                    raise ValueError("not a list of paths")
            except ValueError as exc:
                raise OutputError(f"{manifest}: unreadable manifest ({exc}); delete the "
                                  f"folder {root} yourself or choose another {option}") from None
            return files
        if root.is_dir() and any(root.iterdir()):
            raise OutputError(
                f"{root}: folder exists and holds files quadmodel did not write (no {MANIFEST}); "
                f"it is left alone: move it away or choose another {option}")
        return None

    @classmethod
    def claim(cls, root: str | os.PathLike, option: str = "--out") -> "OwnedFolder":
        """The folder `root`, created (with its parents) or adopted; see `check`."""
        files = cls.check(root, option)
        owned = cls(Path(root), files or ())
        if files is None:
            owned.root.mkdir(parents=True, exist_ok=True)
            owned._save()
        return owned

    def _inside(self, rel: str) -> Path:
        path = (self.root / rel)
        if os.path.isabs(rel) or ".." in Path(rel).parts:
            raise OutputError(f"{self.root / MANIFEST}: lists {rel!r}, outside the folder; "
                              f"delete the folder {self.root} yourself")
        return path

    def _save(self) -> None:
        write_text(self.root / MANIFEST, json.dumps(sorted(self.files), indent=0) + "\n")

    def record(self, rels: Iterable[str | os.PathLike]) -> None:
        """Add `rels` (relative to the folder) to the manifest, before writing them."""
        new = {Path(r).as_posix() for r in rels} - self.files
        for rel in new:
            path = self._inside(rel)
            if path.exists() or path.is_symlink():
                raise OutputError(f"{path}: exists and was not written by quadmodel; it is left "
                                  f"alone: move it away or choose another --out")
        if new:
            self.files |= new
            self._save()

    def target(self, rel: str | os.PathLike) -> Path:
        """The path of `rel` in the folder, recorded in the manifest (parents created)."""
        self.record([rel])
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def adopt_new(self, before: set[str]) -> None:
        """Record the files that appeared since `before` (the listing `listing` gave), such as
        the ones an external program (xelatex) wrote."""
        self.files |= self.listing() - before - {MANIFEST}
        self._save()

    def listing(self) -> set[str]:
        """Every file under the folder, relative, as posix paths."""
        return {p.relative_to(self.root).as_posix() for p in self.root.rglob("*")
                if p.is_file() or p.is_symlink()}

    def clear(self) -> None:
        """Delete the files of the manifest and the folders that leaves empty; keep the rest."""
        folders = set()
        for rel in sorted(self.files):
            path = self._inside(rel)
            if path.is_symlink() or path.is_file():
                path.unlink()
            folders |= {p for p in Path(rel).parents if p != Path(".")}
        for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):  # not empty: it holds files not ours
                (self.root / folder).rmdir()
        self.files = set()
        self._save()


# ------------------------------------------------------------------ describing OS errors

_FIXES = {
    errno.ENOENT: "check the path (an output's folder must exist)",
    errno.EISDIR: "give a file, not a folder",
    errno.ENOTDIR: "a part of the path is a file, not a folder; check the path",
    errno.EACCES: "check its permissions or choose another path",
    errno.EPERM: "check its permissions or choose another path",
    errno.ENOSPC: "free disk space or write elsewhere (no existing file was replaced)",
    errno.EDQUOT: "free disk space or write elsewhere (no existing file was replaced)",
    errno.EFBIG: "the file is too large for this file system or limit; write elsewhere",
    errno.EROFS: "the file system is read-only; write elsewhere",
    errno.EEXIST: "move the existing file away or choose another path",
    errno.ENAMETOOLONG: "use a shorter path",
    errno.ELOOP: "the path has a symlink loop; check the path",
}


def describe_os_error(exc: OSError) -> str:
    """One line ``<path>: <what is wrong>; <fix>`` for an operating-system error."""
    what = (exc.strerror or str(exc) or type(exc).__name__).rstrip(".")
    what = what[:1].lower() + what[1:]
    names = [n for n in (exc.filename, exc.filename2) if n is not None]
    where = " -> ".join(os.fsdecode(n) if isinstance(n, (str, bytes)) else str(n)
                        for n in names)
    fix = _FIXES.get(exc.errno, "check the path and try again")
    return f"{where + ': ' if where else ''}{what}; {fix}"
