"""A persistent response cache for the VLM backend: SQLite in WAL mode, safe across processes.

Keyed by the request's meaning, not its transport: model, a hash of the prompt text, the sha256
of each image and of the requested JSON schema (and the temperature). A rerun or a resumed stage
finds every reply here and makes no request. Only model replies that parsed are stored; nothing
from the request headers (the API key) ever reaches the file.
"""
from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import threading
import time
from pathlib import Path


def request_key(model: str, prompt: str, image_hashes: list[str], schema: dict | None,
                temperature: float) -> str:
    blob = json.dumps({"model": model,
                       "prompt": hashlib.sha256(prompt.encode()).hexdigest(),
                       "images": list(image_hashes),
                       "schema": hashlib.sha256(json.dumps(schema, sort_keys=True).encode()).hexdigest()
                       if schema is not None else None,
                       "temperature": float(temperature)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


class ResponseCache:
    """``get(key) -> str | None`` and ``put(key, model, reply)``; one connection per thread."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self.hits = 0
        self.misses = 0
        self._count_lock = threading.Lock()
        con = self._con()
        con.execute("CREATE TABLE IF NOT EXISTS responses (key TEXT PRIMARY KEY, model TEXT NOT NULL,"
                    " reply TEXT NOT NULL, created REAL NOT NULL)")

    def _con(self) -> sqlite3.Connection:
        con = getattr(self._local, "con", None)
        if con is None:
            con = sqlite3.connect(self.path, timeout=60.0, isolation_level=None,
                                  check_same_thread=False)
            con.execute("PRAGMA journal_mode=WAL")
            con.execute("PRAGMA synchronous=NORMAL")
            con.execute("PRAGMA busy_timeout=60000")
            self._local.con = con
        return con

    def __getstate__(self):  # picklable for process pools: connections and locks are per process
        d = self.__dict__.copy()
        d.pop("_local"), d.pop("_count_lock")
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._local = threading.local()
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
        con = getattr(self._local, "con", None)
        if con is not None:
            con.close()
            self._local.con = None
