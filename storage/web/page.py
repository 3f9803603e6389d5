"""The page layout (Vuetify 3 widgets bound to the state that `storage.web.app` fills).

Top: one card per run side by side (what `browse` prints, plus seed, software and the
experiment text; simulations after the optimizations, marked). Middle: convergence of the
optimizations; the rollout table of every run, sortable by any column and filtered by run,
generation and failure reason. Bottom, for the chosen row: its details (as `show`), its plots
(as `plot`) and its 3D replay with play/pause, a time slider and a camera to drag (as
`replay`). Elements that tests look for carry `data-testid`.

Each browser tab has its own view: the selection, filters, sort, plot tab, frame, camera and
play state are client-only trame state (`VIEW_STATE`), never sent to the server; the tab asks
the server for what it shows through triggers that answer only it (`PAGE_JS`, window.musclegait:
mg_rollout, mg_figure, mg_frame). The 3D view is an image the server renders for the frame and
camera the tab asks for; playing is the tab's own loop, in real time (it skips frames when
rendering lags).
"""
from __future__ import annotations

# the per-tab state (trame client-only) and its value in a fresh tab
VIEW_STATE = dict(selected=None, filter_run=None, filter_gen=None, filter_fail=None,
                  table_sort=[{"key": "fitness", "order": "asc"}], details=None, plot_kinds=[],
                  plot_kind=None, rollout_fig={"data": [], "layout": {}}, rollout_error=None,
                  scene_error=None, scene_image=None, frame=0, n_frames=1, frame_label="",
                  playing=False)

PAGE_JS = r"""
(() => {
  if (window.musclegait) return;
  const S = () => window.trame.state, T = (...a) => window.trame.trigger(...a);
  const cam = { azimuth: 0, elevation: 0, zoom: 1 };
  let selectToken = 0, figureToken = 0, playToken = 0, wanted = null, pumping = null;
  const mg = window.musclegait = {
    // the rows this tab's filters let through (filters and sort never leave the tab)
    rows(rows, run, gen, fail) {
      return (rows || []).filter(r => (run == null || r.n === run)
        && (gen == null || r.generation === gen) && (fail == null || r.failure_key === fail));
    },
    // fitness sorts numerically; a simulation's rollout (no fitness) after every other
    byFitness(a, b) {
      if (a == null || b == null) return a == null ? (b == null ? 0 : 1) : -1;
      return a - b;
    },
    async select(key) {
      if (key != null && key === S().get('selected') && S().get('details')) return;
      const token = ++selectToken, figures = figureToken;
      mg.stop();
      await S().update({ selected: key });
      const r = await T('mg_rollout', [key, S().get('plot_kind')]);
      if (token !== selectToken) return;
      // a plot tab chosen while this answer was on its way wins
      const kind = figures !== figureToken && r.plot_kinds.includes(S().get('plot_kind'))
        ? S().get('plot_kind') : r.plot_kind;
      await S().update({ ...r, plot_kind: kind, frame: 0, n_frames: 1, frame_label: '' });
      const frame = mg.seek(0);           // the frame first: it is the quicker answer
      if (kind != null) await mg.plot(kind);
      return frame;
    },
    async plot(kind) {
      const token = ++figureToken, key = S().get('selected');
      await S().update({ plot_kind: kind });
      const r = await T('mg_figure', [key, kind]);
      if (token === figureToken && S().get('selected') === key) await S().update(r);
    },
    seek(k) {
      wanted = Math.max(0, Math.round(Number(k) || 0));
      S().update({ frame: wanted });
      if (!pumping) pumping = (async () => {
        try {
          while (wanted !== null) {
            const frame = wanted, key = S().get('selected');
            wanted = null;
            const r = await T('mg_frame', [key, frame, { ...cam }]);
            if (S().get('selected') === key) await S().update(r);
          }
        } finally { pumping = null; }
      })();
      return pumping;
    },
    toggle() { return S().get('playing') ? mg.stop() : mg.play(); },
    stop() { playToken++; S().update({ playing: false }); },
    async play() {
      if (S().get('scene_error')) return;
      const token = ++playToken, fps = S().get('play_fps') || 20, n = S().get('n_frames');
      let first = S().get('frame');
      if (first >= n - 1) first = 0;
      await S().update({ playing: true });
      const start = performance.now();
      while (token === playToken) {
        const k = Math.min(first + Math.floor((performance.now() - start) * fps / 1000), n - 1);
        await mg.seek(k);
        if (k >= n - 1) break;
        const next = start + (k - first + 1) * 1000 / fps;
        await new Promise(done => setTimeout(done, Math.max(0, next - performance.now())));
      }
      if (token === playToken) S().update({ playing: false });
    },
    camera: cam,
  };
  // drag the 3D view to turn the camera about the followed point, wheel to zoom,
  // double-click to reset: the tab's own camera, sent with each frame it asks for
  let drag = null;
  const inScene = e => e.target.closest && e.target.closest('[data-testid=scene] img');
  document.addEventListener('pointerdown', e => {
    if (!inScene(e)) return;
    drag = { x: e.clientX, y: e.clientY }; e.preventDefault();
  });
  document.addEventListener('pointermove', e => {
    if (!drag) return;
    cam.azimuth = (cam.azimuth - 0.4 * (e.clientX - drag.x)) % 360;
    cam.elevation = Math.max(-80, Math.min(80, cam.elevation + 0.4 * (e.clientY - drag.y)));
    drag = { x: e.clientX, y: e.clientY };
    mg.seek(S().get('frame'));
  });
  document.addEventListener('pointerup', () => { drag = null; });
  document.addEventListener('wheel', e => {
    if (!inScene(e)) return;
    e.preventDefault();
    cam.zoom = Math.max(0.3, Math.min(5, cam.zoom * Math.exp(-0.001 * e.deltaY)));
    mg.seek(S().get('frame'));
  }, { passive: false });
  document.addEventListener('dblclick', e => {
    if (!inScene(e)) return;
    Object.assign(cam, { azimuth: 0, elevation: 0, zoom: 1 });
    mg.seek(S().get('frame'));
  });
  // a fresh tab opens on the server's default; a tab whose run went bad falls back to it
  const check = (first) => {
    const key = S().get('selected'), cards = S().get('cards') || [], d = S().get('default_key');
    const n = key == null ? -1 : Number(String(key).split(':')[0]);
    const bad = key == null || !cards[n] || !!cards[n].error;
    if (first || (bad && d !== key)) mg.select(bad ? d : key);
  };
  S().addListener(({ type, keys }) => {
    if (type === 'dirty-state' && (keys.includes('cards') || keys.includes('default_key'))) {
      check(false);
    }
  });
  check(true);
})();
"""


