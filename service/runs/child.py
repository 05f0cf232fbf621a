"""Processes that cannot outlive their parent, the child process one run works in, and how
the child's work becomes its result.

Linux only (the service's platform): ``PR_SET_PDEATHSIG`` makes the kernel SIGKILL a process
when its parent dies, even by SIGKILL, so a killed server leaves no worker behind and a killed
worker leaves no analysis behind. An analysis runs in a forked child with its own address
space cap (RLIMIT_AS), so its memory bomb is its own MemoryError and its CPU-bound,
GIL-holding code cannot starve the parent, which holds the job's lease.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import resource
import select
import signal
import sys
import traceback
from pathlib import Path
from typing import Callable

from analysis.errors import HBIMError
from service.settings import Settings

logger = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
# A child's report is a few hundred bytes; more is a bug, not a reason to grow the buffer.
MAX_MESSAGE_BYTES = 1 << 20


def die_with_parent(parent_pid: int) -> None:
    """SIGKILL this process when its parent exits; exit now if the parent is already gone
    (it died between our fork and this call)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        logger.warning(
            "prctl(PR_SET_PDEATHSIG) failed (errno %d): this process may outlive its parent", ctypes.get_errno()
        )
    if os.getppid() != parent_pid:
        os._exit(1)


def status_kb(field: str, pid: int | str = "self") -> int | None:
    """A ``/proc/<pid>/status`` field in kB (VmRSS, VmHWM, VmSize, VmPeak), None if absent."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return None


def start_time(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (field 22 of /proc/<pid>/stat):
    with the pid, it names one process even after pids are reused."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[19])


def cap_address_space(extra_mb: int) -> int | None:
    """Limit this process's address space to its current size plus ``extra_mb`` (0: no
    cap). Returns the limit in bytes."""
    if extra_mb <= 0:
        return None
    limit = (status_kb("VmSize") or 0) * 1024 + extra_mb * 1024 * 1024
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    return limit


class Child:
    """A forked child running ``work(send)``; ``send(dict)`` reports to the parent as one
    JSON line. The child dies with its parent and ends with ``os._exit`` (no atexit, no
    finalizer touching the parent's connections)."""

    def __init__(self, work: Callable[[Callable[[dict], None]], None]):
        parent = os.getpid()
        read_fd, write_fd = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child
            code = 70  # EX_SOFTWARE unless work returns
            try:
                os.close(read_fd)
                die_with_parent(parent)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                out = os.fdopen(write_fd, "w", buffering=1)
                work(lambda msg: out.write(json.dumps(msg) + "\n"))
                out.close()
                code = 0
            except BaseException:  # the parent learns of it from the exit status
                logger.exception("analysis process failed")
            finally:
                sys.stderr.flush()
                os._exit(code)
        os.close(write_fd)
        self.pid, self._fd, self._buf = pid, read_fd, b""
        self.eof = False  # the child closed its end: it has exited or is exiting
        self.exit_status: int | None = None
        self.maxrss_mb: float | None = None

    def poll(self, timeout: float) -> list[dict]:
        """The messages that arrive within ``timeout`` seconds; sets ``eof`` when the child
        has closed its end (after its last message)."""
        if self.eof:
            return []
        ready, _, _ = select.select([self._fd], [], [], timeout)
        if not ready:
            return []
        data = os.read(self._fd, 65536)
        if not data:
            self.eof = True
            return []
        self._buf += data
        if len(self._buf) > MAX_MESSAGE_BYTES:
            raise RuntimeError("the analysis process sent more than 1 MB of reports")
        *lines, self._buf = self._buf.split(b"\n")
        return [json.loads(line) for line in lines if line.strip()]

    def wait(self) -> None:
        """Reap the child (after ``eof`` or ``kill``), with its peak resident memory."""
        if self.exit_status is None:
            _, status, usage = os.wait4(self.pid, 0)
            self.exit_status, self.maxrss_mb = status, usage.ru_maxrss / 1024
            os.close(self._fd)

    def kill(self) -> None:
        """SIGKILL the child and reap it."""
        if self.exit_status is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.wait()

    def signal_name(self) -> str | None:
        """The signal that ended the child, if one did."""
        if self.exit_status is None or not os.WIFSIGNALED(self.exit_status):
            return None
        return signal.Signals(os.WTERMSIG(self.exit_status)).name


def child_result(work, what: str, oom_message: str) -> dict:
    """``work()``'s result dict, or the failure as one (an input's error code and message,
    out_of_memory, or internal_error with the trace in the log), with the child's peak RSS."""
    try:
        result = work()
    except HBIMError as exc:
        result = {"status": "failed", "code": exc.code, "message": exc.message}
    except MemoryError:
        result = {"status": "failed", "code": "out_of_memory", "message": oom_message}
    except Exception as exc:  # a bug: say so, keep the trace in the log
        logger.error("%s: internal error\n%s", what, traceback.format_exc())
        result = {
            "status": "failed",
            "code": "internal_error",
            "message": f"internal error ({type(exc).__name__}); the job's log has the details",
        }
    result["peak_rss_mb"] = round((status_kb("VmHWM") or 0) / 1024, 1)
    return result


def oom_message(settings: Settings, what: str) -> str:
    return (
        f"the {what} needed more memory than one job may use (HBIM_JOB_MEMORY_MB = {settings.JOB_MEMORY_MB}): "
        "raise voxel_size, split the cloud, or give jobs more memory"
    )
