"""`musclegait serve --host 0.0.0.0` (a wildcard bind) answers a request that names the
machine's own network address, as docs/serve.md says, and still refuses a foreign name."""
import http.client
import os
import shutil
import socket
import subprocess
import sys

import pytest

from storage import synthetic

pytest.importorskip("trame", reason="the web extra (trame) is not installed")


def own_addresses() -> list[str]:
    """This machine's addresses as `hostname -I` (net-tools/hostname) lists them: not loopback."""
    if not shutil.which("hostname"):
        pytest.skip("no hostname command to list this machine's addresses")
    out = subprocess.run(["hostname", "-I"], capture_output=True, text=True).stdout.split()
    if not out:
        pytest.skip("this machine has no address besides loopback")
    return out


def get(address: str, port: int, host: str) -> int:
    conn = http.client.HTTPConnection(address, port, timeout=20)
    conn.putrequest("GET", "/index.html", skip_host=True)
    conn.putheader("Host", host)
    conn.endheaders()
    status = conn.getresponse().status
    conn.close()
    return status


def test_a_wildcard_bind_names_every_address_of_the_machine():
    from storage.web import guard
    names = guard.host_names("0.0.0.0")
    assert set(own_addresses()) <= names and "attacker.example" not in names
    assert not set(own_addresses()) & guard.host_names("127.0.0.1")


def test_serve_on_a_wildcard_bind_answers_the_machine_s_own_address(tmp_path):
    address = next(a for a in own_addresses() if ":" not in a)       # an IPv4 one
    synthetic.write_run(tmp_path / "r.h5", generations=1, per_generation=2)
    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "VTK_DEFAULT_OPENGL_WINDOW": "vtkEGLRenderWindow"}
    server = subprocess.Popen([sys.executable, "-m", "optimize.cli", "serve", str(tmp_path / "r.h5"),
                               "--host", "0.0.0.0", "--port", str(port)],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert server.stdout.readline().startswith("serving 1 run file(s) at http://")
        assert get(address, port, f"{address}:{port}") == 200        # before: 403
        assert get(address, port, f"127.0.0.1:{port}") == 200
        assert get(address, port, f"attacker.example:{port}") == 403  # a rebound name
    finally:
        server.terminate()
        server.wait(timeout=20)
