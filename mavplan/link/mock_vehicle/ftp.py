"""The mock vehicle's MAVFTP server and its virtual filesystem, answering as ArduPilot's GCS_FTP.cpp does.

One session at a time (session 0); replies carry ``seq + 1`` and the
request's opcode in ``req_opcode``; ``Nack`` carries the error code in
``data[0]`` (2 FailErrno with the errno in ``data[1]``).  CreateFile
truncates, OpenFileRO answers the size, ReadFile / WriteFile move at most 239
bytes at an offset, ListDirectory answers ``F<name>\\t<size>`` / ``D<name>``
entries from an index and EOF past the end, CalcFileCRC32 the file's
:func:`~mavplan.link.ftp.ardupilot_crc32`.  Paths: ``/`` is the root (SITL's
working directory); a board's SD card is modelled by an ``APM`` directory.
Not modelled: bursts, Rename, TruncateFile, OpenFileWO (UnknownCommand).
"""

from __future__ import annotations

import struct

from mavplan.link.ftp import (
    DATA_MAX,
    ERR_EOF,
    ERR_FAIL_ERRNO,
    OP_ACK,
    OP_CRC32,
    OP_CREATE,
    OP_LIST,
    OP_MKDIR,
    OP_NACK,
    OP_OPEN_RO,
    OP_READ,
    OP_REMOVE_FILE,
    OP_RESET,
    OP_RMDIR,
    OP_TERMINATE,
    OP_WRITE,
    ardupilot_crc32,
    pack,
    unpack,
)

_FAIL, _INVALID_SIZE, _INVALID_SESSION, _NO_SESSIONS, _UNKNOWN = 1, 3, 4, 5, 7
_ENOENT, _EEXIST, _ENOTEMPTY, _EISDIR = 2, 17, 39, 21


def normalize(path: str) -> str:
    """``/a/b`` for ``a/b``, ``/a/b/``, ``//a//b`` (the root is ``/``)."""
    parts = [p for p in path.replace("\\", "/").split("/") if p and p != "."]
    return "/" + "/".join(parts)


class VirtualFs:
    """Directories and files (bytes) by normalized path; the root always exists."""

    def __init__(self, dirs: tuple[str, ...] = (), files: dict[str, bytes] | None = None):
        self.dirs: set[str] = {"/"} | {normalize(d) for d in dirs}
        self.files: dict[str, bytes] = {normalize(k): v for k, v in (files or {}).items()}

    @staticmethod
    def parent(path: str) -> str:
        head = path.rsplit("/", 1)[0]
        return head or "/"

    def listing(self, path: str) -> list[bytes]:
        """The ListDirectory entries of ``path`` (sorted: directories, then files)."""
        prefix = path.rstrip("/") + "/"
        dirs = sorted(d for d in self.dirs if d != path and self.parent(d) == path and d.startswith(prefix))
        files = sorted(f for f in self.files if self.parent(f) == path)
        return ([f"D{d.rsplit('/', 1)[1]}".encode() for d in dirs]
                + [f"F{f.rsplit('/', 1)[1]}\t{len(self.files[f])}".encode() for f in files])


class FtpServer:
    """Answers FILE_TRANSFER_PROTOCOL payloads for one vehicle (see the module docstring)."""

    def __init__(self, fs: VirtualFs | None = None):
        self.fs = fs or VirtualFs()
        self._open: tuple[str, str] | None = None  # (path, "r" / "w") of session 0
        self.requests = 0

    def handle(self, payload) -> list[int]:
        """The reply payload to one request payload."""
        self.requests += 1
        req = unpack(payload)
        try:
            opcode, session, size, data = self._answer(req)
        except _Nack as nack:
            opcode, session, size, data = OP_NACK, req.session, len(nack.data), nack.data
        return pack(req.seq + 1, session, opcode, size, req.offset, data, req_opcode=req.opcode)

    def _path(self, req) -> str:
        if not req.data or b"\0" in req.data[: req.size] or len(req.data) != req.size:
            raise _Nack(bytes([_INVALID_SIZE]))
        return normalize(req.data.decode("utf-8", "replace"))

    def _answer(self, req) -> tuple[int, int, int, bytes]:
        fs = self.fs
        op = req.opcode
        if op == OP_RESET:
            self._open = None
            return OP_ACK, 0, 0, b""
        if op == OP_TERMINATE:
            if req.session != 0:
                raise _Nack(bytes([_INVALID_SESSION]))
            self._open = None
            return OP_ACK, 0, 0, b""
        if op == OP_LIST:
            path = self._path(req)
            if path not in fs.dirs:
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT]))
            entries = fs.listing(path)[req.offset :]
            if not entries:
                raise _Nack(bytes([ERR_EOF]))
            out = b""
            for e in entries:
                if len(out) + len(e) + 1 > DATA_MAX:
                    break
                out += e + b"\0"
            return OP_ACK, 0, len(out), out
        if op in (OP_CREATE, OP_OPEN_RO):
            if self._open is not None:
                raise _Nack(bytes([_NO_SESSIONS]))
            path = self._path(req)
            if op == OP_CREATE:
                if fs.parent(path) not in fs.dirs or path in fs.dirs:
                    raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT if path not in fs.dirs else _EISDIR]))
                fs.files[path] = b""
                self._open = (path, "w")
                return OP_ACK, 0, 0, b""
            if path not in fs.files:
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT]))
            self._open = (path, "r")
            return OP_ACK, 0, 4, struct.pack("<I", len(fs.files[path]))
        if op in (OP_READ, OP_WRITE):
            if self._open is None or req.session != 0:
                raise _Nack(bytes([_INVALID_SESSION]))
            path, how = self._open
            if op == OP_READ:
                content = fs.files[path]
                if req.offset >= len(content):
                    raise _Nack(bytes([ERR_EOF]))
                chunk = content[req.offset : req.offset + min(req.size or DATA_MAX, DATA_MAX)]
                return OP_ACK, 0, len(chunk), chunk
            if how != "w":
                raise _Nack(bytes([_FAIL]))
            content = fs.files[path]
            if req.offset > len(content):
                content = content + b"\0" * (req.offset - len(content))
            fs.files[path] = content[: req.offset] + req.data + content[req.offset + len(req.data) :]
            return OP_ACK, 0, 0, b""
        if op == OP_REMOVE_FILE:
            path = self._path(req)
            if path not in fs.files:
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT]))
            del fs.files[path]
            return OP_ACK, 0, 0, b""
        if op == OP_MKDIR:
            path = self._path(req)
            if path in fs.dirs or path in fs.files:
                raise _Nack(bytes([ERR_FAIL_ERRNO, _EEXIST]))
            if fs.parent(path) not in fs.dirs:
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT]))
            fs.dirs.add(path)
            return OP_ACK, 0, 0, b""
        if op == OP_RMDIR:
            path = self._path(req)
            if path not in fs.dirs or path == "/":
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT]))
            if fs.listing(path):
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOTEMPTY]))
            fs.dirs.discard(path)
            return OP_ACK, 0, 0, b""
        if op == OP_CRC32:
            path = self._path(req)
            if path not in fs.files:
                raise _Nack(bytes([ERR_FAIL_ERRNO, _ENOENT]))
            return OP_ACK, 0, 4, struct.pack("<I", ardupilot_crc32(fs.files[path]))
        raise _Nack(bytes([_UNKNOWN]))


class _Nack(Exception):
    def __init__(self, data: bytes):
        super().__init__(data)
        self.data = data
