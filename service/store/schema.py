"""The job table's SQL (one text for SQLite and PostgreSQL) and its migrations: the columns
a store made by an older version lacks are added when a process opens it."""

from __future__ import annotations

from service.store.db import Database

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    status TEXT NOT NULL,
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    stage TEXT,
    params TEXT NOT NULL,
    filename TEXT NOT NULL,
    input_path TEXT NOT NULL,
    input_size BIGINT NOT NULL,
    input_sha256 TEXT NOT NULL,
    input_format TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    worker_host TEXT,
    worker_pid INTEGER,
    worker_tag TEXT,
    lease_until DOUBLE PRECISION,
    lease_gen INTEGER NOT NULL DEFAULT 0,
    peak_rss_mb DOUBLE PRECISION,
    error_code TEXT,
    error_message TEXT,
    artifacts TEXT NOT NULL DEFAULT '[]',
    warnings TEXT NOT NULL DEFAULT '[]',
    created_at DOUBLE PRECISION NOT NULL,
    started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION,
    updated_at DOUBLE PRECISION NOT NULL
)
"""
_INDEX = "CREATE INDEX IF NOT EXISTS jobs_status_created ON jobs (status, created_at)"
_INDEX2 = "CREATE INDEX IF NOT EXISTS jobs_owner_created ON jobs (owner, created_at)"
# made after the migration (an older store gets tower_id there): a tower's history
_INDEX3 = "CREATE INDEX IF NOT EXISTS jobs_owner_tower ON jobs (owner, tower_id)"
# the fair claim's per-owner counts and latest start
_INDEX4 = "CREATE INDEX IF NOT EXISTS jobs_owner_status ON jobs (owner, status, started_at)"
# Columns the table gained since its first version: (name, definition) for ALTER TABLE on an older
# store. (A store from before worker_host/pid/tag keeps its unused ``worker`` text column.)
_ADDED = (
    ("lease_gen", "INTEGER NOT NULL DEFAULT 0"),
    ("peak_rss_mb", "DOUBLE PRECISION"),
    ("worker_host", "TEXT"),
    ("worker_pid", "INTEGER"),
    ("worker_tag", "TEXT"),
    ("warnings", "TEXT NOT NULL DEFAULT '[]'"),
    ("kind", "TEXT NOT NULL DEFAULT 'analysis'"),
    ("ref_a", "TEXT"),
    ("ref_b", "TEXT"),
    ("tower_id", "TEXT"),
)


def _columns(db: Database) -> set[str]:
    with db.tx() as cur:
        cur.execute("SELECT * FROM jobs WHERE 1 = 0")
        return cur.columns()


def create_or_migrate(db: Database) -> None:
    """Make the table and its indexes, or add the columns an older store lacks (processes
    starting together may race: the loser's ALTER fails and finds the column there)."""
    with db.tx() as cur:
        cur.execute(_SCHEMA)
        cur.execute(_INDEX)
        cur.execute(_INDEX2)
    for name, definition in _ADDED:
        if name in _columns(db):
            continue
        try:
            with db.tx() as cur:
                cur.execute(f"ALTER TABLE jobs ADD COLUMN {name} {definition}")
        except Exception:
            if name not in _columns(db):
                raise
    with db.tx() as cur:
        cur.execute(_INDEX3)
        cur.execute(_INDEX4)
