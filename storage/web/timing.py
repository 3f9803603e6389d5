"""Measure the web page on a run file: `python -m storage.web.timing RUN.h5 [--rollout ID]`.

Server side, per plot kind: building the plotly figure (`storage.web.views`), its size as
msgpack (what trame sends), and drawing the same figure to PNG with matplotlib (`plot`).
In headless Chromium (Debian's `chromium`): server start to page, time from choosing a plot tab
to the figure drawn, and the 3D replay's images received per second while playing.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from storage import plots
from storage.browse import resolve_rollout
from storage.reader import Run
from storage.web import views

CHROMIUM = "/usr/bin/chromium"
COUNT_IMAGES = """() => { window.__images = 0;
  const img = document.querySelector('[data-testid=scene] img'); new MutationObserver(() => window.__images++).observe(img,
  {attributes: true, attributeFilter: ['src']}); }"""
ANY_PLOT_DRAWN = """() => {
  const g = document.querySelector('[data-testid=rollout_plot] .js-plotly-plot');
  return !!(g && g.querySelector('.scatterlayer path')) }"""
PLOT_DRAWN = """(title) => {
  const g = document.querySelector('[data-testid=rollout_plot] .js-plotly-plot'); return !!(g && g.layout && g.layout.title && g.layout.title.text === title
  && g.querySelector('.scatterlayer path')) }"""


def server_side(run, rollout: int) -> list[tuple]:
    import msgpack
    rows = []
    for kind in plots.rollout_kinds(run):
        t = time.perf_counter()
        fig = views.rollout_figure(run, rollout, kind)
        build = time.perf_counter() - t
        size = len(msgpack.packb(fig))
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            plots.draw(plots.ROLLOUT_FIGURES[kind][0](run, rollout), Path(d) / "x.png")
            png = time.perf_counter() - t
        rows.append((kind, len(fig["data"]), build, size, png, fig["layout"]["title"]["text"]))
    return rows


def in_browser(path: str, rollout_key: str, titles: dict, seconds: float = 3.0) -> dict:
    """titles: {plot kind: its figure's title}, to know when the page shows it."""
    from playwright.sync_api import sync_playwright
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    server = subprocess.Popen([sys.executable, "-m", "optimize.cli", "serve", path, "--port",
                               str(port)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, env={**os.environ})
    out = {}
    try:
        server.stdout.readline()
        out["server start (s)"] = time.perf_counter() - t0
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1600, "height": 1300})
            t = time.perf_counter()
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("[data-testid=run_card]")
            out["page to run cards (s)"] = time.perf_counter() - t
            page.wait_for_function(ANY_PLOT_DRAWN, timeout=60_000)     # the default rollout's
            out["page to first plot (s)"] = time.perf_counter() - t
            page.click(f"[data-testid=rollouts] tr[data-key='{rollout_key}']")
            for kind, title in [*list(titles.items())[1:], *list(titles.items())[:1]]:
                t = time.perf_counter()
                page.get_by_role("tab", name=kind).click()
                page.wait_for_function(PLOT_DRAWN, arg=title, timeout=60_000)
                out[f"tab {kind} to plot (s)"] = time.perf_counter() - t
            page.evaluate(COUNT_IMAGES)
            page.click("[data-testid=play]")
            page.wait_for_timeout(seconds * 1000)
            out["3D images per second"] = page.evaluate("window.__images") / seconds
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", metavar="RUN.h5")
    parser.add_argument("--rollout", default="best", metavar="best|ID")
    args = parser.parse_args(argv)
    run = Run(args.run)
    rollout = resolve_rollout(run, args.rollout)
    rows = server_side(run, rollout)
    print(f"{'plot':8} {'traces':>6} {'plotly build (s)':>16} {'msgpack (kB)':>12} "
          f"{'matplotlib PNG (s)':>18}")
    for kind, n, build, size, png, _ in rows:
        print(f"{kind:8} {n:6d} {build:16.3f} {size / 1e3:12.0f} {png:18.3f}")
    for k, v in in_browser(args.run, f"0:{rollout}", {r[0]: r[5] for r in rows}).items():
        print(f"{k:28} {v:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
