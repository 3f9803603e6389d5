"""Who may talk to `musclegait serve`, and what they may do (see docs/serve.md).

The page is read-only, but trame's defaults are not: its websocket accepts any `Origin`, its
secret is wslink's public default, the `Host` header is not checked, and a client may write any
state key (`trame__template_main` included: a template is markup, so script) or call any RPC
(`application.exit`, `trame.lifecycle.update("server_ready")`). Here:

- every HTTP request and the websocket handshake must name this server in `Host` (a loopback
  name, the `--host` given, the machine's names on a wildcard bind, or `--allow-host`; any
  port, since an SSH tunnel changes it): a DNS-rebound name is refused;
- the websocket, the session request and any non-GET request must come from the page's own
  origin (`Origin` equal to `http(s)://` + `Host`), a GET with a foreign `Origin` is refused;
- the page's URL carries no parameters: trame's client reads every page parameter as its
  configuration, and some hand its connection to another server (`sessionURL`, `secret`, ...)
  or window (`wsChannel`: a foreign window that opened the page posts it a MessageChannel
  port, and the page fetches its secret and speaks over that port; `iframe`, `wsProxy`); the
  page needs none (an asset's URL may carry any but those);
- the websocket secret is random per server; the page gets it from the session request
  (POST /paraview/, which trame's client makes on every load), same-origin only;
- clients may call only the RPCs the page needs; they may not write server state (the page's
  own view state is client-only, `storage.web.page`), and of the life-cycle calls only the
  client ones (`client_connected`, ...) pass; a malformed call is answered in one line (no
  traceback, which names the server's files, reaches the client or the server's log);
- responses carry `nosniff`, `no-referrer`, no framing and a `connect-src 'self'` policy;
  text assets are sent gzip-compressed (compressed once, kept in memory).
"""
from __future__ import annotations

import asyncio
import functools
import gzip
import inspect
import ipaddress
import logging
import mimetypes
import os
import secrets
import socket
import sys
from pathlib import Path

LOOPBACK = ("127.0.0.1", "localhost", "::1")
WILDCARD = ("0.0.0.0", "::", "")
WS_PATH = "/ws"
# the page parameters trame's client (vue3-www) connects by: to another server (the session
# ones), or over a port or proxy another window hands it (wsChannel, iframe, wsProxy); a page
# takes no parameter at all, an asset no such one (fonts carry ?v=)
CONNECTION_PARAMS = frozenset({"sessionurl", "sessionmanagerurl", "secret", "application",
                               "wschannel", "iframe", "wsproxy", "enablesharedarraybufferserviceworker"})
SESSION_PATH = "/paraview/"          # trame's client POSTs here for its session (launcher API)
RPCS = frozenset({"trame.state.get", "trame.state.update", "trame.trigger",
                  "trame.lifecycle.update", "trame.error.client"})   # what trame's client calls
CLIENT_LIFECYCLE = frozenset({"client_connected", "client_exited", "client_unmounted"})
COMPRESS = frozenset({".js", ".css", ".html", ".tpl", ".json", ".svg", ".map", ".ttf", ".txt"})
HEADERS = {"X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer",
           "X-Frame-Options": "DENY",
           "Content-Security-Policy": "connect-src 'self' blob: data:; frame-ancestors 'none'; "
                                      "base-uri 'self'; form-action 'none'"}
TITLE = b"<title>trame is built by Kitware</title>"


def is_loopback(host: str) -> bool:
    """A bind address only this machine reaches (localhost, 127.0.0.0/8, ::1)."""
    host = host.strip("[]").lower()
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_names(bind_host: str, extra=()) -> frozenset[str]:
    """The names a browser may reach this server by (lower case, IPv6 without brackets):
    the loopback names, the bind address, on a wildcard bind the machine's own names and
    addresses (what its names resolve to and its network interfaces' addresses), and `extra`
    (--allow-host)."""
    names = {*LOOPBACK, bind_host.strip("[]").lower(), *(h.strip("[]").lower() for h in extra)}
    if bind_host in WILDCARD:
        names.update(interface_addresses())
        for name in {socket.gethostname(), socket.getfqdn()}:
            names.add(name.lower())
            try:
                names.update(i[4][0].lower() for i in socket.getaddrinfo(name, None))
            except OSError:
                pass
    names.discard("")
    return frozenset(names)