def layout(server) -> None:
    """Lay out the page of `server`."""
    from trame.ui.vuetify3 import VAppLayout
    from trame.widgets import client, html, plotly
    from trame.widgets import vuetify3 as v

    with VAppLayout(server, full_height=True):
        client.Script(PAGE_JS)
        with v.VAppBar(density="compact", color="blue-grey-darken-3"):
            v.VAppBarTitle("{{ title }}")
            v.VChip("{{ live_count ? 'live: ' + live_count + ' being written · updated ' + "
                    "updated : 'finished · read ' + updated }}",
                    color=("live_count ? 'green-lighten-3' : 'grey-lighten-2'",), size="small",
                    classes="mr-4", variant="outlined", **tid("updated"))
        with v.VMain(), v.VContainer(fluid=True, classes="pa-3"):
            _run_cards(v, html)
            with v.VRow(dense=True):
                with v.VCol(cols=12, lg=5), v.VCard(title="Convergence", density="compact"):
                    _figure(html, plotly, "convergence_fig", "convergence")
                with v.VCol(cols=12, lg=7):
                    _rollout_table(v)
            with v.VRow(dense=True):
                with v.VCol(cols=12, lg=7):
                    _rollout_plots(v, html, plotly)
                with v.VCol(cols=12, lg=5), v.VCard(title="3D replay", density="compact"):
                    _scene(v, html)


def tid(name: str) -> dict:
    """A `data-testid` attribute (trame passes only declared attributes to a widget)."""
    return {"data_testid": name, "__properties": [("data_testid", "data-testid")]}


def _figure(html, plotly, key: str, testid: str) -> None:
    """A plotly figure in a box as tall as its layout asks (plotly fills its parent)."""
    with html.Div(style=(f"'position: relative; height: ' + ({key}.layout.height || 360) "
                         "+ 'px'",), **tid(testid)):
        plotly.Figure(state_variable_name=key, display_logo=False, responsive=True)


def _run_cards(v, html) -> None:
    with v.VRow(dense=True):
        with v.VCol(v_for="(c, i) in cards", key="i", style=("{order: c.kind === 'simulation' "
                                                             "? 1 : 0}",),
                    cols=12, md=("12 / Math.min(cards.length, 3)",)):
            with v.VCard(density="compact", **tid("run_card")):
                with v.VCardTitle(classes="d-flex align-center"):
                    html.Span("{{ c.name }}")
                    v.VChip("simulation", v_if="c.kind === 'simulation'", size="x-small",
                            classes="ml-2", color="indigo", **tid("card_simulation"))
                    v.VChip("being written", v_if="c.live", size="x-small", classes="ml-2",
                            color="green", **tid("card_live"))
                v.VCardSubtitle("{{ c.folder }}", **tid("card_folder"))
                with v.VCardText():
                    v.VAlert(v_if="c.error", text=("c.error",), type="error", density="compact",
                             variant="tonal", **tid("run_error"))
                    with html.Div(v_else=True):
                        html.Div("created {{ c.created }} · seed {{ c.seed }} · "
                                 "{{ c.platform }}")
                        html.Div("software: {{ c.software }}", classes="text-caption")
                        html.Div("{{ c.simulation_text }}", v_if="c.kind === 'simulation'")
                        with html.Div(v_else=True):
                            html.Div("generations <b data-testid='generations'>"
                                     "{{ c.generations }}</b>, rollouts {{ c.rollouts }}, "
                                     "parameters {{ c.params }}")
                            html.Div("best fitness <b>{{ c.best_fitness ?? '-' }}</b> "
                                     "(rollout {{ c.best_id ?? '-' }})")
                            html.Div("failures: {{ c.failures_text }}")
                        html.Div("logged: {{ c.logged }} at {{ c.rate_hz }} Hz")
                        with v.VExpansionPanels(classes="mt-2"), v.VExpansionPanel(
                                title="experiment"):
                            with v.VExpansionPanelText():
                                html.Pre("{{ c.experiment_text }}",
                                         style="font-size: 12px; white-space: pre-wrap;")


