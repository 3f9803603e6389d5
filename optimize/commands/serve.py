"""`musclegait serve RUN.h5 [MORE.h5 ...]`: the result browser as a web page (read-only)."""
from __future__ import annotations

import errno
import os
import socket
import sys

from gaits.errors import MusclegaitError


def add_arguments(parser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN.h5", help="run file(s) to serve")
    parser.add_argument("--port", type=int, default=8080, help="TCP port (default 8080)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1: this machine only; "
                             "reach it from elsewhere through an SSH tunnel)")
    parser.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                        help="another name the page is reached by (a proxy's, a DNS name); "
                             "requests naming any other Host are refused; repeatable")
    parser.add_argument("--poll", type=float, default=1.0, metavar="SECONDS",
                        help="how often live files are checked for new generations (default 1)")


def run(args) -> int:
    # import cost: h5py and NumPy (~0.6 s), not for --help
    from storage.reader import Run
    from storage.web.guard import is_loopback
    if not args.poll > 0:
        raise MusclegaitError(f"--poll must be positive, got {args.poll}")
    for p in args.runs:
        if os.path.isdir(p):
            raise MusclegaitError(f"{p} is a directory; serve takes run files (e.g. "
                                  f"{os.path.join(p, '*.h5')})")
    runs = [Run(p) for p in args.runs]              # missing or foreign files: exit 2 here
    for r in runs:
        if "body_pos" not in r.meta["channels"]:
            what = "no trajectories" if not r.meta["channels"] else "no body poses"
            print(f"musclegait serve: note: {r.path} logged {what}; the page shows its "
                  "tables, convergence and what was logged", file=sys.stderr)
    if not is_loopback(args.host):
        print(f"musclegait serve: warning: --host {args.host} serves the page to the network: "
              f"anyone who can reach port {args.port} can read these run files (there is no "
              "login); prefer the default 127.0.0.1 and an SSH tunnel", file=sys.stderr)
    check_port(args.host, args.port)
    try:
        # import cost: h5py, NumPy and trame (~0.8 s), not for --help
        from storage.web.app import build
    except ModuleNotFoundError as exc:
        raise MusclegaitError(f"musclegait serve needs the web extra ({exc.name} is missing): "
                              "pip install 'musclegait[web]'") from None
    server, _ = build([r.path for r in runs], poll_s=args.poll, host=args.host,
                      allow_hosts=args.allow_host)
    server.controller.on_server_ready.add(lambda **_: print(
        f"serving {len(runs)} run file(s) at http://{_url_host(args.host)}:{server.port}/ "
        "(Ctrl-C stops)", flush=True))
    # trame reads sys.argv for its own options; ours are parsed already
    server.cli.parse_known_args = lambda *a, **k: type(server.cli).parse_known_args(
        server.cli, [])
    server.start(port=args.port, host=args.host, open_browser=False, timeout=0,
                 show_connection_info=False, disable_logging=True)
    return 0


def check_port(host: str, port: int) -> None:
    """MusclegaitError unless (host, port) can be bound (as the server will, reusing addresses)."""
    if not 0 <= port <= 65535:
        raise MusclegaitError(f"--port must be in 0..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise MusclegaitError(f"--host {host!r}: {exc.strerror}") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise MusclegaitError(f"port {port} on {host} is in use (choose another with "
                                      "--port)") from None
            raise MusclegaitError(f"cannot bind {host}:{port}: {exc.strerror}") from None


def _url_host(host: str) -> str:
    """The host of the page's address: a wildcard bind is reached by this machine's name."""
    if host in ("0.0.0.0", "::", ""):
        host = socket.gethostname()
    return f"[{host}]" if ":" in host else host
