"""Drop the package's numba caches when the source of any compiled code changed (run at package import).

numba's ``cache=True`` checks a cached function against its own source file only: after an edit or a
``git pull`` that changes a function it calls, or a module constant it reads (frozen into the machine
code), the stale machine code is loaded. So :func:`refresh` keeps a digest of every module that imports
numba plus every package module those import (transitively), in a stamp beside the caches, and on a change
deletes the package's own ``*.nbi`` / ``*.nbc`` files so numba recompiles. The common case costs one
``stat`` per source file: the digest is only recomputed when a file's size or mtime moved.

Safe for processes that start together (Dask workers): the check-and-drop runs under an exclusive file
lock, re-reads the stamp once it holds it, and the stamp is replaced atomically. Caches under
``NUMBA_CACHE_DIR`` are dropped too; numba's user-wide folder (used when the package folder is read-only)
is not, but neither is the stamp written there: a read-only package is an install whose sources do not
change.

Base layer: standard library only.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

# as numba names it (absolute, symlinks kept): its NUMBA_CACHE_DIR folders are named after this path
PACKAGE_DIR = Path(os.path.abspath(__file__)).parent
STAMP = "numba-sources.json"


def _py_files(pkg: Path) -> list[Path]:
    return sorted(p for p in pkg.rglob("*.py") if "__pycache__" not in p.parts)


def _module_name(pkg: Path, path: Path) -> str:
    parts = list(path.relative_to(pkg.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def stat_digest(files: list[Path]) -> str:
    """Digest of the files' paths, sizes and mtimes: unchanged means no source was touched."""
    h = hashlib.sha256()
    for p in files:
        st = p.stat()
        h.update(f"{p}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


# import statements, read with regular expressions (an ast parse of the package takes 0.15 s here); a
# match inside a string only adds a module to the digest, which costs at most one needless recompile
_FROM = re.compile(r"^[ \t]*from[ \t]+(\.*)([\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)", re.M)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([\w., \t]+)", re.M)


def imported_modules(text: str, name: str, is_pkg: bool) -> set[str]:
    """Absolute names of the modules module ``name``'s source imports (``from a import b``: ``a`` and
    ``a.b``, which may be a submodule)."""
    found: set[str] = set()
    for m in _IMPORT.finditer(text):
        found.update(a.split()[0] for a in m.group(1).split(",") if a.strip())
    for m in _FROM.finditer(text):
        dots, mod, names = m.groups()
        if dots:
            base = name.split(".")
            base = base[: len(base) - len(dots) + (1 if is_pkg else 0)]
            mod = ".".join(base + ([mod] if mod else []))
        found.add(mod)
        found.update(f"{mod}.{a.split()[0]}" for a in names.strip("()").split(",") if a.split())
    return found


def compiled_sources(pkg: Path, files: list[Path] | None = None) -> list[Path]:
    """The modules that import numba, and every package module they import (with its parent packages'
    ``__init__``), transitively: everything whose text can end up in compiled code."""
    files = _py_files(pkg) if files is None else files
    by_name = {_module_name(pkg, p): p for p in files}
    root = pkg.name
    imports, todo = {}, []
    for name, path in by_name.items():
        found = imported_modules(path.read_text(errors="replace"), name, path.name == "__init__.py")
        if any(t == "numba" or t.startswith("numba.") for t in found):
            todo.append(name)
        imports[name] = {t for t in found if t == root or t.startswith(root + ".")}
    closure: set[str] = set()
    while todo:
        name = todo.pop()
        if name in closure or name not in by_name:
            continue
        closure.add(name)
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))  # parent packages run first
        todo.extend(imports[name])
    return sorted(by_name[n] for n in closure)


def content_digest(pkg: Path, files: list[Path]) -> str:
    """Digest of the files' contents and paths inside ``pkg`` (the same wherever the tree lies)."""
    h = hashlib.sha256()
    for p in files:
        data = p.read_bytes()
        h.update(f"{p.relative_to(pkg).as_posix()}\0{len(data)}\0".encode() + data)
    return h.hexdigest()


def _read_stamp(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _write_stamp(path: Path, stamp: dict) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(stamp))
    os.replace(tmp, path)  # atomic: a reader sees the old stamp or the new one


def cache_dirs(pkg: Path, roots: list[str]) -> list[Path]:
    """Where numba keeps the caches of ``pkg``'s modules for each cache root: ``""`` is each folder's
    ``__pycache__``; a ``NUMBA_CACHE_DIR`` value holds ``<dirname>_<sha1 of its absolute path>`` per folder
    (numba's naming)."""
    dirs = sorted({p.parent for p in _py_files(pkg)})
    found = []
    for root in roots:
        if root:
            found += [Path(root) / f"{d.name}_{hashlib.sha1(os.path.abspath(d).encode()).hexdigest()}" for d in dirs]
        else:
            found += [d / "__pycache__" for d in dirs]
    return found


def drop_caches(pkg: Path, roots: list[str]) -> int:
    """Delete the numba cache files (``*.nbi`` index, ``*.nbc`` code) of ``pkg`` under ``roots`` (see
    :func:`cache_dirs`); returns how many."""
    n = 0
    for cache in cache_dirs(pkg, roots):
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            try:
                f.unlink()
                n += 1
            except FileNotFoundError:
                pass  # another process dropped it first
    return n


class _Lock:
    """An exclusive advisory lock on a file (a no-op where fcntl is missing: Windows)."""

    def __init__(self, path: Path):
        self.path = path

    def __enter__(self):
        self.fh = open(self.path, "a")  # noqa: SIM115 - held for the lock's lifetime
        try:
            import fcntl

            fcntl.flock(self.fh, fcntl.LOCK_EX)
        except ImportError:
            pass
        return self

    def __exit__(self, *exc):
        self.fh.close()  # releases the lock


def refresh(pkg: Path = PACKAGE_DIR) -> bool:
    """Drop ``pkg``'s numba caches if its compiled sources changed since the stamp; True when dropped.
    The stamp also lists the cache roots known to hold only current code (in-tree, and each
    ``NUMBA_CACHE_DIR`` seen): a root not seen before may hold older code and is emptied on first use.
    Never raises for file-system trouble (a read-only install simply keeps numba's own checks)."""
    try:
        files = _py_files(pkg)
        stats = stat_digest(files)
        root = os.environ.get("NUMBA_CACHE_DIR", "")
        cache_dir = pkg / "__pycache__"
        stamp_path = cache_dir / STAMP
        stamp = _read_stamp(stamp_path)
        if stamp.get("stat") == stats and root in stamp.get("roots", ()):
            return False
        sources = content_digest(pkg, compiled_sources(pkg, files))
        cache_dir.mkdir(exist_ok=True)
        with _Lock(cache_dir / f"{STAMP}.lock"):
            stamp = _read_stamp(stamp_path)  # again: another process may have refreshed meanwhile
            roots = sorted({"", root, *stamp.get("roots", ())})
            stale = roots if stamp.get("sources") != sources else [root] if root not in stamp.get("roots", ()) else []
            if stale:
                drop_caches(pkg, stale)
            _write_stamp(stamp_path, {"stat": stats, "sources": sources, "roots": roots})
        return bool(stale)
    except OSError:
        return False
