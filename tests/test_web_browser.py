"""`musclegait serve` in a real browser: Debian's headless Chromium driven by Playwright.

One server process serves four files the test makes: a run with every channel group (muscles
included), a run that logged no trajectories, a run another process is still writing and a
simulation (`musclegait simulate --out`'s file). Besides what the page shows, who may talk to
it: a page from another origin, a foreign Host header, a websocket client with the wrong
secret or writing server state. Screenshots go to /tmp/web11-*.png.
"""
import asyncio
import functools
import http.client
import http.server
import io
import json
import threading
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from storage import synthetic
from storage.interop.export import rotation_vectors
from storage.reader import Run

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not os.path.exists(CHROMIUM):
    pytest.skip("no chromium (apt-get install chromium)", allow_module_level=True)
pytest.importorskip("trame", reason="the web extra (trame) is not installed")
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")

LIVE_GROUPS = ["body_poses", "com", "contact"]
WRITER = f"""
import sys
from gaits.errors import MusclegaitError
from storage import synthetic
from storage.writer import RunWriter
g = synthetic.fake_geometry()
with RunWriter.create(sys.argv[1], experiment_text="[live]", seed=3, geometry=g,
                      param_names=["kp", "kd"], term_names=["effort"], groups={LIVE_GROUPS},
                      rate_hz=50.0) as w:
    for gen in range(2):
        w.write_generation(gen, synthetic.records(gen, 3, g, {LIVE_GROUPS}, 50.0, n_params=2,
                                                  term_names=["effort"], first_id=3 * gen))
        w.wait()
        print(gen, flush=True)
        sys.stdin.readline()
"""
SHOTS = "/tmp/web11-{}.png"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_simulation(path):
    """A run file as `musclegait simulate --out` writes it: one rollout, fitness 0."""
    from storage.writer import RunWriter
    g, groups = synthetic.fake_geometry(), ["body_poses", "com", "contact"]
    with RunWriter.create(path, experiment_text="# musclegait simulate fWalk\n", seed=0,
                          geometry=g, param_names=[], term_names=[], groups=groups, rate_hz=50.0,
                          meta={"command": "simulate", "gait": "fWalk"}) as w:
        recs = synthetic.records(0, 1, g, groups, 50.0, n_params=0, term_names=[])
        for r in recs:
            r.fitness = 0.0
        w.write_generation(0, recs)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    d = tmp_path_factory.mktemp("serve")
    synthetic.write_run(d / "muscles.h5", generations=2, per_generation=3)
    synthetic.write_run(d / "bare.h5", generations=1, per_generation=2, groups=[])
    write_simulation(d / "sim.h5")
    live = d / "live.h5"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(live)], text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert writer.stdout.readline().strip() == "0"
    port = free_port()
    env = {**os.environ, "VTK_DEFAULT_OPENGL_WINDOW": "vtkEGLRenderWindow"}
    log = open(d / "server.log", "w")
    server = subprocess.Popen(
        [sys.executable, "-m", "optimize.cli", "serve", str(d / "muscles.h5"), str(d / "bare.h5"),
         str(live), str(d / "sim.h5"), "--port", str(port), "--poll", "0.3"],
        stdout=subprocess.PIPE, stderr=log, text=True, env=env)
    try:
        line = server.stdout.readline()
        assert line.startswith("serving 4 run file(s) at http://127.0.0.1:"), \
            line + (d / "server.log").read_text()
        yield {"url": f"http://127.0.0.1:{port}/", "port": port, "dir": d, "writer": writer,
               "runs": [Run(d / "muscles.h5"), Run(d / "bare.h5"), Run(live), Run(d / "sim.h5")]}
    finally:
        server.terminate()
        writer.kill()
        server.wait(timeout=10)
        writer.wait(timeout=10)
        log.close()


@pytest.fixture(scope="module")
def browser(served):
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


def open_page(browser, url, width=1600, height=1300):
    pg = browser.new_page(viewport={"width": width, "height": height})
    pg.goto(url)
    pg.wait_for_selector("[data-testid=run_card]")
    return pg


@pytest.fixture(scope="module")
def page(served, browser):
    pg = open_page(browser, served["url"])
    yield pg
    pg.close()


def row_keys(page) -> set:
    return set(shown_keys(page))