def interface_addresses() -> set[str]:
    """This machine's own IPv4 and IPv6 addresses, from the kernel's tables (Linux: the local
    routes of /proc/net/fib_trie, /proc/net/if_inet6); empty where there are none. A machine's
    name often resolves to a loopback address only (Debian's /etc/hosts), so its network
    address is found here."""
    out = set()
    try:
        lines = Path("/proc/net/fib_trie").read_text().splitlines()
    except OSError:
        lines = []
    for line, after in zip(lines, lines[1:]):          # "|-- 192.0.2.2" then "/32 host LOCAL"
        if line.strip().startswith("|--") and after.strip() == "/32 host LOCAL":
            out.add(line.split()[-1])
    try:
        for line in Path("/proc/net/if_inet6").read_text().splitlines():
            out.add(str(ipaddress.IPv6Address(int(line.split()[0], 16))))
    except (OSError, ValueError, IndexError):
        pass
    return out


def split_host(value: str) -> tuple[str, str | None]:
    """A Host header's name (lower case, IPv6 without brackets) and port (None if absent)."""
    value = value.strip().lower()
    if value.startswith("["):
        name, _, rest = value[1:].partition("]")
        return name, rest[1:] if rest.startswith(":") else None
    if value.count(":") == 1:
        name, port = value.split(":")
        return name, port
    return value, None


def refusal(method: str, path: str, headers, query, names) -> tuple[int, str] | None:
    """(HTTP status, one-line reason) for a request this server refuses, else None.
    headers: a case-insensitive mapping (aiohttp's CIMultiDict); query: its parameter names."""
    host = headers.get("Host")
    if not host:
        return 400, "no Host header"
    if split_host(host)[0] not in names:
        return 403, (f"Host {host!r} is not a name this server is reached by (a page served "
                     "elsewhere, or a DNS rebinding); see musclegait serve --allow-host")
    upgrade = "websocket" in headers.get("Upgrade", "").lower()
    if path == WS_PATH and not upgrade:
        return 400, f"{WS_PATH} takes only the page's websocket"
    origin = headers.get("Origin")
    same = origin is not None and origin.lower() in (f"http://{host.lower()}",
                                                     f"https://{host.lower()}")
    if (upgrade or method not in ("GET", "HEAD")) and not same:
        return 403, f"origin {origin!r} is not this page's; only the page itself may connect"
    if origin is not None and not same:
        return 403, f"origin {origin!r} is not this page's"
    page = path == "/" or path.lower().endswith((".html", ".htm"))
    bad = sorted(q for q in query if page or q.lower() in CONNECTION_PARAMS)
    if bad:
        return 400, (f"the page takes no parameters ({', '.join(bad)}): trame's client would "
                     "take them as its configuration, which can hand its connection to another "
                     "server or window")
    return None


def install(server, bind_host: str, allow_hosts=(), title: str = "musclegait") -> str:
    """Guard `server` (a trame server, not started): the checks above, at its start. Returns
    the websocket secret (random, per server)."""
    secret = secrets.token_urlsafe(32)
    server.cli.set_defaults(authKey=secret, authKeyFile=None)
    names = host_names(bind_host, allow_hosts)

    def bind(ws_server, **_):
        handlers = getattr(ws_server, "_ws_handlers", None)
        app = getattr(ws_server, "app", None)
        if not handlers or app is None:
            # fail closed: a wslink without these would serve unguarded
            raise RuntimeError("musclegait serve cannot guard this wslink version's server")
        for handler in handlers:
            restrict_rpcs(handler.functionMap)
            answer_malformed_messages(handler)
        app.middlewares.append(middleware(names, secret, title))

    server.controller.on_server_bind.add(bind)
    logging.getLogger("wslink.protocol").addFilter(_quiet_disconnects)
    return secret


def _quiet_disconnects(record) -> bool:
    """Drop wslink's log of an answer to a tab that has closed (three records: a header, the
    exception, its traceback); keep the rest."""
    text = record.getMessage()
    return not (text == "Exception raised" or "closing transport" in text
                or "ConnectionResetError" in text)


def restrict_rpcs(function_map: dict) -> None:
    """Keep only the RPCs the page needs, each answering a call it cannot take in one line;
    refuse client writes to server state and the server's own life-cycle calls."""
    for uri in list(function_map):
        if uri not in RPCS:
            del function_map[uri]
    obj, _ = function_map["trame.state.update"]
    _, lifecycle = function_map["trame.lifecycle.update"]
    function_map["trame.state.update"] = (obj, refuse_state_update)

    def client_lifecycle(protocol, name):
        if name in CLIENT_LIFECYCLE:
            return lifecycle(protocol, name)
        return {"refused": str(name)}
    function_map["trame.lifecycle.update"] = (obj, client_lifecycle)
    for uri, (obj, func) in function_map.items():
        function_map[uri] = (obj, _answered(uri, func))


def _answered(uri: str, func):
    """`func` (an RPC, maybe async) answering a call that raises with {"error": one line}: what
    wslink would send instead is the traceback, with the server's paths."""
    def call(*args, **kwargs):
        try:
            result = func(*args, **kwargs)
        except Exception as exc:
            return malformed(uri, exc)
        return _awaited(uri, result) if inspect.isawaitable(result) else result

    async def _awaited(uri, result):
        try:
            return await result
        except Exception as exc:
            return malformed(uri, exc)
    return call


