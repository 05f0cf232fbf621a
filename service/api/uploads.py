"""Streaming multipart upload: complete or rejected, bounded in memory and in work.

The 'file' part is streamed to ``input.part`` beside its final name, hashed on the way, in
batches written from a thread (the event loop only parses); the 'params' part is kept in
memory, capped. The body must end with its closing boundary and agree with its
Content-Length; then the file is fsynced, renamed to ``input`` and its folder fsynced, all
before the job exists. Anything else raises UploadError, and the caller removes the folder.
"""

from __future__ import annotations

import asyncio
import errno
import hashlib
import os
import shutil
from pathlib import Path

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import ClientDisconnect

# The form is one 'file' and at most one 'params'; any other part is refused.
FIELDS = ("file", "params")
# params is a small JSON object.
MAX_FIELD_BYTES = 64 * 1024
# Multipart framing and the params part ride on top of the file's own limit.
BODY_SLACK = 1024 * 1024
# File bytes gathered before one write (and hash update) in a worker thread.
WRITE_BATCH = 1024 * 1024
# The file's first bytes handed to the format check (the readers' sniffing prefix).
HEAD_BYTES = 4096
# Free disk space is checked again after this many bytes (other uploads fill it too).
DISK_CHECK_EVERY = 64 * 1024 * 1024
MB = 1024 * 1024


class UploadError(Exception):
    def __init__(self, status: int, code: str, message: str):
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


def check_disk(folder: Path, need: int, min_free: int) -> None:
    """507 when writing ``need`` more bytes would leave less than ``min_free`` free."""
    free = shutil.disk_usage(folder).free
    if free - need < min_free:
        raise UploadError(
            507,
            "insufficient_storage",
            f"the server's disk is nearly full ({free // MB} MB free, {min_free // MB} MB kept free): "
            "try again later or upload a smaller file",
        )


