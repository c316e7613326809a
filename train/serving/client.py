"""The client side of the policy protocol (``protocol``): one connection to a policy server.

It connects within ``connect_timeout_s`` and reads the server's metadata; each request waits at
most ``reply_timeout_s`` for its reply. A connection lost mid-request (the server restarted, a
network blip) is reopened and the request sent again, ``retries`` times: a request carries its
seed, so asking twice gives the same reply from a deterministic policy. Every failure is one
``PolicyServerError`` naming the server and what went wrong. The connection is read in the
calling thread (``link.Link``: no thread of its own); pings that came while it was idle are
answered before the next request is sent, and a connection the server dropped meanwhile (say, by
its keepalive) is reopened then.
"""
from __future__ import annotations

import socket

from websockets.exceptions import ConnectionClosed

from . import protocol

CONNECT_TIMEOUT_S = 10.0
REPLY_TIMEOUT_S = 120.0     # a first request may wait for a model to warm up on its device


class PolicyServerError(RuntimeError):
    pass


class PolicyServerLost(PolicyServerError):
    """A server that answered earlier went away and could not be reached again (it stopped or
    was killed): not the same failure as one that was never there."""


class PolicyClient:
    def __init__(self, url: str, api_key: str | None = None, connect_timeout_s: float = CONNECT_TIMEOUT_S,
                 reply_timeout_s: float = REPLY_TIMEOUT_S, retries: int = 1):
        if not url.startswith(("ws://", "wss://")):
            raise PolicyServerError(f"{url}: a policy server address is ws://HOST:PORT")
        self.url, self.api_key = url, api_key
        self.connect_timeout_s, self.reply_timeout_s, self.retries = connect_timeout_s, reply_timeout_s, retries
        self._ws = None
        self.metadata: dict = {}
        self._connect()

    def _connect(self) -> None:
        from websockets.client import ClientProtocol
        from websockets.exceptions import InvalidHandshake, InvalidStatus, InvalidURI
        from websockets.uri import parse_uri

        from .link import Link
        try:
            uri = parse_uri(self.url)
        except InvalidURI as e:
            raise PolicyServerError(f"{self.url}: cannot connect ({e})") from None
        try:
            sock = socket.create_connection((uri.host, uri.port), timeout=self.connect_timeout_s)
        except OSError as e:
            raise PolicyServerError(f"{self.url}: cannot connect ({e.strerror or e or type(e).__name__})") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, True)
        if uri.secure:
            import ssl
            sock = ssl.create_default_context().wrap_socket(sock, server_hostname=uri.host)
        ws = ClientProtocol(uri, max_size=None)         # no extension offered: frames go uncompressed
        request = ws.connect()
        if self.api_key:
            request.headers["Authorization"] = f"Api-Key {self.api_key}"
        ws.send_request(request)
        try:
            link = Link(sock, ws)
            link.handshake(self.connect_timeout_s)
            if ws.handshake_exc is not None:
                raise ws.handshake_exc
            meta = protocol.unpackb(link.recv(timeout=self.connect_timeout_s))
        except InvalidStatus as e:
            sock.close()
            status = e.response.status_code
            if status in (401, 403):
                raise PolicyServerError(f"{self.url}: the server refused the API key (HTTP {status}); "
                                        f"{'it is wrong' if self.api_key else 'none was sent'} "
                                        "(set $FGEQA_POLICY_API_KEY)") from None
            raise PolicyServerError(f"{self.url}: the server refused the connection (HTTP {status})") from None
        except TimeoutError:
            sock.close()
            raise PolicyServerError(f"{self.url}: no handshake and metadata within {self.connect_timeout_s:g} s "
                                    "of connecting") from None
        except (OSError, InvalidHandshake, ConnectionClosed) as e:
            sock.close()
            raise PolicyServerError(f"{self.url}: cannot connect ({e or type(e).__name__})") from None
        except protocol.ProtocolError as e:
            link.close()
            raise PolicyServerError(f"{self.url}: metadata: {e}") from None
        self._ws, self.metadata = link, meta if isinstance(meta, dict) else {}

    def request(self, msg: dict) -> dict:
        """Send one request, return the server's reply (a map)."""
        data = protocol.packb(msg)
        lost = None         # why the connection that served earlier is gone
        for attempt in range(self.retries + 1):
            try:
                if self._ws is None:
                    try:
                        self._connect()
                    except PolicyServerError as e:
                        if lost is None:
                            raise
                        raise PolicyServerLost(f"{self.url}: the connection was lost ({lost}) and the server "
                                               f"cannot be reached again ({str(e).removeprefix(self.url + ': ')})"
                                               ) from None
                self._ws.poll()             # pings and a close that came while idle
                self._ws.send(data)
                reply = self._ws.recv(timeout=self.reply_timeout_s)
                break
            except TimeoutError:
                self._ws.abort()
                self._ws = None
                lost = f"no reply within {self.reply_timeout_s:g} s"
                if attempt == self.retries:
                    raise PolicyServerError(f"{self.url}: no reply within {self.reply_timeout_s:g} s") from None
            except (ConnectionClosed, OSError) as e:
                self._ws = None
                if isinstance(e, ConnectionClosed) and e.rcvd is not None and e.rcvd.code == 1009:
                    raise PolicyServerError(f"{self.url}: the server refused a message of {len(data)} bytes "
                                            "as too big (close 1009)") from None
                lost = str(e) or type(e).__name__
                if attempt == self.retries:
                    raise PolicyServerLost(f"{self.url}: connection lost ({lost}); reconnected "
                                           f"{self.retries} time(s)") from None
        if isinstance(reply, str):
            raise PolicyServerError(f"{self.url}: the server says: {reply}")
        try:
            return protocol.unpackb(reply)
        except protocol.ProtocolError as e:
            raise PolicyServerError(f"{self.url}: reply: {e}") from None

    @property
    def server(self) -> str:
        """How a message names the server: its address, and its policy's name where it sends one."""
        name = self.metadata.get("policy")
        return f"{self.url} (policy {name!r})" if isinstance(name, str) and name else self.url

    def act(self, observation: dict):
        """The (H, 7) action chunk for the evaluation's observation dict."""
        msg = protocol.observation_message(observation)
        reply = self.request(msg)
        try:
            return protocol.read_actions(reply, f"{self.server}: reply to step {msg['step']}")
        except protocol.ProtocolError as e:
            raise PolicyServerError(str(e)) from None

    def answer(self, rgb, question: str) -> str:
        reply = self.request(protocol.answer_message(rgb, question))
        try:
            return protocol.read_answer(reply, f"{self.url}: reply")
        except protocol.ProtocolError as e:
            raise PolicyServerError(str(e)) from None

    def close(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            finally:
                self._ws = None
