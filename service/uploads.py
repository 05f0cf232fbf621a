"""Streaming multipart upload straight to its final file: bounded memory, size limit,
sha256 on the fly, fsync before the job exists."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from python_multipart.multipart import MultipartParser, parse_options_header


class UploadError(Exception):
    def __init__(self, status: int, code: str, message: str):
        super().__init__(message)
        self.status, self.code, self.message = status, code, message


class _Parts:
    """Receives the parser's callbacks: the 'file' part goes to ``dest``, 'params' to memory."""

    MAX_FIELD = 64 * 1024

    def __init__(self, dest: Path, max_bytes: int):
        self.dest, self.max_bytes = dest, max_bytes
        self.fields: dict[str, str] = {}
        self.filename: str | None = None
        self.size = 0
        self.sha = hashlib.sha256()
        self._fh = None
        self._hdr_name = b""
        self._hdr_value = b""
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
        self._name = name
        if name == "file":
            if self._fh is not None:
                raise UploadError(400, "bad_request", "send one 'file' part only")
            self.filename = opts.get(b"filename", b"upload").decode("utf-8", "replace")
            self._fh = open(self.dest, "wb")

    def on_part_data(self, data, start, end):
        chunk = data[start:end]
        if self._name == "file":
            self.size += len(chunk)
            if self.size > self.max_bytes:
                raise UploadError(413, "too_large", f"the upload exceeds the limit of {self.max_bytes // (1024 * 1024)} MB")
            self.sha.update(chunk)
            self._fh.write(chunk)
        else:
            self._buf += chunk
            if len(self._buf) > self.MAX_FIELD:
                raise UploadError(400, "bad_request", f"form field {self._name!r} is longer than 64 KiB")

    def on_part_end(self):
        if self._name == "file" and self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
        elif self._name:
            self.fields[self._name] = self._buf.decode("utf-8", "replace")

    def close(self):
        if self._fh is not None and not self._fh.closed:
            self._fh.close()


async def receive(request, dest: Path, max_bytes: int) -> _Parts:
    """Parse the request body as multipart/form-data, streaming; raises UploadError."""
    ctype, opts = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or b"boundary" not in opts:
        raise UploadError(415, "unsupported_media_type", "send multipart/form-data with a 'file' part and a 'params' part")
    length = request.headers.get("content-length")
    if length and length.isdigit() and int(length) > max_bytes + 1024 * 1024:
        raise UploadError(413, "too_large", f"the upload exceeds the limit of {max_bytes // (1024 * 1024)} MB")
    parts = _Parts(dest, max_bytes)
    cb = {k: getattr(parts, k) for k in ("on_part_begin", "on_part_data", "on_part_end", "on_header_field",
                                         "on_header_value", "on_header_end", "on_headers_finished")}
    parser = MultipartParser(opts[b"boundary"], cb)
    try:
        async for chunk in request.stream():
            parser.write(chunk)
        parser.finalize()
    except UploadError:
        parts.close()
        raise
    except Exception as exc:
        parts.close()
        raise UploadError(400, "bad_request", f"the multipart body is malformed ({exc})") from exc
    parts.close()
    if parts.filename is None:
        raise UploadError(400, "bad_request", "the form has no 'file' part (the point cloud)")
    return parts
