"""A MAVFTP client: put files on a vehicle and verify them by reading them back (size and CRC32).

MAVLink's file transfer protocol (FILE_TRANSFER_PROTOCOL, mavlink.io
"File Transfer Protocol") over a shared :class:`~mavplan.link.bus.Link`, one
request at a time (no burst reads), each re-sent on silence up to
``retries`` times.  What ArduPilot does (``libraries/GCS_MAVLink/GCS_FTP.cpp``)
and what this client relies on:

* a reply carries the request's ``seq + 1``, its opcode in ``req_opcode``,
  ``Ack`` (128) or ``Nack`` (129) with the error code in ``data[0]`` (2
  FailErrno with the errno in ``data[1]``, 6 EOF, 10 FileNotFound, ...);
* one session at a time: ``CreateFile`` (truncates) / ``OpenFileRO`` (its Ack
  carries the file size, uint32) open it, ``TerminateSession`` closes it;
  ``WriteFile`` / ``ReadFile`` take at most 239 bytes at ``offset``;
* ``ListDirectory`` answers entries from index ``offset`` as ``F<name>\\t<size>``
  / ``D<name>`` / ``S`` (skip), NUL-separated, and Nack EOF past the end;
* ``CalcFileCRC32`` answers the CRC32 of the whole file as uint32:
  ``AP_Filesystem::crc32`` runs ``crc_crc32`` (reflected polynomial
  0xEDB88320) from 0 **without** the usual inversion before and after, so it
  differs from :func:`zlib.crc32`; :func:`ardupilot_crc32` computes the same.
* the scripts directory: ``APM/scripts`` on a board (SD card), ``scripts``
  in the working directory on SITL, which its MAVFTP root ``/`` is
  (:meth:`FtpClient.scripts_dir` looks).
"""

from __future__ import annotations

import queue
import struct
import time
import zlib
from dataclasses import dataclass

from mavplan.link.bus import Link

OP_TERMINATE, OP_RESET, OP_LIST, OP_OPEN_RO, OP_READ, OP_CREATE, OP_WRITE = 1, 2, 3, 4, 5, 6, 7
OP_REMOVE_FILE, OP_MKDIR, OP_RMDIR, OP_OPEN_WO, OP_TRUNCATE, OP_RENAME, OP_CRC32 = 8, 9, 10, 11, 12, 13, 14
OP_ACK, OP_NACK = 128, 129
#: Data bytes per FTP message (251 payload bytes - the 12-byte header).
DATA_MAX = 239
ERRORS = {0: "none", 1: "Fail", 2: "FailErrno", 3: "InvalidDataSize", 4: "InvalidSession", 5: "NoSessionsAvailable",
          6: "EOF", 7: "UnknownCommand", 8: "FileExists", 9: "FileProtected", 10: "FileNotFound"}
ERR_EOF, ERR_FILE_EXISTS, ERR_NOT_FOUND, ERR_FAIL_ERRNO = 6, 8, 10, 2
_ERRNO = {2: "ENOENT", 13: "EACCES", 17: "EEXIST", 20: "ENOTDIR", 21: "EISDIR", 28: "ENOSPC", 39: "ENOTEMPTY"}


def ardupilot_crc32(data: bytes, crc: int = 0) -> int:
    """ArduPilot's ``crc_crc32`` (0xEDB88320, no inversion) of ``data``, continuing from ``crc``: what
    MAVFTP's CalcFileCRC32 returns for a file holding ``data``."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


class FtpError(Exception):
    """A MAVFTP request refused (its error named) or never answered; ``code`` the FTP error (None: no reply)."""

    def __init__(self, text: str, code: int | None = None, errno: int | None = None):
        super().__init__(text)
        self.code = code
        self.errno = errno


@dataclass(frozen=True)
class Entry:
    """One directory entry: ``kind`` "file" or "dir", its ``name``, and a file's ``size`` (bytes)."""

    kind: str
    name: str
    size: int | None = None


@dataclass(frozen=True)
class PutResult:
    """A file put on the vehicle and read back: ``size`` bytes, ``crc32`` the vehicle's (equal to ours), seconds."""

    path: str
    size: int
    crc32: int
    seconds: float
    read_back: bool  # True: the content was read back byte for byte too (besides size and CRC)


