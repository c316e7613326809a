"""A websocket policy server (openpi's protocol, ``protocol``) for any ``Served`` policy.

It binds loopback unless told otherwise; with an API key it refuses, at the handshake (HTTP
401), every client that does not send ``Authorization: Api-Key KEY`` (openpi's client header);
a message over ``max_message_bytes`` closes that connection (websocket close code 1009); a
message that breaks the protocol gets a text reply naming the key and the connection stays
open. Policy calls are serialised (one model, any number of clients). Each request is logged
on the ``fgeqa.serve`` logger: peer, kind, step, seed, size and time.
"""
from __future__ import annotations

import hmac
import http
import logging
import socket
import threading
import time
import traceback

from . import protocol

log = logging.getLogger("fgeqa.serve")
NEEDS = ("websockets", "msgpack")     # what serving imports beside numpy (per connection, lazily)
OPEN_TIMEOUT_S = 10.0       # a client has this long to complete the opening handshake


class Served:
    """What the server serves. ``act`` gets the observation as ``protocol.read_observation``
    gives it and returns the (H, 7) action chunk; ``answer`` is asked only when ``answers``."""

    name = "policy"
    answers = False
    horizon: int | None = None

    def reset(self, observation: dict) -> None:
        """Called with an episode's first observation (``step`` 0), before ``act``."""

    def act(self, observation: dict):
        raise NotImplementedError

    def answer(self, rgb, question: str) -> str:
        raise NotImplementedError

    def metadata(self) -> dict:
        return protocol.metadata(self.name, self.answers, self.horizon)