def _rollout_table(v) -> None:
    with v.VCard(title="Rollouts", density="compact"):
        with v.VCardText():
            with v.VRow(dense=True):
                with v.VCol():
                    v.VSelect(label="run", v_model=("filter_run",), items=("run_options",),
                              clearable=True, density="compact", hide_details=True,
                              **tid("filter_run"))
                with v.VCol():
                    v.VSelect(label="generation", v_model=("filter_gen",),
                              items=("gen_options",), clearable=True, density="compact",
                              hide_details=True, **tid("filter_gen"))
                with v.VCol():
                    v.VSelect(label="failure", v_model=("filter_fail",),
                              items=("fail_options",), clearable=True, density="compact",
                              hide_details=True, **tid("filter_fail"))
            v.VDataTable(
                headers=("headers",), item_value="key", density="compact",
                items=("window.musclegait.rows(rows, filter_run, filter_gen, filter_fail)",),
                items_per_page=15, hover=True, **tid("rollouts"),
                sort_by=("table_sort",), update_sortBy="table_sort = $event",
                custom_key_sort=("{fitness: window.musclegait.byFitness}",),
                row_props=("({item}) => ({class: item.key === selected ? "
                           "'bg-light-blue-lighten-4' : '', 'data-key': item.key})",),
                click_row="(e, {item}) => window.musclegait.select(item.key)",
                __events=[("click_row", "click:row")])


def _rollout_plots(v, html, plotly) -> None:
    with v.VCard(density="compact"):
        v.VCardTitle("Rollout {{ details ? details.run + ' #' + details.id : '' }}")
        with v.VCardText():
            with html.Div(v_if="details", classes="text-body-2 mb-2", **tid("details")):
                html.Div("generation {{ details.generation }}, index {{ details.index }}; "
                         "fitness <b>{{ details.fitness ?? '-' }}</b>; duration "
                         "{{ details.duration.toFixed(3) }} s, wall "
                         "{{ details.wall_time.toFixed(3) }} s; failure: "
                         "{{ details.failure ? details.failure + ' at ' + "
                         "details.failure_time.toFixed(3) + ' s' : 'none' }}")
                html.Div("params: {{ details.params_text }}", v_if="details.params_text",
                         classes="text-caption", **tid("details_params"))
                html.Div("terms: {{ details.terms_text }}", v_if="details.terms_text",
                         classes="text-caption", **tid("details_terms"))
            v.VAlert(v_if="rollout_error", text=("rollout_error",), type="info",
                     density="compact", variant="tonal", **tid("rollout_error"))
            with v.VTabs(model_value=("plot_kind",), density="compact",
                         update_modelValue="window.musclegait.plot($event)", **tid("plot_tabs")):
                v.VTab("{{ k }}", v_for="k in plot_kinds", key="k", value=("k",))
            _figure(html, plotly, "rollout_fig", "rollout_plot")


def _scene(v, html) -> None:
    with v.VCardText():
        v.VAlert(v_if="scene_error", text=("scene_error",), type="info", density="compact",
                 variant="tonal")
        with html.Div(style="height: 460px; display: flex; align-items: center; "
                            "justify-content: center; background: white;", **tid("scene")):
            html.Img(v_if="scene_image", src=("scene_image",), draggable="false",
                     title="drag: turn the camera, wheel: zoom, double-click: reset",
                     style="max-width: 100%; max-height: 100%; cursor: grab; "
                           "user-select: none; touch-action: none;")
        with v.VRow(align="center", dense=True, classes="mt-1"):
            with v.VCol(cols="auto"):
                v.VBtn(icon=("playing ? 'mdi-pause' : 'mdi-play'",),
                       click="window.musclegait.toggle()", size="small",
                       disabled=("!!scene_error",), **tid("play"))
            with v.VCol():
                v.VSlider(model_value=("frame",), min=0, max=("n_frames - 1",), step=1,
                          hide_details=True, disabled=("!!scene_error",),
                          update_modelValue="window.musclegait.seek($event)", **tid("slider"))
            with v.VCol(cols="auto"):
                html.Span("{{ frame_label }}", classes="text-caption", **tid("frame_label"))
