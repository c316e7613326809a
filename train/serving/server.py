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
import threading
import time
import traceback

from . import protocol

log = logging.getLogger("fgeqa.serve")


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
    is the bound port); ``serve_forever()`` serves in the calling thread."""

    def __init__(self, served: Served, host: str = "127.0.0.1", port: int = 8000, api_key: str | None = None,
                 max_message_bytes: int = protocol.MAX_MESSAGE_BYTES):
        from websockets.sync.server import serve
        self.served, self.api_key = served, api_key
        self._lock = threading.Lock()
        self._meta = protocol.packb(served.metadata())
        self._server = serve(self._handle, host, port, max_size=max_message_bytes, compression=None,
                             process_request=self._check_key if api_key else None)
        self.host, self.port = self._server.socket.getsockname()[:2]
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _check_key(self, connection, request):
        given = request.headers.get("Authorization", "")
        if not hmac.compare_digest(given.encode(), f"Api-Key {self.api_key}".encode()):
            log.warning("%s refused: %s API key", _peer(connection), "wrong" if given else "no")
            return connection.respond(http.HTTPStatus.UNAUTHORIZED, "missing or wrong API key "
                                      "(send the header 'Authorization: Api-Key KEY')\n")
        return None

    def _handle(self, connection) -> None:
        from websockets.exceptions import ConnectionClosed
        peer = _peer(connection)
        log.info("%s connected", peer)
        try:
            connection.send(self._meta)
            for message in connection:
                t0 = time.perf_counter()
                kind, detail, reply = self._reply(message)
                connection.send(reply)
                log.info("%s %s%s %d B in, %.1f ms", peer, kind, detail, len(message),
                         1000 * (time.perf_counter() - t0))
        except ConnectionClosed as e:
            rcvd = e.rcvd
            if rcvd is not None and rcvd.code not in (1000, 1001):
                log.warning("%s closed: %s %s", peer, rcvd.code, rcvd.reason)
            elif e.sent is not None and e.sent.code == 1009:
                log.warning("%s refused: a message over the limit (close 1009)", peer)
        log.info("%s disconnected", peer)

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
        self._server.serve_forever()

    def close(self) -> None:
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def __enter__(self) -> "PolicyServer":
        self._thread = threading.Thread(target=self._server.serve_forever, name="fgeqa-serve", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _peer(connection) -> str:
    try:
        host, port = connection.remote_address[:2]
        return f"{host}:{port}"
    except Exception:
        return "?"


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
