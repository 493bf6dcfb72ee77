"""What every response carries and every request must respect, before a route sees it.

- Security headers: a Content-Security-Policy that allows only the server's own scripts, styles
  and connections (so injected markup cannot run), no framing, no MIME sniffing, no referrer,
  and ``Cache-Control: no-store`` on the API (a shared computer keeps no participant's answers).
  API responses also say how long the server took (``Server-Timing: app;dur=<ms>``, from the
  request's arrival at the app to its answer), so a client can tell server time from network.
- A closed CORS policy: no ``Access-Control-Allow-*`` header is ever sent, so a browser refuses
  to let another origin's page read the API; a preflight from elsewhere gets 403.
- Bodies: at most ``max_body_bytes`` (413 otherwise, counted as it is read, so a missing or
  false Content-Length does not help), and JSON only (415 for another content type).

One pure ASGI middleware does all three: it holds no state between requests.

A second one, :class:`AdminGate`, keeps the experimenter's area shut: a request under
``/api/admin/`` without the experimenter token gets 401 before anything of it is read (a
malformed body included), each refusal is logged with the client's address, and an address
that keeps guessing is answered 429 for a while.
"""

from __future__ import annotations

import hmac
import json
import logging
import time

SECURITY_HEADERS = (
    (
        b"content-security-policy",
        b"default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        b"connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
        b"frame-ancestors 'none'",
    ),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
)
NO_STORE = (b"cache-control", b"no-store")
WITH_BODY = {"POST", "PUT", "PATCH", "DELETE"}


async def _send_error(send, status: int, detail: str, retry_after: int | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if retry_after is not None:
        headers.append((b"retry-after", str(retry_after).encode()))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


class SecurityMiddleware:
    def __init__(self, app, max_body_bytes: int):
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path: str = scope["path"]
        api = path.startswith("/api/")
        arrived = time.perf_counter()

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                headers = [
                    (k, v) for k, v in message.get("headers", []) if not k.startswith(b"access-")
                ]
                headers += SECURITY_HEADERS
                if api:
                    headers.append(NO_STORE)
                    took = (time.perf_counter() - arrived) * 1000
                    headers.append((b"server-timing", b"app;dur=%.2f" % took))
                message = {**message, "headers": headers}
            await send(message)

        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        method = scope["method"]
        if method == "OPTIONS" and b"origin" in headers:
            return await _send_error(
                send_with_headers, 403, "cross-origin requests are not allowed"
            )
        if api and method in WITH_BODY:
            error = self._check_body_headers(headers)
            if error:
                return await _send_error(send_with_headers, *error)
            body = await self._read_body(receive)
            if body is None:
                return await _send_error(send_with_headers, 413, self._too_large())
            receive = _replay(body, receive)
        await self.app(scope, receive, send_with_headers)

    def _too_large(self) -> str:
        return f"request body larger than {self.max_body_bytes} bytes"

    def _check_body_headers(self, headers: dict) -> tuple[int, str] | None:
        length = headers.get(b"content-length")
        if length is not None:
            try:
                size = int(length)
            except ValueError:
                return 400, "Content-Length is not a number"
            if size > self.max_body_bytes:
                return 413, self._too_large()
        has_body = (length is not None and length != b"0") or b"transfer-encoding" in headers
        kind = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
        if has_body and kind != b"application/json":
            shown = kind.decode("latin-1") or "none"
            return 415, f"send the body as application/json (Content-Type was {shown})"
        return None

    async def _read_body(self, receive) -> bytes | None:
        """The whole body, or None once it grows past the limit."""
        chunks, seen = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return b"".join(chunks)
            chunk = message.get("body", b"")
            seen += len(chunk)
            if seen > self.max_body_bytes:
                return None
            chunks.append(chunk)
            if not message.get("more_body", False):
                return b"".join(chunks)


def _replay(body: bytes, receive):
    sent = False

    async def replayed():
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()  # after the body: the disconnect, when it comes

    return replayed


log = logging.getLogger("corridor")

ADMIN_PREFIX = "/api/admin/"


def bearer(authorization: str | None) -> str | None:
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return None


def admin_token_ok(authorization: bytes | None, token: str) -> bool:
    """Whether an ``Authorization`` header (its raw bytes) carries the experimenter token,
    compared in constant time. As bytes: ``compare_digest`` refuses str with non-ASCII
    characters; the header's bytes are what was sent, and the token is UTF-8."""
    sent = bearer(authorization.decode("latin-1")) if authorization else None
    return bool(sent) and hmac.compare_digest(sent.encode("latin-1"), token.encode())


class AdminGate:
    """401 for an experimenter's route without the token, before the route reads anything.

    Wrong tokens are counted per client address in a fixed window; past ``limit`` of them the
    address gets 429 until the window ends, whatever it sends (per process: on several workers
    each counts its own). Each refusal is logged, so that a guessing client shows up.
    """

    def __init__(self, app, token: str, limit: int = 20, window_seconds: float = 60.0):
        self.app, self.token = app, token
        self.limit, self.window = limit, window_seconds
        self._failures: dict[str, tuple[float, int]] = {}

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or not scope["path"].startswith(ADMIN_PREFIX):
            return await self.app(scope, receive, send)
        client = (scope.get("client") or ("unknown", 0))[0]
        now = time.monotonic()
        start, failures = self._failures.get(client, (now, 0))
        if now - start >= self.window:
            start, failures = now, 0
        if failures >= self.limit:
            wait = max(1, int(start + self.window - now) + 1)
            return await _send_error(
                send, 429, f"too many wrong experimenter tokens; wait {wait} s", wait
            )
        headers = dict(scope.get("headers", []))
        if admin_token_ok(headers.get(b"authorization"), self.token):
            return await self.app(scope, receive, send)
        if len(self._failures) > 10_000:  # many addresses: forget those whose window ended
            self._failures = {k: v for k, v in self._failures.items() if now - v[0] < self.window}
        self._failures[client] = (start, failures + 1)
        log.warning(
            "experimenter route %s %s refused: token missing or wrong, from %s",
            scope["method"], scope["path"], client,
        )  # fmt: skip
        await _send_error(
            send, 401, "experimenter token missing or wrong (Authorization: Bearer <token>)"
        )