class _Parts:
    """Receives the parser's callbacks: the 'file' part goes to ``dest``, 'params' to memory."""

    def __init__(self, dest: Path, max_bytes: int, check_params=None, check_head=None):
        self.dest, self.part = dest, dest.with_name(dest.name + ".part")
        self.max_bytes = max_bytes
        self.check_params, self.check_head = check_params, check_head
        self.params = self.format = None  # what the checks returned, once they ran
        self.head = bytearray()
        self.file_done = False
        self.fields: dict[str, str] = {}
        self.filename: str | None = None
        self.size = 0
        self.sha = hashlib.sha256()
        self.ended = False
        self.pending = bytearray()
        self._fh = None
        self._hdr_name, self._hdr_value = b"", b""
        self._headers: dict[bytes, bytes] = {}
        self._name: str | None = None
        self._buf = bytearray()

    def on_part_begin(self):
        self._headers, self._name, self._buf = {}, None, bytearray()

    def on_header_field(self, data, start, end):
        self._hdr_name += data[start:end]

    def on_header_value(self, data, start, end):
        self._hdr_value += data[start:end]

    def on_header_end(self):
        self._headers[self._hdr_name.lower()] = self._hdr_value
        self._hdr_name, self._hdr_value = b"", b""

    def on_headers_finished(self):
        _, opts = parse_options_header(self._headers.get(b"content-disposition", b""))
        name = opts.get(b"name", b"").decode("utf-8", "replace")
        if name not in FIELDS:
            raise UploadError(400, "bad_request", f"unexpected form field {name[:40]!r}: send 'file' and 'params' only")
        self._name = name
        if name == "file":
            if self._fh is not None:
                raise UploadError(400, "bad_request", "send one 'file' part only")
            self.filename = opts.get(b"filename", b"upload").decode("utf-8", "replace")
            self._fh = open(self.part, "wb")
            return
        if name in self.fields:
            raise UploadError(400, "bad_request", f"send one {name!r} part only")

    def on_part_data(self, data, start, end):
        if self._name == "file":
            self.size += end - start
            if self.size > self.max_bytes:
                raise UploadError(413, "too_large", f"the upload exceeds the limit of {self.max_bytes // MB} MB")
            self.pending += data[start:end]
            if len(self.head) < HEAD_BYTES:
                self.head += data[start : min(end, start + HEAD_BYTES - len(self.head))]
        else:
            self._buf += data[start:end]
            if len(self._buf) > MAX_FIELD_BYTES:
                raise UploadError(400, "bad_request", f"form field {self._name!r} is longer than 64 KiB")

    def on_part_end(self):
        if self._name == "file":
            self.file_done = True
        elif self._name:
            self.fields[self._name] = self._buf.decode("utf-8", "replace")

    async def run_checks(self) -> None:
        """Validate params and the file's format as soon as each is known (a thread each),
        so a bad upload is refused after its first kilobytes, not after its gigabytes."""
        if self.check_params and self.params is None and "params" in self.fields:
            self.params = await asyncio.to_thread(self.check_params, self.fields["params"])
        if (
            self.check_head
            and self.format is None
            and self.filename is not None
            and (len(self.head) >= HEAD_BYTES or self.file_done)
        ):
            whole = self.file_done and self.size == len(self.head)
            self.format = await asyncio.to_thread(self.check_head, bytes(self.head), self.filename, whole)

    def on_end(self):
        self.ended = True

    def write_pending(self) -> None:
        """Write and hash the gathered file bytes (in a worker thread)."""
        if self.pending:
            data, self.pending = bytes(self.pending), bytearray()
            self.sha.update(data)
            self._fh.write(data)

    def commit(self) -> None:
        """The rest of the file, fsync, rename into place, fsync the folder (a thread)."""
        self.write_pending()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        os.replace(self.part, self.dest)
        fd = os.open(self.dest.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def close(self):
        if self._fh is not None and not self._fh.closed:
            self._fh.close()


def _declared_length(request, max_bytes: int) -> int | None:
    length = request.headers.get("content-length")
    if length is None:
        return None
    if not (length.isascii() and length.isdigit()) or len(length) > 19:
        raise UploadError(400, "bad_request", f"Content-Length {length[:40]!r} is not a byte count")
    if int(length) > max_bytes + BODY_SLACK:
        raise UploadError(413, "too_large", f"the upload exceeds the limit of {max_bytes // MB} MB")
    return int(length)


async def receive(
    request, dest: Path, max_bytes: int, min_free: int = 0, idle_s: float = 60.0, *, check_params=None, check_head=None
) -> _Parts:
    """Parse the request body as multipart/form-data, streaming; raises UploadError. A
    client that sends nothing for ``idle_s`` seconds is dropped (408). ``check_params(text)``
    and ``check_head(first bytes, filename, whole)`` run as soon as their input is known;
    what they raise ends the upload, what they return is ``parts.params``/``parts.format``."""
    ctype, opts = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or b"boundary" not in opts:
        raise UploadError(
            415, "unsupported_media_type", "send multipart/form-data with a 'file' part and a 'params' part"
        )
    declared = _declared_length(request, max_bytes)
    await asyncio.to_thread(check_disk, dest.parent, declared or 0, min_free)
    parts = _Parts(dest, max_bytes, check_params, check_head)
    cb = {
        k: getattr(parts, k)
        for k in (
            "on_part_begin",
            "on_part_data",
            "on_part_end",
            "on_header_field",
            "on_header_value",
            "on_header_end",
            "on_headers_finished",
            "on_end",
        )
    }
    parser = MultipartParser(opts[b"boundary"], cb)
    try:
        await _stream(request, parser, parts, max_bytes, declared, min_free, idle_s)
        if not parts.ended:
            raise UploadError(
                400,
                "incomplete_upload",
                "the multipart body ends before its closing boundary: the upload was cut short; send it again",
            )
        if parts.filename is None:
            raise UploadError(400, "bad_request", "the form has no 'file' part (the point cloud)")
        await parts.run_checks()
        await asyncio.to_thread(parts.commit)
    except ClientDisconnect as exc:
        raise UploadError(400, "incomplete_upload", "the client went away before the upload ended") from exc
    except MultipartParseError as exc:
        raise UploadError(400, "bad_request", f"the multipart body is malformed ({exc})") from exc
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise UploadError(507, "insufficient_storage", "the server's disk is full: try again later") from exc
        raise
    finally:
        parts.close()
    return parts


async def _chunks(request, idle_s: float):
    """The body's chunks; UploadError 408 when none comes for ``idle_s`` seconds."""
    stream = request.stream().__aiter__()
    while True:
        try:
            yield await asyncio.wait_for(stream.__anext__(), idle_s)
        except StopAsyncIteration:
            return
        except asyncio.TimeoutError as exc:
            raise UploadError(
                408, "upload_timeout", f"the upload sent nothing for {idle_s:g} s and was dropped; send it again"
            ) from exc


async def _stream(
    request, parser, parts: _Parts, max_bytes: int, declared: int | None, min_free: int, idle_s: float
) -> None:
    """Feed the body to the parser; file bytes are written from a thread in batches."""
    total, checked = 0, 0
    async for chunk in _chunks(request, idle_s):
        total += len(chunk)
        if total > max_bytes + BODY_SLACK or (declared is not None and total > declared):
            if declared is not None and total > declared:
                raise UploadError(400, "bad_request", f"the body is longer than its Content-Length ({declared} bytes)")
            raise UploadError(413, "too_large", f"the upload exceeds the limit of {max_bytes // MB} MB")
        parser.write(chunk)
        await parts.run_checks()
        if len(parts.pending) >= WRITE_BATCH:
            await asyncio.to_thread(parts.write_pending)
        if parts.size - checked >= DISK_CHECK_EVERY:
            checked = parts.size
            await asyncio.to_thread(check_disk, parts.dest.parent, 0, min_free)
    parser.finalize()
    if declared is not None and total != declared:
        raise UploadError(400, "incomplete_upload", f"the body has {total} bytes, its Content-Length says {declared}")