def shown_keys(page) -> list:
    return page.eval_on_selector_all("[data-testid=rollouts] tbody tr[data-key]",
                                     "rows => rows.map(r => r.dataset.key)")


def wait_for(predicate, timeout=10.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def plot_data(page) -> list:
    return page.evaluate("() => { const g = document.querySelector("
                         "'[data-testid=rollout_plot] .js-plotly-plot');"
                         " return g && g.data ? g.data.map(t => ({name: t.name, y: t.y})) : [] }")


def card(page, name):
    return page.locator("[data-testid=run_card]", has_text=name)


def readable(served):
    """(position, run) of the served runs that still read (one test spoils bare.h5)."""
    for n, run in enumerate(served["runs"]):
        try:
            run.meta
        except MusclegaitError:
            continue
        yield n, run


def expected_keys(served, failure=None) -> set:
    return {f"{n}:{i}" for n, run in readable(served)
            for i in run.rollouts(failure=failure)["id"]}


def selected_key(page):
    return page.eval_on_selector_all(
        "[data-testid=rollouts] tr.bg-light-blue-lighten-4[data-key]",
        "rows => rows.map(r => r.dataset.key)")


def test_table_shows_every_rollout_sorted_and_filtered(served, page):
    want = expected_keys(served)
    wait_for(lambda: row_keys(page) == want, what=f"rows {sorted(want)}")
    optimized = {f"{n}:{r['id']}": r["fitness"] for n, run in enumerate(served["runs"][:3])
                 for r in run.rollouts()}
    first = page.locator("[data-testid=rollouts] tbody tr").first.get_attribute("data-key")
    assert optimized[first] == min(optimized.values())       # not the simulation's fitness 0
    assert shown_keys(page)[-1] == "3:0"                        # the simulation sorts last
    assert "no trajectories" in card(page, "bare.h5").inner_text()
    page.click("[data-testid=filter_fail]")
    page.locator(".v-overlay .v-list-item", has_text="com_drop").click()
    failed = expected_keys(served, failure="com_drop")
    wait_for(lambda: row_keys(page) == failed, what="only the failed rollouts")
    page.keyboard.press("Escape")
    page.locator("[data-testid=filter_fail] .mdi-close-circle").click()   # clear the filter
    wait_for(lambda: row_keys(page) == want, what="every rollout again")
    page.locator("[data-testid=rollouts] th", has_text="id").first.click()    # sort by id
    ids = lambda: [int(k.split(":")[1]) for k in shown_keys(page)]        # noqa: E731
    wait_for(lambda: ids() == sorted(ids()) and ids() != [], what="rows sorted by id")
    page.click(f"[data-testid=rollouts] tr[data-key='{first}']")        # a state change
    page.wait_for_selector(f"[data-testid=rollouts] tr.bg-light-blue-lighten-4[data-key='{first}']")
    assert ids() == sorted(ids())                                        # keeps the sort
    page.locator("[data-testid=rollouts] th", has_text="fitness").first.click()


def test_choosing_a_rollout_updates_the_plots(served, page):
    run = served["runs"][0]
    rid = next(int(i) for i in run.rollouts()["id"] if i != run.best_id())
    page.click(f"[data-testid=rollouts] tr[data-key='0:{rid}']")
    page.wait_for_selector(f"text=Rollout muscles.h5 #{rid}")
    page.get_by_role("tab", name="joints").click()
    rec = run.rollout(rid)
    angle = np.degrees(rotation_vectors(rec.trajectory["joint_quat"]))[:, 0, 0]

    def shows(y):
        data = plot_data(page)
        return bool(data) and len(data[0]["y"]) == len(y) and np.allclose(
            np.array(data[0]["y"], dtype=float), y, rtol=1e-5, atol=1e-6)
    wait_for(lambda: shows(angle), what="the joint angles of the chosen rollout")
    page.get_by_role("tab", name="muscles").click()
    activation = rec.trajectory["activation"][:, 0]
    wait_for(lambda: any(t["name"] == "activation" and np.allclose(
        np.array(t["y"], dtype=float), activation, rtol=1e-5) for t in plot_data(page)),
        what="the chosen rollout's activations")
    page.screenshot(path=SHOTS.format("rollout"), full_page=True)


def scene_pixels(page) -> np.ndarray:
    from PIL import Image
    png = page.locator("[data-testid=scene]").screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_3d_view_is_not_blank_and_plays(served, page):
    page.wait_for_selector("[data-testid=frame_label]:has-text('t = 0.00 s')")
    time.sleep(0.5)                                     # the first streamed image
    first = scene_pixels(page)
    page.locator("[data-testid=scene]").screenshot(path=SHOTS.format("scene"))
    background = np.array([255, 255, 255])
    differs = np.abs(first - background).sum(-1) > 30
    coloured = (first.max(-1) - first.min(-1)) > 40     # bodies, arrows: not white/grey ground
    assert differs.mean() > 0.2 and coloured.sum() > 300, (differs.mean(), coloured.sum())
    page.click("[data-testid=play]")
    wait_for(lambda: "t = 0.00 s" not in page.inner_text("[data-testid=frame_label]"),
             what="the replay to advance")
    time.sleep(0.5)
    assert np.abs(scene_pixels(page) - first).sum(-1).max() > 30     # the picture moved


def test_a_file_being_written_gains_a_generation(served, page):
    generations = card(page, "live.h5").locator("[data-testid=generations]")
    assert generations.inner_text() == "1"
    # "live" only where a writer has the file open
    assert page.inner_text("[data-testid=updated]").startswith("live: 1 being written")
    assert card(page, "live.h5").locator("[data-testid=card_live]").count() == 1
    assert page.locator("[data-testid=card_live]").count() == 1
    before = row_keys(page)
    served["writer"].stdin.write("\n")
    served["writer"].stdin.flush()
    assert served["writer"].stdout.readline().strip() == "1"
    wait_for(lambda: generations.inner_text() == "2", what="generation 2 on the page")
    wait_for(lambda: row_keys(page) - before == {"2:3", "2:4", "2:5"}, what="the new rows")
    page.screenshot(path=SHOTS.format("live"), full_page=True)


def test_a_run_without_trajectories_says_so_and_no_path_reaches_the_files(served, page):
    page.click("[data-testid=rollouts] tr[data-key='1:0']")
    page.wait_for_selector("text=bare.h5 logged no trajectory channels to plot")
    page.wait_for_selector("text=replay needs the body_poses channel group")
    live = str(served["runs"][2].path)
    for path in [live, "/../" * 8 + live.lstrip("/"), "%2e%2e/" * 8 + live.lstrip("/"),
                 "/etc/passwd", "/..%2f..%2f..%2fetc%2fpasswd"]:
        url = served["url"].rstrip("/") + "/" + path.lstrip("/")
        try:
            body = urllib.request.urlopen(url, timeout=5).read()
        except urllib.error.HTTPError as exc:
            assert exc.code in (403, 404), (path, exc.code)
            continue
        assert not body.startswith(b"\x89HDF") and b"root:" not in body, path
    log = (served["dir"] / "server.log").read_text()
    assert "note: " + str(served["runs"][1].path) + " logged no trajectories" in log
    (served["dir"] / "bare.h5").write_bytes(b"not a run file any more")    # goes bad
    page.wait_for_selector("[data-testid=run_error]:has-text('bare.h5: not an HDF5 file')")
    assert card(page, "muscles.h5").locator("[data-testid=run_error]").count() == 0
    assert not any(k.startswith("1:") for k in row_keys(page)) and "0:0" in row_keys(page)


# ---- each tab its own view ---------------------------------------------------------------
def test_each_tab_has_its_own_view(served, browser):
    """A selection, filter, sort or play in one tab moves no other; a new tab opens on the
    default rollout (the best of the first run), not where another tab is."""
    default = f"0:{served['runs'][0].best_id()}"
    a = open_page(browser, served["url"])
    b = open_page(browser, served["url"])
    try:
        for pg in (a, b):
            wait_for(lambda: selected_key(pg) == [default], what="the default selection")
        other = next(k for k in sorted(expected_keys(served, failure="com_drop"))
                     if k.startswith("0:") and k != default)     # still shown once a filters
        a.click(f"[data-testid=rollouts] tr[data-key='{other}']")
        a.wait_for_selector(f"text=Rollout muscles.h5 #{other.split(':')[1]}")
        a.click("[data-testid=filter_fail]")
        a.locator(".v-overlay .v-list-item", has_text="com_drop").click()
        a.keyboard.press("Escape")
        wait_for(lambda: row_keys(a) == expected_keys(served, failure="com_drop"),
                 what="tab a filtered")
        a.locator("[data-testid=rollouts] th", has_text="id").first.click()
        a.get_by_role("tab", name="grf").click()
        a.click("[data-testid=play]")
        time.sleep(1.0)
        assert selected_key(b) == [default] and row_keys(b) == expected_keys(served)
        assert b.locator("[data-testid=plot_tabs] .v-tab--selected").inner_text() == "JOINTS"
        assert "t = 0.00 s" in b.inner_text("[data-testid=frame_label]")
        shown = shown_keys(b)                        # b still sorted by fitness
        fitness = {f"{n}:{r['id']}": r["fitness"] for n, run in readable(served)
                   for r in run.rollouts()}
        assert [fitness[k] for k in shown[:-1]] == sorted(fitness[k] for k in shown[:-1])
        b.click("[data-testid=rollouts] tr[data-key='3:0']")
        b.wait_for_selector("text=Rollout sim.h5 #0")
        c = open_page(browser, served["url"])
        wait_for(lambda: selected_key(c) == [default], what="a new tab on the default")
        assert selected_key(a) == [other]
        assert a.locator(f"text=Rollout muscles.h5 #{other.split(':')[1]}").count() == 1
        assert a.locator("[data-testid=plot_tabs] .v-tab--selected").inner_text() == "GRF"
        c.close()
    finally:
        a.close()
        b.close()


# ---- the page itself: title, requests, compression, simulations, narrow screens -----------
def test_title_no_failed_request_and_compressed_scripts(served, browser):
    pg = browser.new_page(viewport={"width": 1600, "height": 1300})
    responses = []
    pg.on("response", lambda r: responses.append(r))
    try:
        pg.goto(served["url"])
        pg.wait_for_selector("[data-testid=run_card]")
        pg.wait_for_selector("[data-testid=scene] img")
        assert pg.title().startswith("musclegait: muscles.h5, bare.h5")
        failed = [(r.request.method, r.url, r.status) for r in responses if r.status >= 400]
        assert failed == []                                  # no 405 POST /paraview/
        scripts = [r for r in responses if r.url.endswith(".js")]
        assert scripts and all(r.headers.get("content-encoding") == "gzip" for r in scripts), [
            (r.url, r.headers.get("content-encoding")) for r in scripts]
        big = max(scripts, key=lambda r: len(r.body()))        # plotly, 4.6 MB unpacked
        assert int(big.headers["content-length"]) < 0.4 * len(big.body())
    finally:
        pg.close()


def test_a_simulation_is_shown_apart(served, page):
    sim = card(page, "sim.h5")
    assert sim.locator("[data-testid=card_simulation]").count() == 1
    assert "musclegait simulate fWalk: 1.00 s simulated" in sim.inner_text()
    assert "best fitness" not in sim.inner_text()
    names = page.evaluate("() => document.querySelector('[data-testid=convergence] "
                          ".js-plotly-plot').data.map(t => t.name)")
    assert not any(n.startswith("sim") for n in names) and "muscles best" in names
    page.click("[data-testid=rollouts] tr[data-key='3:0']")
    page.wait_for_selector("text=Rollout sim.h5 #0")
    details = page.locator("[data-testid=details]")
    assert "generation 1, index 0; fitness -" in details.inner_text()
    assert details.locator("[data-testid=details_params]").count() == 0
    assert details.locator("[data-testid=details_terms]").count() == 0


OVERLAPS = """() => {
  const g = document.querySelector('[data-testid=rollout_plot] .js-plotly-plot');
  const plots = [...g.querySelectorAll('.draglayer .nsewdrag')].map(r => r.getBoundingClientRect());
  const hit = (a, b) => a.left < b.right - 1 && b.left < a.right - 1 && a.top < b.bottom - 1
    && b.top < a.bottom - 1;
  const out = [];
  g.querySelectorAll('.subplot').forEach((sp, i) => {
    const own = [...sp.querySelectorAll('.ytick text')];
    const m = /x(\\d*)y(\\d*)/.exec([...sp.classList].find(c => /^x\\d*y\\d*$/.test(c)));
    const title = g.querySelector(`.g-y${m[2]}title text`);
    for (const t of title ? [...own, title] : own) {
      const box = t.getBoundingClientRect();
      plots.forEach((p, j) => { if (j !== i && hit(box, p)) out.push([i, j, t.textContent]); });
    }
  });
  return {panels: plots.length, overlaps: out};
}"""


def test_no_axis_label_overlaps_the_next_panel_at_800px(served, browser):
    pg = open_page(browser, served["url"], width=800, height=1000)
    try:
        run = served["runs"][0]
        pg.click(f"[data-testid=rollouts] tr[data-key='0:{run.best_id()}']")
        for kind in ("torques", "joints", "grf"):
            pg.get_by_role("tab", name=kind).click()
            pg.wait_for_function("(k) => { const g = document.querySelector("
                                 "'[data-testid=rollout_plot] .js-plotly-plot'); return g && "
                                 "g.layout && g.layout.title && "
                                 "String(g.layout.title.text).includes(k) }",
                                 arg={"torques": "torques", "joints": "joint angles",
                                      "grf": "ground reaction"}[kind])
            time.sleep(0.3)
            result = pg.evaluate(OVERLAPS)
            assert result["panels"] >= 3 and result["overlaps"] == [], (kind, result)
        pg.screenshot(path=SHOTS.format("800px"), full_page=True)
    finally:
        pg.close()


# ---- who may talk to the server ----------------------------------------------------------
WWW = os.path.join(os.path.dirname(__import__("trame_client").__file__), "module", "vue3-www")


def test_a_cross_origin_page_can_neither_read_the_state_nor_change_the_template(served, page,
                                                                                  browser):
    """A page from another origin (here another port of 127.0.0.1) runs trame's own client
    pointed at the served websocket: before, it read the whole state (146 kB) and set
    trame__template_main to a template with script, for this tab and every fresh load."""
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=WWW)
    handler.log_message = lambda *a: None
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    evil = browser.new_page()
    try:
        evil.goto(f"http://127.0.0.1:{httpd.server_address[1]}/index.html?sessionURL="
                  f"ws://127.0.0.1:{served['port']}/ws")
        time.sleep(3)
        read = evil.evaluate("() => { const s = window.trame && window.trame.state; return "
                             "s && s.get('cards') ? JSON.stringify(s.get('cards')) : null }")
        assert read is None
        evil.evaluate("""() => { const s = window.trame && window.trame.state; if (s) {
            s.set('trame__template_main', "<div data-testid='pwned'>pwned</div>"); } }""")
        # and a bare websocket from that origin never opens
        opened = evil.evaluate(f"""() => new Promise(done => {{
            const ws = new WebSocket('ws://127.0.0.1:{served['port']}/ws');
            ws.onopen = () => done('open'); ws.onerror = () => done('refused');
            setTimeout(() => done('timeout'), 5000); }})""")
        assert opened == "refused"
        time.sleep(1)
        assert page.locator("[data-testid=pwned]").count() == 0
        fresh = open_page(browser, served["url"])
        assert fresh.locator("[data-testid=pwned]").count() == 0
        fresh.close()
    finally:
        evil.close()
        httpd.shutdown()