def pack(seq: int, session: int, opcode: int, size: int = 0, offset: int = 0, data: bytes = b"",
         req_opcode: int = 0, burst_complete: int = 0) -> list[int]:
    """The 251-byte FILE_TRANSFER_PROTOCOL payload of one request or reply."""
    raw = struct.pack("<HBBBBBBI", seq & 0xFFFF, session, opcode, size, req_opcode, burst_complete, 0, offset) + data
    return list(raw.ljust(251, b"\0")[:251])


@dataclass(frozen=True)
class Op:
    """One parsed FTP message."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes


def unpack(payload) -> Op:
    raw = bytes(payload)
    seq, session, opcode, size, req, burst, _pad, offset = struct.unpack("<HBBBBBBI", raw[:12])
    return Op(seq, session, opcode, size, req, burst, offset, raw[12 : 12 + size])


class FtpClient:
    """MAVFTP to one vehicle (``target_system``, ``target_component``) on ``link``; see the module docstring.

    ``timeout_s``: wall seconds per try; ``retries``: re-sends of an unanswered request.
    """

    def __init__(self, link: Link, target_system: int, target_component: int = 1, *, timeout_s: float = 1.0,
                 retries: int = 5):
        self.link = link
        self.target_system = target_system
        self.target_component = target_component
        self.timeout_s = timeout_s
        self.retries = retries
        self._seq = 0
        self._queue = link.subscribe(target_system)

    def close(self) -> None:
        self.link.unsubscribe(self._queue)

    def __enter__(self) -> FtpClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ one request

    def _request(self, opcode: int, *, session: int = 0, offset: int = 0, data: bytes = b"", size: int | None = None,
                 what: str = "") -> Op:
        """Send one request and return its Ack; FtpError on a Nack or no answer after the retries."""
        self._seq = (self._seq + 1) & 0xFFFF
        seq = self._seq
        payload = pack(seq, session, opcode, len(data) if size is None else size, offset, data)
        for _attempt in range(self.retries + 1):
            while not self._queue.empty():
                self._queue.get_nowait()
            self.link.send("file_transfer_protocol", 0, self.target_system, self.target_component, payload)
            deadline = time.monotonic() + self.timeout_s
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    msg = self._queue.get(timeout=remaining)
                except queue.Empty:
                    break
                if msg.get_type() != "FILE_TRANSFER_PROTOCOL" or msg.target_system not in (0, self.link.source_system):
                    continue
                op = unpack(msg.payload)
                if op.req_opcode != opcode or op.seq != (seq + 1) & 0xFFFF:
                    continue  # a late reply to an earlier try
                if op.opcode == OP_NACK:
                    code = op.data[0] if op.data else 1
                    errno = op.data[1] if code == ERR_FAIL_ERRNO and len(op.data) > 1 else None
                    detail = f" ({_ERRNO.get(errno, f'errno {errno}')})" if errno is not None else ""
                    raise FtpError(f"MAVFTP {what or opcode}: {ERRORS.get(code, code)}{detail}", code, errno)
                return op
        raise FtpError(f"MAVFTP {what or opcode}: no reply from system {self.target_system} "
                       f"({self.retries + 1} tries, {self.timeout_s:g} s each)")

    def reset(self) -> None:
        """ResetSessions: close whatever an earlier client left open."""
        self._request(OP_RESET, what="ResetSessions")

    # ------------------------------------------------------------------ directories

    def list(self, path: str) -> list[Entry]:
        """The entries of directory ``path`` (``.`` and ``..`` left out)."""
        entries: list[Entry] = []
        index = 0
        while True:
            try:
                op = self._request(OP_LIST, offset=index, data=path.encode(), what=f"ListDirectory {path}")
            except FtpError as exc:
                if exc.code == ERR_EOF:
                    return entries
                raise
            parts = [p for p in op.data.split(b"\0") if p]
            if not parts:
                return entries
            for part in parts:
                index += 1
                text = part.decode("utf-8", "replace")
                kind, rest = text[0], text[1:]
                if kind == "F":
                    name, _, size = rest.partition("\t")
                    entries.append(Entry("file", name, int(size) if size.isdigit() else None))
                elif kind == "D" and rest not in (".", ".."):
                    entries.append(Entry("dir", rest))

    def mkdir(self, path: str, exist_ok: bool = True) -> None:
        try:
            self._request(OP_MKDIR, data=path.encode(), what=f"CreateDirectory {path}")
        except FtpError as exc:
            if exist_ok and (exc.code == ERR_FILE_EXISTS or exc.errno == 17):
                return
            raise

    def remove(self, path: str, missing_ok: bool = True) -> None:
        try:
            self._request(OP_REMOVE_FILE, data=path.encode(), what=f"RemoveFile {path}")
        except FtpError as exc:
            if missing_ok and (exc.code == ERR_NOT_FOUND or exc.errno == 2):
                return
            raise

    def scripts_dir(self) -> str:
        """The vehicle's Lua scripts directory: ``APM/scripts`` where the root has ``APM`` (a board's SD card),
        else ``scripts`` (SITL, whose root is its working directory); created if missing."""
        root = {e.name for e in self.list("/") if e.kind == "dir"}
        path = "/APM/scripts" if "APM" in root else "/scripts"
        self.mkdir(path)
        return path

    # ------------------------------------------------------------------ files

    def crc32(self, path: str) -> int:
        """The vehicle's CRC32 of ``path`` (CalcFileCRC32: :func:`ardupilot_crc32` of its content)."""
        op = self._request(OP_CRC32, data=path.encode(), what=f"CalcFileCRC32 {path}")
        if len(op.data) < 4:
            raise FtpError(f"MAVFTP CalcFileCRC32 {path}: {len(op.data)}-byte answer, expected 4")
        return int(struct.unpack("<I", op.data[:4])[0])

    def write(self, path: str, content: bytes) -> None:
        """CreateFile ``path`` (truncating it) and write ``content`` in 239-byte pieces."""
        op = self._request(OP_CREATE, data=path.encode(), what=f"CreateFile {path}")
        session = op.session
        try:
            for offset in range(0, len(content), DATA_MAX):
                self._request(OP_WRITE, session=session, offset=offset, data=content[offset : offset + DATA_MAX],
                              what=f"WriteFile {path} at {offset}")
        finally:
            self._terminate(session)

    def read(self, path: str) -> bytes:
        """The content of ``path`` (OpenFileRO, ReadFile to EOF)."""
        op = self._request(OP_OPEN_RO, data=path.encode(), what=f"OpenFileRO {path}")
        session = op.session
        size = int(struct.unpack("<I", op.data[:4])[0]) if len(op.data) >= 4 else None
        out = bytearray()
        try:
            while size is None or len(out) < size:
                try:
                    chunk = self._request(OP_READ, session=session, offset=len(out), size=DATA_MAX,
                                          what=f"ReadFile {path} at {len(out)}")
                except FtpError as exc:
                    if exc.code == ERR_EOF:
                        break
                    raise
                if not chunk.data:
                    break
                out += chunk.data
        finally:
            self._terminate(session)
        return bytes(out)

    def _terminate(self, session: int) -> None:
        try:
            self._request(OP_TERMINATE, session=session, what="TerminateSession")
        except FtpError:
            pass  # the next Create/Open resets what is left (ResetSessions on failure)

    def size_of(self, path: str) -> int | None:
        """The size (bytes) of file ``path`` from its directory's listing; None: not there."""
        head, _, name = path.rstrip("/").rpartition("/")
        for e in self.list(head or "/"):
            if e.kind == "file" and e.name == name:
                return e.size
        return None

    def put(self, path: str, content: bytes, *, read_back: bool = True) -> PutResult:
        """Write ``content`` to ``path`` and verify it: the size the directory lists, the vehicle's CRC32 and
        (``read_back``) the bytes read back must all be ours; FtpError naming what differs otherwise."""
        started = time.monotonic()
        try:
            self.write(path, content)
        except FtpError as exc:
            if exc.code != 5:  # NoSessionsAvailable: an earlier client's session is open
                raise
            self.reset()
            self.write(path, content)
        size = self.size_of(path)
        if size != len(content):
            raise FtpError(f"{path}: the vehicle lists {size} bytes, {len(content)} were written")
        want = ardupilot_crc32(content)
        got = self.crc32(path)
        if got != want:
            raise FtpError(f"{path}: the vehicle's CRC32 is 0x{got:08x}, the file's 0x{want:08x}")
        if read_back:
            back = self.read(path)
            if back != content:
                first = next((i for i, (a, b) in enumerate(zip(back, content)) if a != b), min(len(back), len(content)))
                raise FtpError(f"{path}: read back {len(back)} bytes differing from the {len(content)} written at byte {first}")
        return PutResult(path, len(content), got, time.monotonic() - started, read_back)
