"""Who may talk to ``vomkit view``: Host and Origin checks, and the token.

Every HTTP request, the WebSocket upgrade included, passes :func:`check_request` before
trame sees it (an aiohttp middleware, :func:`middleware`). A request is refused (403) when

- its ``Host`` header is not an address this viewer is served under: the loopback names
  (``127.0.0.1``, ``localhost``, ``[::1]``) at the served port, the bound host when it is
  not loopback, and the names given with ``--allow-origin HOST[:PORT]``. Checking ``Host``
  defeats DNS rebinding: a page of ``evil.example`` re-pointed at 127.0.0.1 still sends
  ``Host: evil.example``;
- it carries an ``Origin`` header (browsers send it on every WebSocket upgrade and on
  cross-site requests) that is not one of those addresses: a page of another site cannot
  drive the viewer through the user's browser;
- the policy holds a token (always beyond loopback, with ``--token`` on loopback) and the
  request shows none of: ``?token=...``, ``Authorization: token ...``, or the cookie the
  viewer sets on the first page load that carried the token (so the page's scripts and its
  WebSocket, which do not repeat the query string, are let in too).

Every response carries headers that keep other sites out of the page
(:func:`security_headers`): a ``Content-Security-Policy`` that lets the page load and
connect to the viewer's own origin only, ``frame-ancestors`` and ``X-Frame-Options`` so
that no page of another origin (another local port included) can frame it and have the
user click in it. ``vomkit.show`` is framed by the notebook: its policy names the loopback
origins a notebook is served from instead (:data:`NOTEBOOK_FRAME_ANCESTORS`).

The checks are pure functions of strings (:func:`allowed`, :func:`token_ok`); only
:func:`middleware` imports aiohttp.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import re
import secrets
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

from ..errors import ParameterError

#: Host names that always mean this machine.
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
#: Bind addresses that listen on every interface.
WILDCARD_HOSTS = ("", "0.0.0.0", "::")
TOKEN_PARAM = "token"
COOKIE_PREFIX = "vomkit-view-"
_DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}
#: The page's content security policy, less ``frame-ancestors``: scripts, styles, images,
#: fonts and connections from the viewer's own origin only. trame compiles the page's
#: templates in the browser (``unsafe-eval``) and its index page holds one inline script;
#: frames arrive as ``blob:`` images (which scripts may read back).
CONTENT_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval'; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "connect-src 'self' blob:; worker-src 'self' blob:; object-src 'none'; base-uri 'self'; "
    "form-action 'self'"
)
#: Who may frame ``vomkit.show``'s page: a notebook served from this machine (JupyterLab,
#: Notebook, VS Code's webviews).
NOTEBOOK_FRAME_ANCESTORS = (
    "http://127.0.0.1:*",
    "http://localhost:*",
    "http://[::1]:*",
    "https://127.0.0.1:*",
    "https://localhost:*",
    "https://[::1]:*",
    "vscode-webview:",
)
_HOSTNAME = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.-]{0,252}[A-Za-z0-9])?")


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
    except ValueError:
        return False
    return True


def is_loopback(host: str) -> bool:
    """Whether ``host`` is one of :data:`LOOPBACK_NAMES`. Any other address, even another
    loopback one such as 127.0.0.2, counts as reachable from elsewhere (it needs a token):
    the rule stays one a user can read off the command line."""
    return host.strip("[]").lower() in LOOPBACK_NAMES


@dataclass(frozen=True)
class AccessPolicy:
    """What a request must show. ``addresses``: the ``(host, port)`` pairs the viewer may be
    reached under (host lower-case, IPv6 without brackets); ``port``: the served port;
    ``token``: the secret every request must prove, or None (loopback without ``--token``)."""

    addresses: frozenset[tuple[str, int]]
    port: int
    token: str | None = None
    #: Origins besides the viewer's own that may frame the page (none for ``vomkit view``).
    frame_ancestors: tuple[str, ...] = ()

    @property
    def cookie_name(self) -> str:
        """One cookie per served port (browsers share cookies across ports)."""
        return f"{COOKIE_PREFIX}{self.port}"

    @property
    def cookie_value(self) -> str:
        """An HMAC of the token: the cookie never holds the token itself."""
        assert self.token is not None
        return hmac.new(self.token.encode(), b"vomkit-view-cookie", hashlib.sha256).hexdigest()


def split_address(text: str, default_port: int | None) -> tuple[str, int] | None:
    """``host[:port]`` (IPv6 in brackets) -> (lower-case host, port), or None if malformed
    or without a port when ``default_port`` is None."""
    try:
        parts = urlsplit("//" + text.strip())
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    if not host or parts.path or parts.query or parts.fragment or parts.username is not None:
        return None
    if not (_HOSTNAME.fullmatch(host) or (":" in host and _is_ip(host))):
        return None
    port = default_port if port is None else port
    return None if port is None else (host.lower(), port)


def origin_address(origin: str) -> tuple[str, int] | None:
    """An ``Origin`` header (``scheme://host[:port]``) -> (host, port), or None (``null``,
    malformed, a path or an unknown scheme)."""
    try:
        parts = urlsplit(origin.strip())
    except ValueError:
        return None
    if parts.scheme not in _DEFAULT_PORTS or parts.path not in ("", "/"):
        return None
    return split_address(parts.netloc, _DEFAULT_PORTS[parts.scheme])


def allowed(origin: str | None, host: str | None, policy: AccessPolicy) -> bool:
    """Whether a request with these ``Origin`` (None: absent) and ``Host`` headers is
    addressed to this viewer. A missing ``Host`` is refused."""
    if host is None:
        return False
    where = split_address(host, 80)
    if where is None or where not in policy.addresses:
        return False
    if origin is None:
        return True
    return origin_address(origin) in policy.addresses


def parse_cookies(header: str | None) -> dict[str, str]:
    """A ``Cookie`` header -> name: value (the first of a name wins)."""
    cookies: dict[str, str] = {}
    for part in (header or "").split(";"):
        name, eq, value = part.strip().partition("=")
        if eq and name:
            cookies.setdefault(name.strip(), value.strip())
    return cookies


def _same(secret: str, value: str | None) -> bool:
    return isinstance(value, str) and hmac.compare_digest(secret.encode(), value.encode())


def token_ok(
    policy: AccessPolicy, query: str | None, authorization: str | None, cookie: str | None
) -> bool:
    """Whether a request proves the token: the ``token`` query value, an ``Authorization:
    token ...`` header, or the viewer's cookie (its ``Cookie`` header). True when the
    policy has no token."""
    if policy.token is None:
        return True
    scheme, _, value = (authorization or "").strip().partition(" ")
    return (
        _same(policy.token, query)
        or (scheme.lower() == "token" and _same(policy.token, value.strip()))
        or _same(policy.cookie_value, parse_cookies(cookie).get(policy.cookie_name))
    )


def check_request(
    policy: AccessPolicy,
    headers,
    query_token: str | None,
) -> str | None:
    """Why a request with these headers (a mapping, case-insensitive as aiohttp's) is
    refused, in one line, or None when it may pass."""
    if not allowed(headers.get("Origin"), headers.get("Host"), policy):
        return "refused: this viewer is not served under that Host/Origin (see --allow-origin)"
    if not token_ok(policy, query_token, headers.get("Authorization"), headers.get("Cookie")):
        return "refused: a valid token is needed (the ?token=... URL vomkit view printed)"
    return None


def security_headers(policy: AccessPolicy) -> dict[str, str]:
    """The headers every response carries: the content security policy (the page's own
    origin only, framed by it or by ``policy.frame_ancestors``), ``X-Frame-Options`` when
    only the page's own origin may frame it, no MIME sniffing, no referrer."""
    ancestors = " ".join(("'self'", *policy.frame_ancestors))
    headers = {
        "Content-Security-Policy": f"{CONTENT_POLICY}; frame-ancestors {ancestors}",
        "X-Content-Type-Options": "nosniff",
        "Referrer-Policy": "no-referrer",
    }
    if not policy.frame_ancestors:  # X-Frame-Options cannot name other origins
        headers["X-Frame-Options"] = "SAMEORIGIN"
    return headers


def machine_names() -> set[str]:
    """Names and addresses of this machine, for a wildcard bind (``--host 0.0.0.0``)."""
    names = {socket.gethostname().lower(), socket.getfqdn().lower()}
    for name in list(names):
        try:
            names.update(str(a[4][0]).lower() for a in socket.getaddrinfo(name, None))
        except OSError:
            pass
    return {n for n in names if n}


def make_policy(
    host: str,
    port: int,
    allow_origin: Iterable[str] = (),
    token: str | None = None,
    *,
    frame_ancestors: tuple[str, ...] = (),
) -> AccessPolicy:
    """The policy for a viewer bound to ``host:port``. Beyond loopback a token is required:
    ``token``, or a random one (``secrets.token_urlsafe``) when None. ``allow_origin``:
    further ``HOST[:PORT]`` names it is reached under (port: ``port`` when left out).
    ``frame_ancestors``: origins besides its own that may frame the page. Raises
    ParameterError on a malformed name or an empty token."""
    if token is not None and not token.strip():
        raise ParameterError("--token must not be empty")
    names = set(LOOPBACK_NAMES)
    if host.strip("[]").lower() in WILDCARD_HOSTS:
        names |= machine_names()
    else:
        names.add(host.strip("[]").lower())
    addresses = {(n, port) for n in names}
    for text in allow_origin:
        where = split_address(text, port)
        if where is None:
            raise ParameterError(f"--allow-origin: expected HOST[:PORT], got {text!r}")
        addresses.add(where)
    if token is None and not is_loopback(host):
        token = secrets.token_urlsafe(32)
    return AccessPolicy(
        addresses=frozenset(addresses), port=port, token=token,
        frame_ancestors=tuple(frame_ancestors),
    )  # fmt: skip


def exposure_warning(host: str, output_dir: str) -> str:
    """What listening on ``host`` (not loopback) exposes, and the safer way, for stderr."""
    return (
        f"vomkit view: warning: listening on {host}: anyone who can reach this port and has "
        "the token can see the scan, make the server render, and write images and scenes "
        f"into {output_dir}. Prefer an SSH tunnel (ssh -L 8080:127.0.0.1:8080 HOST, then "
        "vomkit view on HOST with the default --host 127.0.0.1); see SECURITY.md."
    )


def middleware(policy: AccessPolicy):
    """An aiohttp middleware refusing (403) what :func:`check_request` refuses, setting
    the token cookie on an authorised page load that carried ``?token=``, and adding
    :func:`security_headers` to every response (an error's too)."""
    from aiohttp import web

    headers = security_headers(policy)

    @web.middleware
    async def vomkit_access(request, handler):
        query_token = request.query.get(TOKEN_PARAM)
        why = check_request(policy, request.headers, query_token)
        if why is not None:
            return web.Response(status=403, text=why + "\n", headers=headers)
        try:
            response = await handler(request)
        except web.HTTPException as e:  # 404 and the like: the headers too
            e.headers.update(headers)
            raise
        if response.prepared:  # the WebSocket, after it closed: nothing more to send
            return response
        response.headers.update(headers)
        if policy.token is not None and query_token is not None:
            response.set_cookie(
                policy.cookie_name,
                policy.cookie_value,
                httponly=True,
                samesite="Strict",
                path="/",
            )
        return response

    return vomkit_access


def mount(web_server, policy: AccessPolicy) -> None:
    """Put :func:`middleware` first on the aiohttp application of wslink's web server
    (trame's ``on_server_bind``, before it starts). Raises RuntimeError on another
    backend: the viewer never serves unchecked."""
    from aiohttp import web

    app = getattr(web_server, "app", None)
    if not isinstance(app, web.Application):
        raise RuntimeError("vomkit view needs trame's aiohttp backend for its access checks")
    app.middlewares.insert(0, middleware(policy))