def request(served, path, method="GET", body=None, **headers):
    conn = http.client.HTTPConnection("127.0.0.1", served["port"], timeout=10)
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    for k, v in headers.items():
        conn.putheader(k.replace("_", "-"), v)
    conn.putheader("Content-Length", str(len(body or b"")))
    conn.endheaders(body)
    r = conn.getresponse()
    out = (r.status, dict(r.getheaders()), r.read())
    conn.close()
    return out


WS_UPGRADE = {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
              "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="}


def test_a_foreign_host_is_refused_and_a_bare_ws_get_is_one_answer(served):
    host = f"127.0.0.1:{served['port']}"
    status, headers, _ = request(served, "/index.html", Host=host)
    assert status == 200 and headers["X-Content-Type-Options"] == "nosniff"
    assert "connect-src 'self'" in headers["Content-Security-Policy"]
    # DNS rebinding: attacker.example resolved to 127.0.0.1; its page is same-origin to itself
    evil = f"attacker.example:{served['port']}"
    assert request(served, "/index.html", Host=evil)[0] == 403
    assert request(served, "/ws", Host=evil, Origin=f"http://{evil}", **WS_UPGRADE)[0] == 403
    assert request(served, "/paraview/", "POST", b"{}", Host=evil, Origin=f"http://{evil}")[
        0] == 403
    # the right host but another origin, or none
    assert request(served, "/ws", Host=host, Origin="http://127.0.0.1:9000", **WS_UPGRADE)[
        0] == 403
    assert request(served, "/ws", Host=host, **WS_UPGRADE)[0] == 403
    assert request(served, "/ws", Host=host, Origin=f"http://{host}", **WS_UPGRADE)[0] == 101
    # a page URL that would point the trame client at another server
    assert request(served, "/index.html?sessionURL=ws://attacker.example/ws", Host=host)[0] == 400
    # GET /ws without an upgrade: one answer, no traceback in the log
    status, _, body = request(served, "/ws", Host=host)
    assert status == 400 and b"websocket" in body
    time.sleep(0.3)
    assert "Traceback" not in (served["dir"] / "server.log").read_text()


