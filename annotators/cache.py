"""A persistent response cache for the VLM backend: SQLite in WAL mode, safe across processes.

Keyed by the request body as sent (``request_key``): the model, the system and user prompt, the
images, the sampling fields (temperature, max_tokens) and the ``response_format`` with its schema,
or its absence. Every field that can change a reply is in the key by construction, and a field
added to the request later joins it; only the transport (endpoint, headers, timeouts) is not. A
rerun or a resumed stage finds every reply here and makes no request. Only model replies that
parsed are stored; nothing from the request headers (the API key) ever reaches the file.
"""
from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import threading
import time
from pathlib import Path


def request_key(body: dict) -> str:
    """The cache key of a chat-completions request body (the JSON object POSTed)."""
    blob = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(blob.encode()).hexdigest()


_BUSY_WAIT_S = 60.0


def _switch_to_wal(con: sqlite3.Connection) -> None:
    """Put the file in WAL mode. SQLite can answer "database is locked" to this switch at once,
    without waiting on the busy timeout, while another process is creating the same file or
    switching it too; so it is retried here until the same deadline."""
    deadline = time.monotonic() + _BUSY_WAIT_S
    while True:
        try:
            con.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as e:
            if "locked" not in str(e) or time.monotonic() > deadline:
                raise
            time.sleep(0.02)


class ResponseCache:
    """``get(key) -> str | None`` and ``put(key, model, reply)``; one connection per thread, all
    of them closed by ``close()`` (a later call opens new ones)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._open: list[sqlite3.Connection] = []
        self.hits = 0
        self.misses = 0
        self._count_lock = threading.Lock()
        con = self._con()
        con.execute("CREATE TABLE IF NOT EXISTS responses (key TEXT PRIMARY KEY, model TEXT NOT NULL,"
                    " reply TEXT NOT NULL, created REAL NOT NULL)")

    def _con(self) -> sqlite3.Connection:
        con = getattr(self._local, "con", None)
        if con is None:
            con = sqlite3.connect(self.path, timeout=_BUSY_WAIT_S, isolation_level=None,
                                  check_same_thread=False)
            _switch_to_wal(con)
            con.execute("PRAGMA synchronous=NORMAL")
            self._local.con = con
            with self._count_lock:
                self._open.append(con)
        return con

    def __getstate__(self):  # picklable for process pools: connections and locks are per process
        d = self.__dict__.copy()
        d.pop("_local"), d.pop("_count_lock"), d.pop("_open")
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._local = threading.local()
        self._open = []
        self._count_lock = threading.Lock()

    def get(self, key: str) -> str | None:
        row = self._con().execute("SELECT reply FROM responses WHERE key = ?", (key,)).fetchone()
        with self._count_lock:
            if row is None:
                self.misses += 1
            else:
                self.hits += 1
        return row[0] if row else None

    def put(self, key: str, model: str, reply: str) -> None:
        self._con().execute("INSERT OR REPLACE INTO responses (key, model, reply, created) VALUES (?, ?, ?, ?)",
                            (key, model, reply, time.time()))

    # -- moving replies between caches (a worker without the run folder, ``pipeline.executors``) --
    def mark(self) -> int:
        """A position in the cache: ``rows_since(mark)`` gives what was stored after it."""
        return self._con().execute("SELECT COALESCE(MAX(rowid), 0) FROM responses").fetchone()[0]

    def rows_since(self, mark: int = 0) -> list[tuple[str, str, str, float]]:
        return self._con().execute("SELECT key, model, reply, created FROM responses WHERE rowid > ? ORDER BY rowid",
                                   (mark,)).fetchall()

    def add_rows(self, rows) -> None:
        """Store replies taken from another cache (one transaction)."""
        con = self._con()
        with con:
            con.execute("BEGIN")
            con.executemany("INSERT OR REPLACE INTO responses (key, model, reply, created) VALUES (?, ?, ?, ?)",
                            [tuple(r) for r in rows])

    def __len__(self) -> int:
        return self._con().execute("SELECT COUNT(*) FROM responses").fetchone()[0]

    def close(self) -> None:
        """Close every thread's connection."""
        with self._count_lock:
            cons, self._open = self._open, []
            self._local = threading.local()
        for con in cons:
            con.close()
