"""A loopback OpenAI-compatible chat-completions server for tests and benchmarks.

A real ``ThreadingHTTPServer`` on 127.0.0.1 (port 0) that answers ``POST /v1/chat/completions``
from ground truth registered per image (keyed by the sha256 of the JPEG bytes the client sends),
so a backend that works against it works against vLLM, SGLang or Ollama. It tells the question
asked from the requested JSON schema's name, or (without one) from the output format the prompt
asks for.

Faults, injected per request: ``timeout`` (sleep ``seconds`` before replying), ``429`` (with
``retry_after``), ``500`` / ``503``, ``malformed`` (a reply that is not JSON), ``bad_body`` (an
HTTP body that is not JSON), ``echo_auth`` (HTTP 401 whose message echoes the Authorization
header), ``drop`` (close the connection without answering), ``fenced`` (JSON
inside a Markdown code fence with chatter: must still parse), ``missing_field`` (the reply's JSON
object without its first field), ``wrong_type`` (every value of the reply's JSON object made a
number). ``garble_every = N`` makes every Nth reply malformed. ``json_schema=False`` makes the
server reject ``response_format`` with HTTP 400, as some servers do.

It counts requests (in total and per question), connections (``connections_opened``, and
``open_connections`` now) and records every ``Authorization`` header.

Usage::

    with VLMServer() as srv:
        srv.register(jpeg_bytes, visibility="fully", answers={"What ...?": "K7X 3PL"})
        srv.inject("429", times=2, retry_after=0.05)
        cfg = AnnotatorConfig(backend="vlm", model="test-vl", endpoint=srv.endpoint)
"""
from __future__ import annotations

import base64
import hashlib
import json
import re
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from annotators.answers import same_answer
from annotators.judges import offline_score

TASKS = ("visibility", "qa_generation", "qa_verification", "counterfactual", "answer", "judge")


@dataclass
class Fault:
    kind: str
    times: int = 1
    match: str = ""           # only requests whose image sha256 or prompt text contains this
    model: str = ""           # only requests for this model
    seconds: float = 0.0      # for timeout
    retry_after: float | None = None


@dataclass
class Truth:
    """What an image shows, for the server to answer from."""

    visibility: str = "invisible"
    qa: list[dict] = field(default_factory=list)            # {"category", "question", "answer", "reasoning"}
    answers: dict[str, str] = field(default_factory=dict)   # question -> answer the image supports


def task_of(body: dict, text: str) -> str:
    rf = body.get("response_format") or {}
    name = (rf.get("json_schema") or {}).get("name", "")
    if name in TASKS:
        return name
    if '"visibility":' in text:
        return "visibility"
    if '{"qa":' in text:
        return "qa_generation"
    if '"verified":' in text:
        return "qa_verification"
    if '"answerable":' in text:
        return "counterfactual"
    if "\nReference:" in text:
        return "judge"
    if '"answer":' in text:
        return "answer"
    return "unknown"


def _field(text: str, name: str) -> str:
    m = re.search(rf"^{name}: (.*)$", text, re.M)
    return m.group(1).strip() if m else ""