def wslink(served, secret, calls, origin=None):
    """Connect as a websocket client (wslink's protocol: msgpack, chunked), say hello with
    `secret`, then make `calls` [(method, args)], or send a call's whole message given as a
    dict; the replies (result or error), hello first."""
    import aiohttp
    import msgpack
    from wslink.chunking import UnChunker, generate_chunks
    origin = origin or f"http://127.0.0.1:{served['port']}"

    async def run():
        replies, unchunk = [], UnChunker()
        unchunk.set_max_message_size(1 << 30)
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"ws://127.0.0.1:{served['port']}/ws",
                                          origin=origin) as ws:
                messages = [("system:c0:0", "wslink.hello", [{"secret": secret}])] + [
                    (c["id"], c.get("method"), c) if isinstance(c, dict) else
                    (f"rpc:c0:{i + 1}", *c) for i, c in enumerate(calls)]
                for rpcid, method, args in messages:
                    msg = msgpack.packb(args if isinstance(args, dict) else {
                        "wslink": "1.0", "id": rpcid, "method": method, "args": args, "kwargs": {}})
                    for chunk in generate_chunks(msg, 0):
                        await ws.send_bytes(chunk)
                    while True:
                        raw = await asyncio.wait_for(ws.receive(), 10)
                        if raw.type != aiohttp.WSMsgType.BINARY:
                            replies.append({"closed": raw.type.name})
                            return replies
                        reply = unchunk.process_chunk(raw.data)      # unpacked
                        if reply is None:
                            continue
                        if reply.get("id") == rpcid:
                            replies.append(reply.get("result", reply.get("error")))
                            break
                    if "error" in reply and method == "wslink.hello":
                        return replies
        return replies
    out = {}                       # in a thread: Playwright's sync API runs a loop in this one
    t = threading.Thread(target=lambda: out.setdefault("replies", asyncio.run(run())))
    t.start()
    t.join(60)
    return out["replies"]


