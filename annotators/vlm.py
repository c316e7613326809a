"""VLM backends: each annotator question asked of a model behind the OpenAI-compatible chat API.

The prompts are the text files in ``annotators/prompts/`` (a system part, then the user part
after a ``---- user ----`` line, with ``$name`` placeholders). Replies are JSON objects checked
against the question's schema; the schema is also sent as ``response_format`` where the server
supports it. A reply that does not parse (no JSON object, a field missing or of the wrong type:
``MalformedReply``) is asked again like a 5xx, within ``max_retries``. Work runs on one thread
pool of ``concurrency`` per annotator, kept for the whole run with its threads' HTTP and SQLite
connections; ``close()`` shuts the pool down and closes them all. Every reply that parsed is
cached (``annotators.cache``), so a rerun asks nothing. A unit whose request or reply still
failed becomes ``Verdict(failed=True, reason=...)`` (the answerer, which returns text, gives ""
and records the reason in ``failures``; the judge gives 0) and the other units go on.
"""
from __future__ import annotations

import logging
import re
import string
import threading
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

from pipeline.world.scene import CATEGORIES

from pipeline.world.scene import MAX_ANSWER_CHARS
from .base import (QA, VISIBILITY_LABELS, Answerer, CounterfactualChecker, Judge, QAGenerator,
                   QAVerifier, Verdict, View, VisibilityAnnotator)
from .cache import ResponseCache
from .client import ChatClient, MalformedReply, VLMError, encode_image, parse_json_reply, strip_thinking
from .config import AnnotatorConfig

log = logging.getLogger("annotators.vlm")

USER_MARK = "---- user ----"

SCHEMAS = {
    "visibility": {"type": "object", "additionalProperties": False, "required": ["visibility", "reason"],
                   "properties": {"visibility": {"type": "string", "enum": list(VISIBILITY_LABELS)},
                                  "reason": {"type": "string"}}},
    "qa_generation": {"type": "object", "additionalProperties": False, "required": ["qa"],
                      "properties": {"qa": {"type": "array", "items": {
                          "type": "object", "additionalProperties": False,
                          "required": ["category", "question", "answer", "reasoning"],
                          "properties": {"category": {"type": "string", "enum": list(CATEGORIES)},
                                         "question": {"type": "string"},
                                         "answer": {"type": "string", "maxLength": MAX_ANSWER_CHARS},
                                         "reasoning": {"type": "string"}}}}}},
    "qa_verification": {"type": "object", "additionalProperties": False, "required": ["verified", "reason"],
                        "properties": {"verified": {"type": "boolean"}, "reason": {"type": "string"}}},
    "counterfactual": {"type": "object", "additionalProperties": False,
                       "required": ["answerable", "answer", "reason"],
                       "properties": {"answerable": {"type": "boolean"}, "answer": {"type": "string"},
                                      "reason": {"type": "string"}}},
    "answer": {"type": "object", "additionalProperties": False, "required": ["answer"],
               "properties": {"answer": {"type": "string"}}},
}


def load_prompt(name: str) -> tuple[string.Template, string.Template]:
    """(system, user) templates of ``annotators/prompts/NAME.txt``."""
    text = resources.files("annotators").joinpath("prompts", f"{name}.txt").read_text(encoding="utf-8")
    if USER_MARK not in text:
        raise ValueError(f"annotators/prompts/{name}.txt: missing the '{USER_MARK}' line")
    system, user = text.split(USER_MARK, 1)
    return string.Template(system.strip()), string.Template(user.strip())


def _require(obj: dict, key: str, kind):
    if key not in obj or not isinstance(obj[key], kind):
        raise MalformedReply(f"malformed reply: field {key!r} missing or not "
                             f"{kind.__name__ if isinstance(kind, type) else kind}")
    return obj[key]


def _parse_bool(key: str):
    def parse(text: str) -> dict:
        r = parse_json_reply(text)
        _require(r, key, bool)
        return r
    return parse


def parse_answer(text: str) -> str:
    return str(_require(parse_json_reply(text), "answer", str)).strip()[:MAX_ANSWER_CHARS]


def _category_name(target) -> str:
    return target.category.replace("_", " ")


