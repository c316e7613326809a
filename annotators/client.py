"""A small client for the OpenAI-compatible chat-completions API (vLLM, SGLang, Ollama, hosted).

``ChatClient.complete(system, user, images, schema)`` sends ``POST {endpoint}/chat/completions``
with the images as base64 JPEG data URLs in ``image_url`` content parts and, when asked, a
``response_format`` of type ``json_schema``. A server that rejects ``response_format`` (HTTP 400
naming it) is remembered and asked again without it; replies are then parsed tolerantly.

Retries: timeouts, connection errors, 429 and 5xx, and malformed replies (a body that is not
JSON, or a reply the caller's ``parse`` rejects with ``MalformedReply``: no JSON object, a field
missing, a wrong type) are retried up to ``max_retries`` times with exponential backoff
(``backoff_s * 2**attempt``, capped at 30 s) times a jitter in [0.5, 1.5) derived from the
request key and the attempt (deterministic, no global random state); a ``Retry-After`` header,
when present, sets the delay instead (capped at 120 s). Only a reply that parsed is cached.

The API key is read from the environment variable named in the config at each request; it goes
into the ``Authorization`` header and nowhere else (not logs, not errors, not the cache).
Standard library only (``http.client``), one persistent connection per thread; ``close()`` closes
all of them.
"""
from __future__ import annotations

import base64
import email.utils
import hashlib
import http.client
import json
import logging
import os
import re
import socket
import threading
import time
import urllib.parse

import cv2
import numpy as np

from .cache import ResponseCache, request_key
from .config import AnnotatorConfig

log = logging.getLogger("annotators.vlm")

MAX_BACKOFF_S = 30.0
MAX_RETRY_AFTER_S = 120.0
RETRY_STATUSES = {408, 409, 425, 429, 500, 502, 503, 504}


class VLMError(Exception):
    """A request that ended without a usable reply; its message is the recorded reason."""


class MalformedReply(VLMError):
    """A reply that does not say what was asked (no JSON object, a field missing or of the wrong
    type): retried like a 5xx, never cached."""


def encode_image(rgb: np.ndarray, quality: int = 90) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes (what the backend sends, and what it hashes)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise VLMError("could not encode the image as JPEG")
    return buf.tobytes()


_THINK = re.compile(r"<think>.*?(</think>|$)", re.S)


def strip_thinking(text: str) -> str:
    return _THINK.sub("", text).strip()


def parse_json_reply(text: str) -> dict:
    """The first JSON object in a model's reply (code fences, chatter and a reasoning model's
    ``<think>...</think>`` block around it ignored)."""
    t = strip_thinking(text)
    if t.startswith("```"):
        t = t.split("\n", 1)[1] if "\n" in t else t[3:]
        t = t.rsplit("```", 1)[0]
    dec = json.JSONDecoder()
    for i, ch in enumerate(t):
        if ch == "{":
            try:
                obj, _end = dec.raw_decode(t, i)
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                return obj
    raise MalformedReply(f"malformed reply: no JSON object in {text[:80]!r}")


def _jitter(key: str, attempt: int) -> float:
    h = hashlib.sha256(f"{key}|{attempt}".encode()).digest()
    return 0.5 + int.from_bytes(h[:4], "big") / 2 ** 32


def _retry_after(value: str | None) -> float | None:
    if not value:
        return None
    try:
        return min(MAX_RETRY_AFTER_S, max(0.0, float(value)))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value).timestamp()
        return min(MAX_RETRY_AFTER_S, max(0.0, when - time.time()))
    except (TypeError, ValueError):
        return None


class _Retryable(Exception):
    def __init__(self, reason: str, delay: float | None = None):
        super().__init__(reason)
        self.delay = delay


class _SchemaRejected(Exception):
    """The server refused ``response_format``: ask the same again without it."""


