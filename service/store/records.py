"""What the job store keeps: a job's row as a typed record, its identifiers, and the words
of its statuses (one place for every module that names them)."""

from __future__ import annotations

import json
import os
import re
import socket
import uuid
from dataclasses import dataclass, field, fields

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
ACTIVE = ("queued", "running")  # a job that has not ended (a key's active jobs are capped)
FINAL = ("succeeded", "failed", "cancelled")
KINDS = ("analysis", "comparison")


class JobId(str):
    """A job's id: 32 lowercase hexadecimal digits (a random UUID). :meth:`parse` is the
    only way from a client's text to a JobId."""

    PATTERN = re.compile(r"[0-9a-f]{32}")

    @classmethod
    def new(cls) -> "JobId":
        return cls(uuid.uuid4().hex)

    @classmethod
    def parse(cls, text: str) -> "JobId | None":
        """The id ``text`` spells, or None when it cannot be one."""
        return cls(text) if isinstance(text, str) and cls.PATTERN.fullmatch(text) else None


@dataclass(frozen=True)
class WorkerId:
    """Who runs a job: the host, the process and a tag (the local pool's slot, or "celery");
    stored in the columns worker_host, worker_pid and worker_tag."""

    host: str
    pid: int
    tag: str = ""

    @classmethod
    def here(cls, tag: str = "") -> "WorkerId":
        """This process."""
        return cls(socket.gethostname(), os.getpid(), tag)

    def __str__(self) -> str:  # for logs only; never parsed
        return f"{self.tag or 'worker'} pid {self.pid} on {self.host}"


@dataclass(frozen=True)
class Lease:
    """What a worker holds while it runs a job: the right to write it, for one generation."""

    job_id: str
    worker: WorkerId | None
    gen: int


@dataclass
class Job:
    id: str
    owner: str
    status: str
    params: dict
    filename: str
    input_path: str
    input_size: int
    input_sha256: str
    input_format: str
    progress: float = 0.0
    stage: str | None = None
    attempts: int = 0
    worker: WorkerId | None = None
    lease_until: float | None = None
    lease_gen: int = 0
    peak_rss_mb: float | None = None
    error_code: str | None = None
    error_message: str | None = None
    artifacts: list = field(default_factory=list)
    warnings: list = field(default_factory=list)  # the report's warnings ({code, message, segment, wall})
    kind: str = "analysis"  # or "comparison" (of ref_a and ref_b)
    ref_a: str | None = None
    ref_b: str | None = None
    tower_id: str | None = None  # the report's, once an analysis succeeded
    created_at: float = 0.0
    started_at: float | None = None
    finished_at: float | None = None
    updated_at: float = 0.0

    @classmethod
    def from_row(cls, row: dict) -> "Job":
        d = {k: row[k] for k in _JOB_COLUMNS if k in row}
        for k in ("params", "artifacts", "warnings"):
            d[k] = json.loads(d[k])
        d["id"] = JobId(d["id"])
        host, pid, tag = row.get("worker_host"), row.get("worker_pid"), row.get("worker_tag")
        d["worker"] = WorkerId(host, int(pid), tag or "") if host is not None and pid is not None else None
        return cls(**d)

    def to_row(self) -> dict:
        d = {k: getattr(self, k) for k in _JOB_COLUMNS}
        for k in ("params", "artifacts", "warnings"):
            d[k] = json.dumps(d[k])
        w = self.worker
        d.update(worker_host=w and w.host, worker_pid=w and w.pid, worker_tag=w and w.tag)
        return d

    @property
    def lease(self) -> Lease:
        return Lease(self.id, self.worker, self.lease_gen)


_JOB_COLUMNS = tuple(f.name for f in fields(Job) if f.name != "worker")