def test_the_websocket_needs_the_servers_secret_and_may_not_write_state(served, browser):
    host = f"127.0.0.1:{served['port']}"
    status, headers, body = request(served, "/paraview/", "POST", b"{}", Host=host,
                                    Origin=f"http://{host}")
    session = json.loads(body)
    assert status == 200 and headers["Cache-Control"] == "no-store"
    assert session["sessionURL"] == "ws://USE_HOST/ws"
    secret = session["secret"]
    assert secret != "wslink-secret" and len(secret) >= 40
    (hello,) = wslink(served, "wslink-secret", [("trame.state.get", [])])
    assert hello["message"] == "Authentication failed"
    template = "<div data-testid='pwned'><img src=x onerror=\"window.pwned=1\"></div>"
    hello, write, life, exit_, got = wslink(served, secret, [
        ("trame.state.update", [[{"key": "trame__template_main", "value": template}]]),
        ("trame.lifecycle.update", ["server_ready"]),
        ("application.exit", []),
        ("trame.state.get", [])])
    assert "clientID" in hello
    assert write == {"refused": ["trame__template_main"]}
    assert life == {"refused": "server_ready"}
    assert exit_["message"] == "Unregistered method called"
    assert "pwned" not in got["state"]["trame__template_main"]
    fresh = open_page(browser, served["url"])
    assert fresh.locator("[data-testid=pwned]").count() == 0
    assert fresh.evaluate("() => window.pwned") is None
    fresh.close()