class ChatClient:
    """One model at one endpoint; thread-safe; counts requests, retries and cache hits."""

    def __init__(self, cfg: AnnotatorConfig, cache: ResponseCache | None = None):
        if cfg.backend != "vlm":
            raise ValueError("backend: ChatClient needs backend vlm")
        self.cfg = cfg
        self.cache = cache
        url = urllib.parse.urlsplit(cfg.endpoint.rstrip("/"))
        self._https = url.scheme == "https"
        self._host = url.hostname or ""
        self._port = url.port or (443 if self._https else 80)
        self._path = (url.path or "") + "/chat/completions"
        if cfg.api_key_env and cfg.api_key_env not in os.environ:
            raise ValueError(f"api_key_env: environment variable {cfg.api_key_env} is not set")
        self._local = threading.local()
        self._open: set[http.client.HTTPConnection] = set()
        self._lock = threading.Lock()
        self.schema_supported = cfg.json_schema
        self.stats = {"requests": 0, "retries": 0, "cache_hits": 0, "failures": 0}

    def __getstate__(self):  # picklable for process pools: connections and locks are per process
        d = self.__dict__.copy()
        d.pop("_local"), d.pop("_lock"), d.pop("_open")
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._local = threading.local()
        self._open = set()
        self._lock = threading.Lock()

    # -- transport -------------------------------------------------------------------------
    def _connection(self) -> http.client.HTTPConnection:
        con = getattr(self._local, "con", None)
        if con is None:
            cls = http.client.HTTPSConnection if self._https else http.client.HTTPConnection
            con = cls(self._host, self._port, timeout=self.cfg.timeout_s)
            self._local.con = con
            with self._lock:
                self._open.add(con)
        return con

    def _drop_connection(self) -> None:
        con = getattr(self._local, "con", None)
        if con is not None:
            con.close()
            self._local.con = None
            with self._lock:
                self._open.discard(con)

    def close(self) -> None:
        """Close every thread's connection (a later request opens a new one)."""
        with self._lock:
            cons, self._open = list(self._open), set()
            self._local = threading.local()
        for con in cons:
            con.close()

    def _headers(self) -> dict:
        h = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.cfg.api_key_env:
            h["Authorization"] = "Bearer " + os.environ.get(self.cfg.api_key_env, "")
        return h

    def _scrub(self, text: str) -> str:
        """Error text from a server, with the API key masked should the server echo it."""
        key = os.environ.get(self.cfg.api_key_env, "") if self.cfg.api_key_env else ""
        return text.replace(key, "***") if len(key) >= 4 else text

    def _post(self, body: bytes) -> tuple[int, dict, bytes]:
        with self._lock:
            self.stats["requests"] += 1
        con = self._connection()
        try:
            con.request("POST", self._path, body=body, headers=self._headers())
            resp = con.getresponse()
            data = resp.read()
            headers = {k.lower(): v for k, v in resp.getheaders()}
            if headers.get("connection", "").lower() == "close":
                self._drop_connection()
            return resp.status, headers, data
        except (socket.timeout, TimeoutError) as e:
            self._drop_connection()
            raise _Retryable(f"timeout after {self.cfg.timeout_s:g} s") from e
        except (ConnectionError, http.client.HTTPException, OSError) as e:
            self._drop_connection()
            raise _Retryable(f"connection error: {type(e).__name__}") from e

    # -- one request -----------------------------------------------------------------------
    def _body(self, system: str, user: str, urls: list[str], schema: dict | None, name: str) -> dict:
        """The request as sent; the cache key hashes exactly this (``cache.request_key``)."""
        content = [{"type": "text", "text": user}]
        content += [{"type": "image_url", "image_url": {"url": u}} for u in urls]
        body = {"model": self.cfg.model, "temperature": self.cfg.temperature,
                "max_tokens": self.cfg.max_tokens,
                "messages": [{"role": "system", "content": system},
                             {"role": "user", "content": content}]}
        if schema is not None and self.schema_supported:
            body["response_format"] = {"type": "json_schema",
                                       "json_schema": {"name": name, "schema": schema, "strict": True}}
        return body

    def _once(self, body: dict) -> str:
        status, headers, data = self._post(json.dumps(body).encode())
        if status == 400 and "response_format" in body \
                and (b"response_format" in data or b"json_schema" in data):
            if self.schema_supported:
                log.info("%s: server does not support response_format json_schema; parsing replies",
                         self.cfg.model)
            self.schema_supported = False
            raise _SchemaRejected()
        if status in RETRY_STATUSES or status >= 500:
            raise _Retryable(f"HTTP {status}", _retry_after(headers.get("retry-after")))
        if status != 200:
            raise VLMError(f"HTTP {status}: {self._scrub(data[:200].decode('utf-8', 'replace'))}")
        try:
            reply = json.loads(data)
            content = reply["choices"][0]["message"]["content"]
        except (ValueError, KeyError, IndexError, TypeError) as e:
            raise _Retryable(f"malformed response body: {type(e).__name__}") from e
        if isinstance(content, list):  # some servers return content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str):
            raise _Retryable("malformed response body: message content is not text")
        return content

    def _cached(self, key: str, parse):
        """``(True, value)`` for a cached reply that parses, else ``(False, None)``."""
        if self.cache is None:
            return False, None
        hit = self.cache.get(key)
        if hit is None:
            return False, None
        try:
            value = parse(hit)
        except MalformedReply:   # stored before its parser changed: ask again
            return False, None
        with self._lock:
            self.stats["cache_hits"] += 1
        return True, value

    def complete(self, system: str, user: str, images: list[bytes], schema: dict | None,
                 name: str, parse=parse_json_reply):
        """The parsed reply (``parse(text)``); cached; raises VLMError with the reason on failure.

        ``parse`` raises ``MalformedReply`` for a reply that does not say what was asked: that
        attempt is retried like a 5xx, within ``max_retries``, and nothing is cached."""
        urls = ["data:image/jpeg;base64," + base64.b64encode(b).decode() for b in images]
        attempt = 0
        while True:
            body = self._body(system, user, urls, schema, name)
            key = request_key(body)
            hit, value = self._cached(key, parse)
            if hit:
                return value
            try:
                text = self._once(body)
                value = parse(text)
                break
            except _SchemaRejected:
                continue                  # the same request without response_format
            except (_Retryable, MalformedReply) as e:
                if attempt >= self.cfg.max_retries:
                    with self._lock:
                        self.stats["failures"] += 1
                    raise VLMError(f"{e} (gave up after {attempt + 1} attempts)") from None
                delay = getattr(e, "delay", None)
                if delay is None:
                    delay = min(MAX_BACKOFF_S, self.cfg.backoff_s * 2 ** attempt) * _jitter(key, attempt)
                log.warning("%s: %s; retry %d/%d in %.2f s", self.cfg.model, e, attempt + 1,
                            self.cfg.max_retries, delay)
                with self._lock:
                    self.stats["retries"] += 1
                time.sleep(delay)
                attempt += 1
            except VLMError:
                with self._lock:
                    self.stats["failures"] += 1
                raise
        if self.cache is not None:
            self.cache.put(key, self.cfg.model, text)
        return value
