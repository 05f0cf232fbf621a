"""A headless Chromium kept warm for the datasheet's PDF, driven over its DevTools pipe.

Printing with ``chromium --print-to-pdf`` costs a Chromium start (0.6-0.7 s here) on the
critical path of every export: the run waits for the print after the model files. A
:class:`Browser` is started when the analysis starts, so its start overlaps the analysis; the
print is then a page load and ``Page.printToPDF`` (0.4-0.6 s). The CLI uses it; the worker
does not (a browser held through an analysis adds its 0.3-0.5 GB, summed over its processes'
RSS, to every job's peak, where the cold print comes after the cloud is freed). The protocol runs over
``--remote-debugging-pipe``: JSON messages ending in a NUL byte, Chromium reading fd 3 and
writing fd 4 (the pipe Playwright uses). Whatever goes wrong (no Chromium, a crash, a
timeout), the print answers None and the HTML stays the datasheet, as with the cold print.

The browser runs with the job's hard address-space limit, not its soft cap (Chromium reserves
far more than it uses), in its own profile directory, with no network: the same flags as the
cold print. :meth:`Browser.close` always ends it; and Chromium ends when its DevTools pipe
closes, so an analysis child that is killed mid-run (the worker's timeout, the memory cap,
kill -9) takes its browser with it.
"""

from __future__ import annotations

import base64
import fcntl
import json
import logging
import os
import select
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from service.export.pages.page import CHROMIUM_FLAGS, PDF_TIMEOUT_S, _uncapped, chromium, kept_pdf

logger = logging.getLogger(__name__)

CLOSE_WAIT_S = 3.0  # Browser.close: then the process is killed
READ_BYTES = 1 << 20
# a page's print as --print-to-pdf makes it: the page's own @page size (A4), no header or footer
PRINT_PARAMS = {"preferCSSPageSize": True, "displayHeaderFooter": False, "printBackground": False}


FIRST_FREE_FD = 10


def _above(fd: int, low: int) -> int:
    """``fd`` moved to the lowest free descriptor at or above ``low``."""
    moved = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, low)
    os.close(fd)
    return moved


class DevToolsError(RuntimeError):
    """The browser answered with an error, closed its pipe, or did not answer in time."""


