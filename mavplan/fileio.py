"""Atomic file output: a reader never sees a half-written file.

Every output of mavplan (solution, missions, tables, figures) is written to a
temporary file in the same directory and renamed over the target, so an
interrupted run leaves either the old file or the new one, never a torn one.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO]:
    """Open a temporary sibling of ``path``; on clean exit, fsync and rename it over ``path``."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, mode, **kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8, newline as given)."""
    with atomic_open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)
    return Path(path)


def write_texts(files: Sequence[tuple[str | os.PathLike, str]]) -> list[Path]:
    """Write several ``(path, text)`` files, each atomically as :func:`write_text` does, at once.

    The files are written by a few threads, so their fsyncs (each a disk flush,
    ~1-10 ms on a busy disk) overlap instead of queueing.  Returns the paths in
    the given order; the first failure (in that order) is raised once all are done.
    """
    if len(files) < 2:
        return [write_text(path, text) for path, text in files]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=min(8, len(files)), thread_name_prefix="mavplan-write") as pool:
        futures = [pool.submit(write_text, path, text) for path, text in files]
    return [future.result() for future in futures]


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as indented JSON atomically; NaN is refused (it is not JSON)."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write raw bytes atomically (figures)."""
    with atomic_open(path, "wb") as handle:
        handle.write(data)
    return Path(path)


def read_yaml(path: str | os.PathLike, *, argument: str, what: str) -> Any:
    """Parse a YAML input file; a missing file or bad YAML is an InputError naming where.

    ``argument`` names the command-line argument (``SCENARIO``), ``what`` the
    kind of file expected (``a scenario YAML file``).
    """
    import yaml

    from mavplan.errors import InputError, Problem

    p = Path(path)
    if not p.is_file():
        raise InputError(Problem(argument, str(path), f"an existing {what}"))
    try:
        text = p.read_text(encoding="utf-8")
        # libyaml's parser when PyYAML has it (about 8x faster, same documents: the constructor
        # and resolver are PyYAML's own); a text it rejects is parsed again by the pure-Python
        # SafeLoader, whose error (line, column, problem) is the one reported.
        fast = getattr(yaml, "CSafeLoader", None)
        if fast is not None:
            try:
                return yaml.load(text, Loader=fast)  # noqa: S506  (CSafeLoader: safe constructors only)
            except yaml.YAMLError:
                pass
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        raise InputError(Problem(where, getattr(exc, "problem", str(exc)), "valid YAML"), str(p)) from None
    except UnicodeDecodeError as exc:
        raise InputError(Problem(argument, str(path), f"a UTF-8 text file ({exc.reason})"), str(p)) from None


def ensure_writable_dir(path: str | os.PathLike, *, option: str = "--out") -> Path:
    """Create ``path`` if needed and prove a file can be written there, before any long job starts."""
    from mavplan.errors import InputError, Problem

    target = Path(path)
    try:
        target.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=target, prefix=".mavplan-probe-"):
            pass
    except OSError as exc:
        raise InputError(Problem(option, str(path), f"a directory that can be created and written ({exc.strerror})")) from None
    return target