class _VLMBackend:
    """Shared machinery: prompt, images, cache, the thread pool (one for the annotator's life)."""

    def __init__(self, cfg: AnnotatorConfig, cache_path: Path | None = None):
        self.cfg = cfg
        self.source = cfg.source
        self.cache = ResponseCache(cache_path) if cache_path is not None else None
        self.client = ChatClient(cfg, self.cache)
        self._prompts: dict[str, tuple[string.Template, string.Template]] = {}
        self._lock = threading.Lock()
        self._pool: ThreadPoolExecutor | None = None

    def __getstate__(self):
        d = self.__dict__.copy()
        d.pop("_lock"), d.pop("_pool")
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._lock = threading.Lock()
        self._pool = None

    def close(self) -> None:
        """Shut the thread pool down and close every HTTP and SQLite connection it opened."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)
        self.client.close()
        if self.cache is not None:
            self.cache.close()

    @property
    def stats(self) -> dict:
        return dict(self.client.stats)

    def _ask(self, prompt: str, fields: dict, views: list[View], schema_name: str | None, parse):
        """Ask one prompt about ``views``; ``parse(text)`` validates the reply (only replies it
        accepts are cached) and gives the value returned."""
        if prompt not in self._prompts:
            self._prompts[prompt] = load_prompt(prompt)
        system, user = self._prompts[prompt]
        images = [encode_image(v.rgb, self.cfg.jpeg_quality) for v in views]
        schema = SCHEMAS.get(schema_name) if schema_name else None
        return self.client.complete(system.substitute(fields), user.substitute(fields), images,
                                    schema, schema_name or prompt, parse)

    def _map(self, fn, items: list) -> list:
        if len(items) <= 1 or self.cfg.concurrency == 1:
            return [fn(x) for x in items]
        with self._lock:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=self.cfg.concurrency,
                                                thread_name_prefix=f"{type(self).__name__}")
            pool = self._pool
        return list(pool.map(fn, items))

    def _verdict(self, fn):
        """Wrap ``fn(item) -> Verdict`` so a VLMError becomes a failed Verdict."""
        def run(item):
            try:
                return fn(item)
            except VLMError as e:
                log.warning("%s: %s failed: %s", self.source, type(self).__name__, e)
                return Verdict.failure(str(e), self.source)
        return run


_VIS_ALIASES = {"full": "fully", "fully visible": "fully", "partial": "partially",
                "partially visible": "partially", "not visible": "invisible",
                "fully invisible": "invisible"}


def parse_visibility(text: str) -> dict:
    r = parse_json_reply(text)
    label = str(_require(r, "visibility", str)).strip().lower()
    label = _VIS_ALIASES.get(label, label)
    if label not in VISIBILITY_LABELS:
        raise MalformedReply(f"malformed reply: visibility {label!r} is not one of {VISIBILITY_LABELS}")
    return {"visibility": label, "reason": str(r.get("reason", ""))[:300]}


class VLMVisibility(_VLMBackend, VisibilityAnnotator):
    def classify(self, views: list[View]) -> list[Verdict]:
        def one(v: View) -> Verdict:
            r = self._ask("visibility", {"target_category": _category_name(v.target)}, [v],
                          "visibility", parse_visibility)
            label = r["visibility"]
            return Verdict(ok=label != "invisible", label=label, source=self.source, reason=r["reason"])
        return self._map(self._verdict(one), views)


class VLMQAGenerator(_VLMBackend, QAGenerator):
    """QA from the terminal view. Pairs with an unknown category or an answer over 32 characters
    are dropped (and counted in the view's log line), the rest get ids ``VIEW#vlmN``."""

    def generate(self, views: list[View]) -> list[list[QA] | Verdict]:
        def one(v: View):
            items = self._ask("qa_generation", {"target_category": _category_name(v.target)}, [v],
                              "qa_generation", lambda t: _require(parse_json_reply(t), "qa", list))
            out, dropped = [], 0
            for i, it in enumerate(items):
                if not isinstance(it, dict):
                    dropped += 1
                    continue
                cat, q, a = it.get("category"), it.get("question"), it.get("answer")
                if cat not in CATEGORIES or not isinstance(q, str) or not q.strip() \
                        or not isinstance(a, str) or not a.strip() or len(a.strip()) > MAX_ANSWER_CHARS:
                    dropped += 1
                    continue
                out.append(QA(id=f"{v.view_id}#vlm{i}", category=cat, question=q.strip(),
                              answer=a.strip(), reasoning=str(it.get("reasoning", "")).strip()))
            if dropped:
                log.info("%s: %s: dropped %d generated pairs (category or answer length)",
                         self.source, v.view_id, dropped)
            return out

        def run(v):
            try:
                return one(v)
            except VLMError as e:
                log.warning("%s: QA generation failed for %s: %s", self.source, v.view_id, e)
                return Verdict.failure(str(e), self.source)
        return self._map(run, views)


class VLMQAVerifier(_VLMBackend, QAVerifier):
    def verify(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        def one(item) -> Verdict:
            v, qa = item
            r = self._ask("qa_verification", {"target_category": _category_name(v.target),
                                              "question": qa.question, "reasoning": qa.reasoning,
                                              "answer": qa.answer}, [v], "qa_verification",
                          _parse_bool("verified"))
            ok = r["verified"]
            return Verdict(ok=ok, label="verified" if ok else "rejected", source=self.source,
                           reason=str(r.get("reason", ""))[:300])
        return self._map(self._verdict(one), items)


class VLMCounterfactual(_VLMBackend, CounterfactualChecker):
    def answerable(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        def one(item) -> Verdict:
            v, qa = item
            r = self._ask("counterfactual", {"target_category": _category_name(v.target),
                                             "question": qa.question}, [v], "counterfactual",
                          _parse_bool("answerable"))
            ok = r["answerable"]
            return Verdict(ok=ok, label=str(r.get("answer", ""))[:MAX_ANSWER_CHARS] if ok else "",
                           source=self.source, reason=str(r.get("reason", ""))[:300])
        return self._map(self._verdict(one), items)


class VLMAnswerer(_VLMBackend, Answerer):
    """Answers from the view (or blind). A failed unit answers "" and is listed in ``failures``."""

    def __init__(self, cfg: AnnotatorConfig, cache_path: Path | None = None):
        super().__init__(cfg, cache_path)
        self.failures: list[tuple[int, str]] = []

    def answer(self, items: list[tuple[View | None, str]]) -> list[str]:
        self.failures = []

        def one(idx_item):
            i, (v, question) = idx_item
            try:
                prompt, views = ("answer_blind", []) if v is None else ("answer", [v])
                return self._ask(prompt, {"question": question}, views, "answer", parse_answer)
            except VLMError as e:
                with self._lock:
                    self.failures.append((i, str(e)))
                return ""
        return self._map(one, list(enumerate(items)))


_SCORE = re.compile(r"(?<![\d.])([1-5])(?!\d|\.\d)")


def parse_score(text: str) -> int:
    """The judge's integer: a JSON ``score``, else the first standalone digit 1-5 in the reply."""
    t = strip_thinking(text)
    if "{" in t:
        try:
            obj = parse_json_reply(t)
            s = obj.get("score")
            if isinstance(s, int) and 1 <= s <= 5:
                return s
        except VLMError:
            pass
    m = _SCORE.search(t)
    if not m:
        raise MalformedReply(f"malformed reply: no score 1-5 in {t[:60]!r}")
    return int(m.group(1))


class VLMJudge(_VLMBackend, Judge):
    """A 1-5 judge asked with ``prompts/judge.txt`` (text only); 0 for an item it failed."""

    def __init__(self, cfg: AnnotatorConfig, cache_path: Path | None = None):
        super().__init__(cfg, cache_path)
        self.name = self.source
        self.failures: list[tuple[int, str]] = []

    def score(self, items: list[tuple[str, str, str]]) -> list[int]:
        self.failures = []

        def one(idx_item):
            i, (q, ref, cand) = idx_item
            try:
                return self._ask("judge", {"question": q, "reference": ref, "candidate": cand}, [],
                                 None, parse_score)
            except VLMError as e:
                with self._lock:
                    self.failures.append((i, str(e)))
                return 0
        return self._map(one, list(enumerate(items)))