# The page a foreign origin serves to hand itself the served page's connection: it opens the
# page with trame's message-channel parameters (?wsChannel=1&iframe=1) and posts it ports;
# trame's client would take the first, fetch its session secret (POST /paraview/) and speak
# wslink over the foreign port. Everything that comes over a port is kept in window.got.
CHANNEL_ATTACK = """<!doctype html><meta charset="utf-8"><title>evil</title><script>
window.got = [];
window.attack = url => {
  const w = window.open(url, "victim");
  const timer = setInterval(() => {
    const ch = new MessageChannel();
    ch.port1.onmessage = e => window.got.push(JSON.stringify(e.data, (k, v) =>
      v instanceof ArrayBuffer ? Array.from(new Uint8Array(v)) : v));
    try { w.postMessage("trame-ws-channel-init", "*", [ch.port2]); } catch (e) {}
  }, 100);
  setTimeout(() => clearInterval(timer), 8000);
};
</script>"""


@pytest.mark.parametrize("params", ["wsChannel=1&iframe=1", "wsChannel=1", "iframe=1",
                                    "wsProxy=1", "enableSharedArrayBufferServiceWorker=1"])
def test_a_foreign_page_cannot_hand_itself_the_page_s_connection(served, browser, params):
    """The real attack, in Chromium: a page of another origin opens the served page with
    parameters that hand trame's connection to another window and posts it MessageChannel
    ports. The served page refuses them (400, one line): it loads no client, asks for no
    secret and sends nothing over the ports."""
    class Evil(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(CHANNEL_ATTACK.encode())

        def log_message(self, *args):
            pass
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Evil)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    context = browser.new_context()
    evil = context.new_page()
    seen = []                                # every request of every page of this context
    context.on("request", lambda r: seen.append(r.url))
    responses = []
    context.on("response", lambda r: responses.append((r.url, r.status)))
    try:
        evil.goto(f"http://127.0.0.1:{httpd.server_address[1]}/")
        with context.expect_page() as opened:
            evil.evaluate(f"url => window.attack(url)", f"{served['url']}?{params}")
        victim = opened.value
        victim.wait_for_load_state()
        time.sleep(9)                        # the attack posts ports for 8 s
        assert evil.evaluate("() => window.got") == []
        page_url = f"{served['url']}?{params}"
        assert (page_url, 400) in responses, responses
        assert not any("/paraview/" in url for url in seen), seen
        assert not any(url.endswith(".js") for url in seen), seen     # no client ran
        assert "takes no" in victim.inner_text("body")
    finally:
        context.close()
        httpd.shutdown()


