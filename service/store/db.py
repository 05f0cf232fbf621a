"""The store's connections and transactions over either DB-API driver: ``?`` placeholders
rewritten for psycopg, dict rows from both, SQLite in WAL mode with a writer lock per
transaction (``BEGIN IMMEDIATE``), PostgreSQL with row locks (``FOR UPDATE SKIP LOCKED``)."""

from __future__ import annotations

import sqlite3
import threading
from contextlib import contextmanager
from typing import Any

# SQLite: a writer waits this long for the lock (claims and heartbeats of every worker share it;
# a transaction holds it for milliseconds, so 30 s means the disk is stuck)
SQLITE_BUSY_S = 30


class _Cursor:
    """Placeholder translation and dict rows for both drivers."""

    def __init__(self, cur, pg: bool):
        self.cur, self.pg = cur, pg

    def execute(self, sql: str, args: tuple = ()):
        if self.pg:
            sql = sql.replace("?", "%s")
        self.cur.execute(sql, args)

    def fetchone(self) -> dict[str, Any] | None:
        r = self.cur.fetchone()
        return None if r is None else dict(r)

    def fetchall(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.cur.fetchall()]

    @property
    def rowcount(self) -> int:
        return self.cur.rowcount

    def columns(self) -> set[str]:
        """The column names of the last SELECT."""
        return {d[0] for d in self.cur.description or ()}


# Idle connections a store keeps for its next transactions (each transaction borrows one and
# gives it back): more threads at once open more, and those beyond this are closed when
# given back, so the open files stay bounded whatever the threads do (a connection per
# thread, never closed, leaked one SQLite file and its -wal for every thread that ended).
POOL_IDLE = 4


class Database:
    """Transactions on a SQLite file (``sqlite:///path``) or a PostgreSQL database, over a
    small pool of connections shared by the process's threads."""

    def __init__(self, url: str):
        self.url = url
        self.pg = url.startswith(("postgresql://", "postgres://"))
        self._idle: list = []
        self._lock = threading.Lock()

    def _connect(self):
        if self.pg:
            import psycopg  # PostgreSQL mode only: the embedded store needs no driver
            from psycopg.rows import dict_row

            return psycopg.connect(self.url, autocommit=False, row_factory=dict_row)
        path = self.url.removeprefix("sqlite:///")
        conn = sqlite3.connect(path, timeout=SQLITE_BUSY_S, isolation_level=None, check_same_thread=False)
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")  # an accepted job survives a power cut
        conn.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_S * 1000}")
        return conn

    def _borrow(self):
        with self._lock:
            if self._idle:
                return self._idle.pop()
        return self._connect()

    def _give_back(self, conn, healthy: bool) -> None:
        if healthy:
            with self._lock:
                if len(self._idle) < POOL_IDLE:
                    self._idle.append(conn)
                    return
        conn.close()

    @contextmanager
    def tx(self):
        """One transaction: commit when the block ends, roll back when it raises."""
        conn = self._borrow()
        healthy = False
        try:
            if self.pg:
                try:
                    with conn.cursor() as cur:
                        yield _Cursor(cur, True)
                    conn.commit()
                except BaseException:
                    conn.rollback()
                    raise
            else:
                cur = conn.cursor()
                cur.execute("BEGIN IMMEDIATE")  # one writer at a time: claims are atomic
                try:
                    yield _Cursor(cur, False)
                    cur.execute("COMMIT")
                except BaseException:
                    cur.execute("ROLLBACK")
                    raise
            healthy = True
        finally:
            self._give_back(conn, healthy)

    def close(self) -> None:
        """Close the idle connections."""
        with self._lock:
            idle, self._idle = self._idle, []
        for conn in idle:
            conn.close()