class VLMServer:
    def __init__(self, latency_s: float = 0.0, json_schema: bool = True, model: str = "test-vl"):
        self.latency_s = latency_s
        self.json_schema = json_schema
        self.model = model
        self.truth: dict[str, Truth] = {}
        self.faults: list[Fault] = []
        self.requests = 0
        self.by_task: dict[str, int] = {}
        self.auth_headers: list[str] = []
        self.bodies: list[dict] = []
        self.keep_bodies = True
        self.truth_fn = None      # optional: callable(jpeg_bytes) -> Truth | None for unregistered images
        self.garble_every = 0     # > 0: every Nth reply (by request number) is malformed
        self.connections_opened = 0
        self.open_connections = 0
        self._lock = threading.Lock()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- registration -------------------------------------------------------------------------
    def register(self, image: bytes | str, **truth) -> str:
        """Ground truth for an image (JPEG bytes or their sha256). Returns the sha256."""
        sha = image if isinstance(image, str) else hashlib.sha256(image).hexdigest()
        self.truth[sha] = Truth(**truth)
        return sha

    def inject(self, kind: str, times: int = 1, match: str = "", seconds: float = 0.0,
               retry_after: float | None = None, model: str = "") -> None:
        with self._lock:
            self.faults.append(Fault(kind, times, match, model, seconds, retry_after))

    def reset_counts(self) -> None:
        with self._lock:
            self.requests = 0
            self.by_task = {}
            self.auth_headers = []
            self.bodies = []

    # -- lifecycle ------------------------------------------------------------------------------
    @property
    def endpoint(self) -> str:
        assert self._httpd is not None, "server not started"
        return f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"

    def start(self, port: int = 0) -> "VLMServer":
        """Serve on ``port`` (0: a free one); a stopped server can start again on its old port."""
        server = self

        class Handler(_Handler):
            srv = server

        class Httpd(ThreadingHTTPServer):
            daemon_threads = True
            request_queue_size = 256
            allow_reuse_address = True

        self._httpd = Httpd(("127.0.0.1", port), Handler)
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        daemon=True)
        self._thread.start()
        return self

    @property
    def port(self) -> int:
        assert self._httpd is not None, "server not started"
        return self._httpd.server_address[1]

    def stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- answering ------------------------------------------------------------------------------
    def _take_fault(self, shas: list[str], text: str, model: str = "") -> Fault | None:
        with self._lock:
            for f in self.faults:
                if f.times > 0 and (not f.match or f.match in text or f.match in shas) \
                        and (not f.model or f.model == model):
                    f.times -= 1
                    return f
        return None

    def _truth(self, sha: str, jpeg: bytes) -> Truth:
        t = self.truth.get(sha)
        if t is None and self.truth_fn is not None:
            t = self.truth_fn(jpeg)
        return t or Truth()

    def answer(self, task: str, system: str, user: str, images: list[tuple[str, bytes]]) -> str:
        """The model's reply text for one request, from the registered ground truth."""
        t = self._truth(*images[0]) if images else Truth()
        q = _field(user, "Question")
        if task == "visibility":
            return json.dumps({"visibility": t.visibility, "reason": f"the target is {t.visibility} visible"})
        if task == "qa_generation":
            return json.dumps({"qa": t.qa})
        if task == "qa_verification":
            truth = t.answers.get(q)
            ok = truth is not None and same_answer(truth, _field(user, "Answer"))
            return json.dumps({"verified": ok, "reason": "matches the image" if ok else "not supported"})
        if task == "counterfactual":
            truth = t.answers.get(q)
            return json.dumps({"answerable": truth is not None, "answer": truth or "",
                               "reason": "visible" if truth else "the detail is not visible"})
        if task == "answer":
            return json.dumps({"answer": t.answers.get(q, "unknown") if images else "unknown"})
        if task == "judge":
            return str(offline_score(_field(user, "Reference"), _field(user, "Candidate"), q))
        return "I do not understand the request."


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    srv: VLMServer

    def log_message(self, format, *args):  # quiet
        pass

    def setup(self):          # one handler per connection: setup when accepted, finish when closed
        super().setup()
        with self.srv._lock:
            self.srv.connections_opened += 1
            self.srv.open_connections += 1

    def finish(self):
        try:
            super().finish()
        finally:
            with self.srv._lock:
                self.srv.open_connections -= 1

    def _send(self, status: int, payload: bytes, headers: dict | None = None) -> None:
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(payload)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(payload)
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True

    def do_POST(self):
        srv = self.srv
        length = int(self.headers.get("Content-Length", "0"))
        raw = self.rfile.read(length)
        if not self.path.rstrip("/").endswith("/chat/completions"):
            self._send(404, b'{"error": {"message": "not found"}}')
            return
        try:
            body = json.loads(raw)
            messages = body["messages"]
        except (ValueError, KeyError):
            self._send(400, b'{"error": {"message": "invalid request body"}}')
            return
        system, user, images = "", "", []
        for m in messages:
            content = m.get("content")
            parts = content if isinstance(content, list) else [{"type": "text", "text": content or ""}]
            for p in parts:
                if p.get("type") == "text":
                    if m.get("role") == "system":
                        system += p["text"]
                    else:
                        user += p["text"]
                elif p.get("type") == "image_url":
                    url = p["image_url"]["url"]
                    jpeg = base64.b64decode(url.split(",", 1)[1])
                    images.append((hashlib.sha256(jpeg).hexdigest(), jpeg))
        task = task_of(body, system + "\n" + user)
        with srv._lock:
            srv.requests += 1
            garble = srv.garble_every > 0 and srv.requests % srv.garble_every == 0
            srv.by_task[task] = srv.by_task.get(task, 0) + 1
            srv.auth_headers.append(self.headers.get("Authorization", ""))
            if srv.keep_bodies:
                srv.bodies.append({"task": task, "user": user, "n_images": len(images),
                                   "response_format": body.get("response_format"),
                                   "model": body.get("model")})
        if not srv.json_schema and "response_format" in body:
            self._send(400, b'{"error": {"message": "response_format json_schema is not supported"}}')
            return
        fault = srv._take_fault([s for s, _ in images], system + "\n" + user, body.get("model", ""))
        if srv.latency_s:
            time.sleep(srv.latency_s)
        content = srv.answer(task, system, user, images)
        if garble and fault is None:
            fault = Fault("malformed")
        if fault is not None:
            if fault.kind == "timeout":
                time.sleep(fault.seconds)
            elif fault.kind in ("429", "500", "503"):
                headers = {"Retry-After": f"{fault.retry_after:g}"} if fault.retry_after is not None else {}
                self._send(int(fault.kind), b'{"error": {"message": "injected"}}', headers)
                return
            elif fault.kind == "malformed":
                content = "Sure! I think it looks " + content.replace("{", "(").replace("}", ")")
            elif fault.kind == "echo_auth":   # a careless server that echoes the credentials
                msg = json.dumps({"error": {"message": f"invalid key {self.headers.get('Authorization', '')}"}})
                self._send(401, msg.encode())
                return
            elif fault.kind == "bad_body":
                self._send(200, b"<html>upstream error</html>")
                return
            elif fault.kind == "drop":
                self.close_connection = True
                try:
                    self.connection.shutdown(2)
                except OSError:
                    pass
                return
            elif fault.kind in ("missing_field", "wrong_type"):
                obj = json.loads(content)
                if fault.kind == "missing_field":
                    obj.pop(next(iter(obj)))
                else:
                    obj = {k: 0 for k in obj}
                content = json.dumps(obj)
            elif fault.kind == "fenced":
                content = "Here is the result:\n```json\n" + content + "\n```\nHope this helps."
        reply = {"id": f"chatcmpl-{srv.requests}", "object": "chat.completion", "created": int(time.time()),
                 "model": body.get("model", srv.model),
                 "choices": [{"index": 0, "finish_reason": "stop",
                              "message": {"role": "assistant", "content": content}}],
                 "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}
        self._send(200, json.dumps(reply).encode())


# -- synthetic views for annotator tests ---------------------------------------------------------

def synthetic_view(index: int, legible: tuple[str, ...] = ("plate",), visible_fraction: float = 0.9,
                   pixels: int = 800, view_id: str | None = None):
    """A View of a car target with two evidence parts (plate text, crate count) and a distinct
    image (random blocks seeded by ``index``); ``legible`` names the parts legible in it."""
    import numpy as np

    from annotators.base import View
    from pipeline.geometry import Camera, Pose
    from pipeline.world.evidence import PartEvidence, TargetEvidence
    from pipeline.world.scene import EvidencePart, Target

    parts = [
        EvidencePart("plate", "Text Recognition", "plate_text", "K7X 3PL", "target_00", "plate",
                     (0.0, -2.0, 0.5), (0.0, -1.0, 0.0),
                     facts={"object": "car", "part": "rear licence plate"}),
        EvidencePart("crates", "Object Counting", "crate_count", "3", "target_00", "bed",
                     (0.0, 0.0, 1.2), (0.0, 0.0, 1.0), facts={"object": "car", "items": "crates"}),
    ]
    target = Target("target_00", "car", "target_00", (0.0, 0.0, 0.7), (1.8, 4.2, 1.4), parts, colour="red")
    pe = {p.name: PartEvidence(p.name, p.category, 400 if p.name in legible else 20,
                               1.0, 12.0, 3.0, p.name in legible) for p in parts}
    ev = TargetEvidence("target_00", True, 1.0, visible_fraction, visible_fraction, pixels, 6.0, pe)
    rng = np.random.default_rng(index)
    rgb = np.kron(rng.integers(0, 255, (14, 14, 3), dtype=np.uint8), np.ones((16, 16, 1), np.uint8))
    return View(rgb=rgb, pose=Pose(0.0, -8.0, 3.0, 1.5708, -0.3), camera=Camera(), target=target,
                evidence=ev, view_id=view_id or f"test_scene/target_00/v{index}")
