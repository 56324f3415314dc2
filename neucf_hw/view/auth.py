"""Who may use the view: a token (required off loopback) and same-origin browsers only.

The token comes as ``?token=`` on the first page load and is then kept in an HttpOnly cookie,
so the page's scripts, its WebSocket and its buttons carry it without the page knowing it. A
WebSocket or a POST from a page of another origin (another site open in the same browser) is
refused in every mode, token or not.
"""
from __future__ import annotations

import ipaddress
import secrets
from http.cookies import SimpleCookie
from typing import Optional
from urllib.parse import parse_qs, urlsplit

COOKIE = "neucf_view_token"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    return secrets.token_urlsafe(18)


def _headers(scope) -> dict[str, str]:
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}


def _presented(scope, headers: dict[str, str]) -> tuple[Optional[str], bool]:
    """(token, came in the query string)"""
    query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token")
    if query:
        return query[0], True
    cookie = SimpleCookie(headers.get("cookie", ""))
    return (cookie[COOKIE].value if COOKIE in cookie else None), False


def _same_origin(headers: dict[str, str]) -> bool:
    origin = headers.get("origin")
    if origin is None:  # not a browser page (curl, a script): nothing to forge
        return True
    return urlsplit(origin).netloc.lower() == headers.get("host", "").lower()


class ViewGuard:
    """ASGI middleware: 403 for cross-origin WebSockets and POSTs, 401 without the token (when one is set)."""

    def __init__(self, app, token: Optional[str]) -> None:
        self.app, self.token = app, token

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = _headers(scope)
        unsafe = scope["type"] == "websocket" or scope.get("method", "GET") not in ("GET", "HEAD")
        if unsafe and not _same_origin(headers):
            return await _refuse(scope, send, 403, "cross-origin request refused")
        if self.token is None:
            return await self.app(scope, receive, send)
        token, in_query = _presented(scope, headers)
        if token is None or not secrets.compare_digest(token.encode(), self.token.encode()):
            return await _refuse(scope, send, 401, "this view needs its token: open the URL printed by neucf")
        if not in_query or scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def send_with_cookie(message):
            if message["type"] == "http.response.start":
                cookie = f"{COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict"
                message = {**message, "headers": [*message.get("headers", []), (b"set-cookie", cookie.encode())]}
            await send(message)

        return await self.app(scope, receive, send_with_cookie)


async def _refuse(scope, send, status: int, text: str) -> None:
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 1008, "reason": text})
        return
    body = text.encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"text/plain; charset=utf-8"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