def malformed(what: str, exc: Exception | str) -> dict:
    """The one-line answer to a call this server cannot take, said once on its stderr too."""
    why = exc if isinstance(exc, str) else type(exc).__name__
    line = f"malformed call of {what} ({why}): refused"
    print(f"musclegait serve: {line}", file=sys.stderr, flush=True)
    return {"error": line}


def answer_malformed_messages(handler) -> None:
    """A message that is not a wslink call (no method name, arguments of the wrong kind, not
    a table at all) gets a one-line error answer instead of a traceback in the server's log."""
    from wslink.protocol import EXCEPTION_ERROR
    complete = handler.onCompleteMessage

    async def checked(rpc, client_id):
        if not isinstance(rpc, dict) or "id" not in rpc:
            malformed("a message", "not a wslink call")
            return None
        method = rpc.get("method")
        if not isinstance(method, str):
            why, method = "no method name", "a message"
        elif not (isinstance(rpc.get("args", []), list) and isinstance(rpc.get("kwargs", {}), dict)):
            why = "its arguments are not a list and a table"
        else:
            return await complete(rpc, client_id)
        answer = malformed(method[:80], why)
        await handler.sendWrappedError(rpc["id"], EXCEPTION_ERROR, answer["error"], client_id=client_id)
    handler.onCompleteMessage = checked


def refuse_state_update(protocol, changes):
    """The page writes no server state (its view state is client-only): nothing is applied
    and nothing reaches the other tabs."""
    keys = [c.get("key") for c in changes if isinstance(c, dict)] if isinstance(
        changes, list) else []
    return {"refused": [str(k) for k in keys]}


def middleware(names, secret: str, title: str):
    from aiohttp import web

    cache: dict = {}
    page_title = f"<title>{_escape(title)}</title>".encode()

    @web.middleware
    async def guard(request, handler):
        refused = refusal(request.method, request.path, request.headers,
                          request.query.keys(), names)
        if refused:
            status, reason = refused
            return web.Response(status=status, text=reason + "\n", headers=HEADERS)
        if request.path == SESSION_PATH:
            if request.method != "POST":
                return web.Response(status=405, text="POST only\n", headers=HEADERS)
            return web.json_response({"sessionURL": f"ws://USE_HOST{WS_PATH}", "secret": secret},
                                     headers={**HEADERS, "Cache-Control": "no-store"})
        try:
            response = await handler(request)
        except ConnectionResetError:        # a tab closed while an answer was on its way
            return web.Response(status=204)
        if isinstance(response, web.FileResponse) and request.method == "GET":
            path = _static_path(request)
            if path is not None and (path.suffix in COMPRESS or path.name == "index.html"):
                response = await _compressed(request, path, cache, page_title)
        if not response.prepared:
            for k, v in HEADERS.items():
                response.headers.setdefault(k, v)
        return response

    return guard


def _static_path(request) -> Path | None:
    """The file a static route is serving (it has already refused paths outside its folder)."""
    try:
        info = request.match_info.route.resource.get_info()
        root = Path(info["directory"]).resolve()
        path = Path(os.path.normpath(root / request.match_info["filename"])).resolve()
    except (AttributeError, KeyError, TypeError, OSError):
        return None
    return path if path.is_relative_to(root) and path.is_file() else None


async def _compressed(request, path: Path, cache: dict, page_title: bytes):
    """The file gzip-compressed when the client takes it (compressed once per version),
    index.html with the page's title; 304 when the client has this version."""
    from aiohttp import web
    st = path.stat()
    gz = "gzip" in request.headers.get("Accept-Encoding", "").lower()
    etag = f'"{st.st_mtime_ns:x}-{st.st_size:x}{"-gz" if gz else ""}"'
    headers = {"ETag": etag, "Cache-Control": "no-cache", "Vary": "Accept-Encoding",
               "Content-Type": mimetypes.guess_type(path.name)[0] or "application/octet-stream"}
    if request.headers.get("If-None-Match") == etag:
        return web.Response(status=304, headers=headers)
    key = (path, st.st_mtime_ns, st.st_size, gz)
    body = cache.get(key)
    if body is None:
        data = path.read_bytes()
        if path.name == "index.html":
            data = data.replace(TITLE, page_title)
        body = (await asyncio.get_running_loop().run_in_executor(
            None, functools.partial(gzip.compress, data, 6, mtime=0)) if gz else data)
        cache[key] = body
    if gz:
        headers["Content-Encoding"] = "gzip"
    return web.Response(body=body, headers=headers)


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