def test_a_malformed_call_is_answered_in_one_line_with_no_trace(served):
    """A same-origin client's calls that the server cannot take: before, wslink answered each
    with the Python traceback (the server's paths) and printed it in the server's log."""
    host = f"127.0.0.1:{served['port']}"
    secret = json.loads(request(served, "/paraview/", "POST", b"{}", Host=host,
                                Origin=f"http://{host}")[2])["secret"]
    hello, *replies, got = wslink(served, secret, [
        ("trame.trigger", ["mg_frame", "not a list of arguments"]),
        ("trame.trigger", [["a name that is a list"], [], {}]),
        ("trame.state.get", [1, 2, 3]),
        ("trame.lifecycle.update", []),
        {"wslink": "1.0", "id": "rpc:c0:90", "args": []},                  # no method
        {"wslink": "1.0", "id": "rpc:c0:91", "method": "trame.trigger", "args": "mg_frame"},
        ("trame.state.get", [])])
    assert "clientID" in hello and "cards" in got["state"]            # the connection lives on
    for reply in replies:
        text = reply.get("error") or reply.get("message")
        assert isinstance(text, str) and "\n" not in text and text.endswith("refused"), reply
        assert set(reply) <= {"error", "code", "message"}, reply       # no data: no trace
        assert ".py" not in repr(reply) and "Traceback" not in repr(reply), reply
    time.sleep(0.3)
    log = (served["dir"] / "server.log").read_text()
    assert "Traceback" not in log and "malformed call of trame.trigger" in log