class PolicyServer:
    """``with PolicyServer(served, port=0) as srv:`` serves in a background thread (``srv.port``
    is the bound port); ``serve_forever()`` serves in the calling thread.

    Each connection is served by a thread of its own that reads the request, runs the policy and
    sends the reply itself (``link.Link``: no hand-off between threads on the way)."""

    def __init__(self, served: Served, host: str = "127.0.0.1", port: int = 8000, api_key: str | None = None,
                 max_message_bytes: int = protocol.MAX_MESSAGE_BYTES):
        self.served, self.api_key, self.max_message_bytes = served, api_key, max_message_bytes
        self._lock = threading.Lock()
        self._meta = protocol.packb(served.metadata())
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        self._socket = socket.create_server((host, port), family=family)
        self.host, self.port = self._socket.getsockname()[:2]
        self._wake_r, self._wake_w = socket.socketpair()     # shutdown() wakes serve_forever through it
        self._open: dict[socket.socket, threading.Thread] = {}
        self._lock_open = threading.Lock()
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _refusal(self, request, peer: str):
        """An HTTP 401 response when an API key is wanted and not given, else None."""
        if not self.api_key:
            return None
        given = request.headers.get("Authorization", "")
        if hmac.compare_digest(given.encode(), f"Api-Key {self.api_key}".encode()):
            return None
        log.warning("%s refused: %s API key", peer, "wrong" if given else "no")
        return http.HTTPStatus.UNAUTHORIZED, ("missing or wrong API key "
                                              "(send the header 'Authorization: Api-Key KEY')\n")

    def _connection(self, sock: socket.socket, peer: str) -> None:
        from websockets.server import ServerProtocol

        from .link import ConnectionClosed, Link
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, True)
        ws = ServerProtocol(max_size=self.max_message_bytes)   # no extension accepted: no compression
        link = Link(sock, ws)
        try:
            request = link.handshake(OPEN_TIMEOUT_S)
            refusal = self._refusal(request, peer)
            ws.send_response(ws.reject(*refusal) if refusal else ws.accept(request))
            link.flush()
            if ws.handshake_exc is not None or refusal:
                link.close()
                return
            log.info("%s connected", peer)
            link.send(self._meta)
            self._serve(link, peer)
        except ConnectionClosed as e:
            rcvd = e.rcvd
            if rcvd is not None and rcvd.code not in (1000, 1001):
                log.warning("%s closed: %s %s", peer, rcvd.code, rcvd.reason)
            elif e.sent is not None and e.sent.code == 1009:
                log.warning("%s refused: a message over the limit (close 1009)", peer)
            log.info("%s disconnected", peer)
        except (OSError, TimeoutError) as e:
            log.warning("%s dropped: %s", peer, e or type(e).__name__)
        finally:
            sock.close()
            with self._lock_open:
                self._open.pop(sock, None)

    def _serve(self, link, peer: str) -> None:
        while True:
            message = link.recv()
            t0 = time.perf_counter()
            kind, detail, reply = self._reply(message)
            link.send(reply)
            log.info("%s %s%s %d B in, %.1f ms", peer, kind, detail, len(message), 1000 * (time.perf_counter() - t0))

    def _reply(self, message) -> tuple[str, str, bytes | str]:
        if isinstance(message, str):
            return "error", "", "fgeqa-policy error: send binary msgpack messages, not text"
        try:
            msg = protocol.unpackb(message)
            if isinstance(msg, dict) and msg.get("request") == protocol.ANSWER_REQUEST:
                if not self.served.answers:
                    raise protocol.ProtocolError(f"policy {self.served.name!r} gives no answers (metadata 'answers': false)")
                rgb, question = protocol.read_answer_request(msg)
                with self._lock:
                    answer = self.served.answer(rgb, question)
                return "answer", "", protocol.packb({"answer": str(answer)})
            obs = protocol.read_observation(msg)
            with self._lock:
                if obs["step"] == 0:
                    self.served.reset(obs)
                actions = self.served.act(obs)
            return "act", f" step={obs['step']} seed={obs['seed']}", protocol.packb(protocol.actions_reply(actions))
        except protocol.ProtocolError as e:
            log.warning("bad request: %s", e)
            return "error", "", f"fgeqa-policy error: {e}"
        except Exception:
            log.exception("policy %r failed", self.served.name)
            return "error", "", f"fgeqa-policy error: policy {self.served.name!r} failed:\n{traceback.format_exc()}"

    def serve_forever(self) -> None:
        import selectors
        with selectors.DefaultSelector() as sel:
            sel.register(self._socket, selectors.EVENT_READ)
            sel.register(self._wake_r, selectors.EVENT_READ)
            while True:
                ready = {key.fileobj for key, _ in sel.select()}
                if self._wake_r in ready:
                    return
                try:
                    sock, addr = self._socket.accept()
                except OSError:
                    continue
                thread = threading.Thread(target=self._connection, args=(sock, _peer(addr)), daemon=True,
                                          name=f"fgeqa-serve {_peer(addr)}")
                with self._lock_open:
                    self._open[sock] = thread
                thread.start()

    def close(self, timeout: float = 10.0) -> None:
        """Stop accepting, end the open connections (their clients see the connection drop) and
        wait for their threads: a thread still inside the policy when the interpreter finalises
        can abort the process (SIGABRT from native code) instead of letting it exit 0."""
        try:
            self._wake_w.send(b"x")
        except OSError:             # closed already
            pass
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._wake_r.close()
            self._wake_w.close()
            self._thread = None
        self._socket.close()
        with self._lock_open:
            open_now = dict(self._open)
        for sock in open_now:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        deadline = time.monotonic() + timeout
        for thread in open_now.values():
            thread.join(max(0.0, deadline - time.monotonic()))

    def __enter__(self) -> "PolicyServer":
        self._thread = threading.Thread(target=self.serve_forever, name="fgeqa-serve", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _peer(addr) -> str:
    try:
        return f"{addr[0]}:{addr[1]}"
    except (TypeError, IndexError):
        return "?"


def missing_dependency(modules=NEEDS) -> str | None:
    """The first of ``modules`` this Python cannot import, as one line for the user, else None.
    A server checks before it binds: an import that fails later, inside a connection's thread,
    would drop every client without a word after "serving" was printed."""
    import importlib
    import sys
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as e:
            return (f"{name} cannot be imported by {sys.executable} ({e}): install it in this Python "
                    f"(pip install {name.split('.')[0]})")
    return None


def serve_until_interrupted(server, what: str) -> int:
    """Print where ``server`` listens and serve until Ctrl-C or SIGTERM (shared by the servers)."""
    import signal
    import sys

    def stop(*_):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    print(f"serving {what} on {server.url}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        server.close()
    return 0


def setup_logging(quiet: bool) -> None:
    import logging
    logging.basicConfig(level=logging.WARNING if quiet else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