class Browser:
    """A headless Chromium started at once (not waited for); :meth:`print_pdf` prints one page
    in the background, :meth:`close` ends it. ``Browser.start()`` is None without a Chromium."""

    def __init__(self, exe: str):
        self.profile = tempfile.TemporaryDirectory(prefix="hbim-chromium-")
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        # Chromium's ends above 9 and close-on-exec, so that moving them onto 3 and 4 cannot
        # close one another, and only 3 and 4 reach Chromium (close_fds=False keeps its own two)
        to_chrome_r, from_chrome_w = (_above(fd, FIRST_FREE_FD) for fd in (to_chrome_r, from_chrome_w))
        cmd = [
            exe,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={self.profile.name}",
            "--remote-debugging-pipe",
            "--no-startup-window",
        ]

        def child() -> None:  # Chromium reads fd 3 and writes fd 4; every other descriptor closes at exec
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)
            _uncapped()

        try:
            self.proc = subprocess.Popen(
                cmd,
                close_fds=False,
                preexec_fn=child,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env={**os.environ, "HOME": self.profile.name},
            )
        finally:
            os.close(to_chrome_r)
            os.close(from_chrome_w)
        self._buf, self._next_id, self._lock, self._prints = b"", 0, threading.Lock(), []

    @classmethod
    def start(cls) -> "Browser | None":
        exe = chromium()
        if exe is None:
            return None
        try:
            return cls(exe)
        except OSError as exc:
            logger.warning("no warm Chromium (%s): the datasheet prints with its own", exc)
            return None

    # --- the protocol ------------------------------------------------------------------------
    def _send(self, method: str, params: dict | None = None, session: str | None = None) -> int:
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        data = json.dumps(msg).encode() + b"\0"
        while data:
            data = data[os.write(self._to_chrome, data) :]
        return self._next_id

    def _wait(self, wanted, deadline: float) -> dict:
        """The first message for which ``wanted(msg)`` holds, read until ``deadline``."""
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                msg = json.loads(raw)
                if wanted(msg):
                    return msg
            ready, _, _ = select.select([self._from_chrome], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                raise DevToolsError("Chromium did not answer in time")
            chunk = os.read(self._from_chrome, READ_BYTES)
            if not chunk:
                raise DevToolsError("Chromium closed its DevTools pipe")
            self._buf += chunk

    def _call(self, method: str, deadline: float, params: dict | None = None, session: str | None = None) -> dict:
        i = self._send(method, params, session)
        msg = self._wait(lambda m: m.get("id") == i, deadline)
        if "error" in msg:
            raise DevToolsError(f"{method}: {msg['error'].get('message', msg['error'])}")
        return msg.get("result", {})

    def _print(self, html_path: Path, pdf_path: Path) -> Path:
        deadline = time.monotonic() + PDF_TIMEOUT_S
        context = self._call("Target.createBrowserContext", deadline, {"disposeOnDetach": True})["browserContextId"]
        target = self._call("Target.createTarget", deadline, {"url": "about:blank", "browserContextId": context})
        session = self._call("Target.attachToTarget", deadline, {"targetId": target["targetId"], "flatten": True})
        sid = session["sessionId"]
        self._call("Page.enable", deadline, session=sid)
        self._call("Page.navigate", deadline, {"url": Path(html_path).resolve().as_uri()}, session=sid)
        self._wait(lambda m: m.get("method") == "Page.loadEventFired" and m.get("sessionId") == sid, deadline)
        data = self._call("Page.printToPDF", deadline, PRINT_PARAMS, session=sid)["data"]
        pdf_path.write_bytes(base64.b64decode(data))
        self._call("Target.disposeBrowserContext", deadline, {"browserContextId": context})
        return pdf_path

    # --- what the exporters use --------------------------------------------------------------
    def print_pdf(self, html_path: Path, pdf_path: Path) -> "WarmPrint":
        printing = WarmPrint(self, Path(html_path), Path(pdf_path))
        self._prints.append(printing)
        return printing

    def close(self) -> None:
        """End the browser: Browser.close, then kill after CLOSE_WAIT_S; a print still running
        ends on the closed pipe and is waited for before the pipe's descriptors are closed
        (never closed under a reader); the profile removed."""
        if self.proc is None:
            return
        try:
            self._send("Browser.close")
            self.proc.wait(timeout=CLOSE_WAIT_S)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        for printing in self._prints:
            printing.join(CLOSE_WAIT_S)
        for fd in (self._to_chrome, self._from_chrome):
            try:
                os.close(fd)
            except OSError:
                pass
        self.proc = None
        self.profile.cleanup()


class WarmPrint:
    """One page printing in a :class:`Browser`, in a thread (the protocol's reads and writes
    only: nothing is imported there); the interface of ``page.PdfPrint``."""

    def __init__(self, browser: Browser, html_path: Path, pdf_path: Path):
        self.pdf_path, self._out, self._browser = pdf_path, None, browser
        self._thread = threading.Thread(target=self._run, args=(html_path,), daemon=True, name="hbim-pdf")
        self._thread.start()

    def _run(self, html_path: Path) -> None:
        try:
            with self._browser._lock:
                self._out = self._browser._print(html_path, self.pdf_path)
        except (DevToolsError, OSError, ValueError, KeyError) as exc:
            logger.warning("the datasheet's PDF was not printed: %s", exc)

    def result(self) -> Path | None:
        self._thread.join(PDF_TIMEOUT_S)
        return kept_pdf(self.pdf_path, self._out is not None)

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)

    def cancel(self) -> None:
        """The caller failed: the browser is closed (which ends the print) and no PDF kept."""
        self._browser.close()
        self.pdf_path.unlink(missing_ok=True)
