// The meshdeploy dashboard: plain modules on the REST API of the server that serves it.
// Pages by URL hash: `#/` the jobs, `#/new` a new job, `#/jobs/{id}` one job, `#/studies`
// and `#/studies/{id}`, `#/compare?ids=a,b`. Live updates read the SSE
// streams with `fetch` (not EventSource), so they carry the API key when the server asks
// for one. Errors (uncaught, rejected promises, console errors) are shown in the banner and
// kept in `window.meshdeploy.errors`.

const state = {
  errors: [],
  plots: {},
  timers: [],
  aborts: [],
  views: [],
  netView: null,
  painted: null,
};
window.meshdeploy = state;

const $ = (sel, root = document) => root.querySelector(sel);
const el = (tag, attrs = {}, ...children) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null) e.setAttribute(k, v);
  }
  for (const c of children.flat(Infinity)) {
    if (c !== undefined && c !== null) e.append(c instanceof Node ? c : String(c));
  }
  return e;
};

// ---- errors -------------------------------------------------------------------------

function report(message) {
  state.errors.push(String(message));
  const banner = $("#errors");
  banner.hidden = false;
  banner.textContent = state.errors.slice(-3).join("\n");
}
window.addEventListener("error", (e) => report(e.message));
window.addEventListener("unhandledrejection", (e) => report(e.reason?.message ?? e.reason));
// A library's console errors too (three.js reports a failed WebGL context so): kept, shown.
const consoleError = console.error.bind(console);
console.error = (...args) => {
  report(args.map((a) => (a instanceof Error ? a.message : String(a))).join(" "));
  consoleError(...args);
};

// ---- the API ------------------------------------------------------------------------

const keyInput = () => $("#api-key");
function headers(extra = {}) {
  const key = localStorage.getItem("meshdeploy.key");
  return key ? { ...extra, Authorization: `Bearer ${key}` } : extra;
}

/** An API error: the problem+json body's `detail`, with `field` when it names one. */
class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

async function api(path, options = {}) {
  const res = await fetch(path, { ...options, headers: headers(options.headers) });
  if (!res.ok) {
    let problem = {};
    try {
      problem = await res.json();
    } catch {
      problem = { detail: `${res.status} ${res.statusText}` };
    }
    throw new ApiError(res.status, problem);
  }
  return res;
}
const getJson = async (path) => (await api(path)).json();

/** Reads the SSE stream at `path`, calling `onEvent(name, data)` per event, until it ends. */
async function follow(path, onEvent) {
  const abort = new AbortController();
  state.aborts.push(abort);
  const res = await api(path, { signal: abort.signal, headers: { Accept: "text/event-stream" } });
  const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
  // The text since the last event, in pieces: a large event (a series chunk) arrives in
  // many reads, and each read alone is searched for an event's end (with the previous
  // read's last character, for an end that straddles two reads).
  let pieces = [];
  let last = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    const ended = (last + value).includes("\n\n");
    pieces.push(value);
    last = value.slice(-1) || last;
    if (!ended) continue;
    let text = pieces.join("");
    let end;
    while ((end = text.indexOf("\n\n")) >= 0) {
      event(text.slice(0, end), onEvent);
      text = text.slice(end + 2);
    }
    pieces = text ? [text] : [];
    last = text.slice(-1);
  }
}

/** One SSE event's block: its name and JSON data to `onEvent`; an `error` event throws. */
function event(block, onEvent) {
  let name = "message";
  const data = [];
  for (const line of block.split("\n")) {
    if (line.startsWith("event:")) name = line.slice(6).trim();
    else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
  }
  if (data.length === 0) return;
  if (name === "error") throw new Error(data.join("\n"));
  onEvent(name, JSON.parse(data.join("\n")));
}

// ---- numbers ------------------------------------------------------------------------

/** A number for people: 4 significant digits, no trailing zeros, exponent when far. */
function fmt(x, digits = 4) {
  if (x === null || x === undefined || !Number.isFinite(x)) return "–";
  if (x === 0) return "0";
  const a = Math.abs(x);
  if (a >= 1e6 || a < 1e-3) return x.toExponential(digits - 1).replace(/\.?0+e/, "e");
  return String(Number(x.toPrecision(digits)));
}
const deg = (rad) => (rad * 180) / Math.PI;
const when = (ms) => (ms ? new Date(ms).toLocaleString() : "–");

// ---- pages --------------------------------------------------------------------------

function leave() {
  for (const t of state.timers) clearInterval(t);
  for (const a of state.aborts) a.abort();
  for (const p of Object.values(state.plots)) p.destroy();
  for (const v of state.views) v.destroy();
  state.timers = [];
  state.aborts = [];
  state.plots = {};
  state.views = [];
  state.netView = null;
}

let routed = 0;
/** Whether the page that asks is still the one shown: a page left while it waited must not
 * draw over the next one (each page checks after every wait). */
function showing() {
  const generation = routed;
  return () => generation === routed;
}

async function route() {
  leave();
  const generation = ++routed;
  const main = $("#main");
  const hash = location.hash;
  const job = hash.match(/^#\/jobs\/([^/?]+)/);
  const study = hash.match(/^#\/studies\/([^/?]+)/);
  try {
    if (job) await jobPage(main, decodeURIComponent(job[1]));
    else if (study) await studyPage(main, decodeURIComponent(study[1]));
    else if (hash.startsWith("#/studies")) await studiesPage(main);
    else if (hash.startsWith("#/compare")) await comparePage(main);
    else if (hash.startsWith("#/new")) await newJobPage(main);
    else await jobsPage(main);
  } catch (e) {
    // A page left while it waited (its streams aborted) says nothing over the next one.
    if (generation !== routed || e.name === "AbortError") return;
    main.replaceChildren(el("p", { class: "status-failed" }, e.message));
    if (!(e instanceof ApiError)) report(e.message);
  }
}

const STATUSES = ["", "queued", "running", "succeeded", "failed", "cancelled"];

async function jobsPage(main) {
  const params = new URLSearchParams(location.hash.split("?")[1] || "");
  const status = params.get("status") || "";
  const filter = el(
    "select",
    { id: "status-filter", "aria-label": "Status" },
    STATUSES.map((s) => el("option", { value: s }, s || "all statuses")),
  );
  filter.value = status;
  filter.addEventListener("change", () => {
    location.hash = filter.value ? `#/?status=${filter.value}` : "#/";
  });
  const body = el("tbody");
  const more = el("button", { type: "button", hidden: "" }, "Older jobs");
  const selected = new Set();
  const compare = el("button", { type: "button", id: "compare-selected", disabled: "" }, "Compare selected");
  compare.addEventListener("click", () => {
    location.hash = `#/compare?ids=${[...selected].map(encodeURIComponent).join(",")}`;
  });
  const live = el("span", { id: "jobs-live", class: "muted" });
  main.replaceChildren(
    el("h1", {}, "Jobs"),
    el("div", { class: "toolbar" }, filter, compare, more, live),
    el(
      "div",
      { class: "table-wrap" },
      el(
        "table",
        { id: "jobs" },
        el("thead", {}, el("tr", {}, ["", "Name", "Status", "Progress", "Created", ""].map((h) => el("th", {}, h)))),
        body,
      ),
    ),
  );
  const pick = (id, on) => {
    if (on) selected.add(id);
    else selected.delete(id);
    compare.disabled = selected.size < 1;
  };
  const row = (job) =>
    el(
      "tr",
      { "data-id": job.id },
      el(
        "td",
        {},
        job.status === "succeeded"
          ? el("input", {
              type: "checkbox",
              "aria-label": `Compare ${job.name || job.id}`,
              "data-compare": job.id,
              ...(selected.has(job.id) ? { checked: "" } : {}),
              onchange: (e) => pick(job.id, e.target.checked),
            })
          : "",
      ),
      el("td", {}, el("a", { href: `#/jobs/${encodeURIComponent(job.id)}` }, job.name || job.id)),
      el("td", { class: `status-${job.status}` }, job.status),
      el("td", {}, job.status === "running" ? el("progress", { max: "1", value: job.progress.fraction }) : ""),
      el("td", {}, when(job.created_at_ms)),
      el(
        "td",
        {},
        job.status === "queued" || job.status === "running"
          ? el("button", { type: "button", onclick: () => cancel(job.id) }, "Cancel")
          : "",
      ),
    );
  const cancel = async (id) => {
    await api(`/v1/jobs/${encodeURIComponent(id)}`, { method: "DELETE" });
  };
  // The first page follows the server's stream of it; older pages are added below it on
  // request.
  let first = [];
  let older = [];
  let cursor = null;
  const show = () => {
    const onFirst = new Set(first.map((j) => j.id));
    body.replaceChildren(...first.map(row), ...older.filter((j) => !onFirst.has(j.id)).map(row));
    more.hidden = !cursor;
  };
  more.addEventListener("click", async () => {
    const q = new URLSearchParams({ limit: "50", cursor });
    if (status) q.set("status", status);
    const page = await getJson(`/v1/jobs?${q}`);
    older = older.concat(page.jobs);
    cursor = page.next_cursor;
    show();
  });
  const q = new URLSearchParams({ limit: "50" });
  if (status) q.set("status", status);
  let pages = 0;
  let listed;
  const firstListing = new Promise((resolve) => (listed = resolve));
  const stream = follow(`/v1/jobs/events?${q}`, (name, page) => {
    if (name !== "jobs") return;
    first = page.jobs;
    if (older.length === 0) cursor = page.next_cursor;
    pages += 1;
    live.textContent = "live";
    live.dataset.pages = String(pages);
    show();
    listed();
  });
  // The page is usable once the first listing is in; the stream goes on behind it.
  await Promise.race([firstListing, stream]);
  // A stream that ends (the server stopping) or fails leaves the list as it last was.
  stream.then(
    () => (live.textContent = "not live: reload the page"),
    (e) => {
      if (e.name !== "AbortError") {
        live.textContent = "not live: reload the page";
        report(e.message);
      }
    },
  );
}

async function jobPage(main, id) {
  const shown = showing();
  const path = `/v1/jobs/${encodeURIComponent(id)}`;
  let job = await getJson(path);
  if (!shown()) return;
  const head = el("div");
  const content = el("div");
  main.replaceChildren(head, content);
  const showHead = () =>
    head.replaceChildren(
      el("h1", {}, job.name || job.id),
      el(
        "p",
        {},
        el("span", { id: "job-status", class: `status-${job.status}` }, job.status),
        job.status === "running" || job.status === "queued"
          ? [" ", el("progress", { max: "1", value: job.progress.fraction }), ` ${job.progress.phase ?? ""}`]
          : "",
        job.cached ? " (from the cache)" : "",
      ),
    );
  showHead();
  // A job followed to its end brings its series in the stream's chunks (in order, each
  // row once); one already finished is read whole.
  let series = null;
  if (job.status === "queued" || job.status === "running") {
    let rows = 0;
    await follow(`${path}/events?chunk_rows=20000`, (name, data) => {
      if (name === "progress" || name === "done" || name === "failed" || name === "cancelled") {
        job = data;
        showHead();
      } else if (name === "series" && data.offset === rows) {
        series ||= Object.fromEntries(Object.keys(data.series).map((k) => [k, []]));
        for (const [k, column] of Object.entries(data.series)) {
          for (const v of column) series[k].push(v);
        }
        rows += data.rows;
      }
    });
    job = await getJson(path);
    if (!shown()) return;
    showHead();
    if (series && rows !== job.samples) series = null;
  }
  if (job.status !== "succeeded") {
    content.replaceChildren(el("p", { class: "status-failed" }, job.error || job.status));
    return;
  }
  series ||= await getJson(`${path}/series?format=json`);
  if (!shown()) return;
  renderResult(content, job, series, path);
}

// ---- a new job ----------------------------------------------------------------------

/** The form's fields: the job's path (as the API names it in errors), label, kind. */
const FIELDS = [
  ["name", "Name", "text"],
  ["truss.bays", "Bays n (even)", "number"],
  ["truss.batten_length", "Batten length R1 [m]", "number"],
  ["truss.longeron_length", "Longeron length R2 [m]", "number"],
  ["gravity", "Gravity [m/s², x y z]", "vector"],
  ["damping.hinge", "Hinge damping (in the job's unit)", "number"],
  ["motion.three_stage.duration", "Deployment time [s]", "number"],
  ["elastic.cable_net.generate.rings", "Net rings R", "number"],
  ["elastic.cable_net.generate.focal_length", "Focal length F [m]", "number"],
  ["elastic.cable_net.generate.stiffness", "Net stiffness k [N/m]", "number"],
  ["samples", "Samples", "number"],
  ["actual_motion", "Actual motion (a cable that can only pull)", "checkbox"],
];

const getPath = (obj, path) => path.split(".").reduce((o, k) => (o && typeof o === "object" ? o[k] : undefined), obj);
function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) {
    if (typeof o[k] !== "object" || o[k] === null) o[k] = {};
    o = o[k];
  }
  if (value === undefined) delete o[keys.at(-1)];
  else o[keys.at(-1)] = value;
}

async function newJobPage(main) {
  const shown = showing();
  const examples = await getJson("/ui/examples.json");
  if (!shown()) return;
  const picker = el("select", { id: "example", "aria-label": "Example" }, examples.map((e) => el("option", { value: e }, e)));
  const editor = el("textarea", { id: "job-json", rows: "28", spellcheck: "false", "aria-label": "Job JSON" });
  const editorError = el("p", { id: "job-json-error", class: "field-error", role: "alert" });
  const inputs = {};
  const form = el(
    "form",
    { id: "job-form", class: "job-form" },
    FIELDS.map(([path, label, kind]) => {
      const input = el("input", { id: `field-${path}`, "data-path": path, type: kind === "checkbox" ? "checkbox" : "text", inputmode: kind === "number" ? "decimal" : undefined });
      inputs[path] = input;
      input.addEventListener("change", () => fromForm(path, kind, input));
      return el(
        "div",
        { class: "field" },
        el("label", { for: input.id }, label),
        input,
        el("span", { class: "field-error", id: `error-${path}`, role: "alert" }),
      );
    }),
  );
  const submit = el("button", { type: "button", id: "submit-job" }, "Submit");
  main.replaceChildren(
    el("h1", {}, "New job"),
    el("div", { class: "toolbar" }, el("label", {}, "Example ", picker), submit),
    el("div", { class: "new-job" }, form, el("div", { class: "editor" }, editor, editorError)),
  );
  const clearErrors = () => {
    for (const e of main.querySelectorAll(".field-error")) e.textContent = "";
    for (const i of Object.values(inputs)) i.removeAttribute("aria-invalid");
  };
  const parsed = () => {
    try {
      return JSON.parse(editor.value);
    } catch (e) {
      editorError.textContent = `The job is not JSON: ${e.message}`;
      return null;
    }
  };
  // The JSON is what is submitted; the form shows and edits its common fields.
  const toForm = () => {
    const job = parsed();
    if (!job) return;
    for (const [path, , kind] of FIELDS) {
      const v = getPath(job, path);
      if (kind === "checkbox") inputs[path].checked = v === true;
      else if (kind === "vector") inputs[path].value = Array.isArray(v) ? v.join(" ") : "";
      else inputs[path].value = v === undefined ? "" : String(v);
      inputs[path].disabled = v === undefined && path.startsWith("elastic.cable_net");
    }
  };
  const fromForm = (path, kind, input) => {
    const job = parsed();
    if (!job) return;
    let v;
    if (kind === "checkbox") v = input.checked || undefined;
    else if (input.value.trim() === "") v = undefined;
    else if (kind === "vector") v = input.value.trim().split(/[\s,]+/).map(Number);
    else if (kind === "number") v = Number(input.value);
    else v = input.value;
    setPath(job, path, v);
    editor.value = JSON.stringify(job, null, 2);
  };
  editor.addEventListener("change", () => {
    clearErrors();
    toForm();
  });
  const load = async () => {
    editor.value = await (await api(`/ui/examples/${encodeURIComponent(picker.value)}`)).text();
    clearErrors();
    toForm();
  };
  picker.addEventListener("change", load);
  submit.addEventListener("click", async () => {
    clearErrors();
    if (!parsed()) return;
    try {
      const res = await api("/v1/jobs", { method: "POST", headers: { "Content-Type": "application/json" }, body: editor.value });
      const job = await res.json();
      location.hash = `#/jobs/${encodeURIComponent(job.id)}`;
    } catch (e) {
      if (!(e instanceof ApiError)) throw e;
      // The error beside the field it names (or the nearest field above it), else
      // beneath the editor.
      const field = e.problem.field || "";
      const path = FIELDS.map(([p]) => p)
        .filter((p) => field === p || field.startsWith(`${p}.`) || field.startsWith(`${p}[`))
        .sort((a, b) => b.length - a.length)[0];
      if (path) {
        $(`#error-${CSS.escape(path)}`).textContent = e.message;
        inputs[path].setAttribute("aria-invalid", "true");
        inputs[path].focus();
      } else {
        editorError.textContent = field ? `${field}: ${e.message}` : e.message;
      }
    }
  });
  await load();
}

// ---- a job's result ------------------------------------------------------------------

function card(label, value, attrs = {}) {
  return el("div", { class: "card" }, el("div", { class: "label" }, label), el("div", { class: "value", ...attrs }, value));
}

function renderResult(content, job, series, path) {
  const s = job.summary || {};
  const feas = s.feasibility;
  const cards = el("div", { class: "cards" });
  if (s.peak_driving_force) {
    const p = s.peak_driving_force;
    cards.append(card("Peak driving force", `${fmt(p.value)} N at ${fmt(p.t)} s, ${fmt(deg(p.phi))}°`));
  }
  if (feas) {
    cards.append(
      card("Feasibility", feas.verdict, { id: "verdict", class: `value ${feas.feasible ? "feasible" : "infeasible"}` }),
      card("Least cable tension allowed", `${fmt(feas.min_tension)} N`),
    );
  }
  if (s.final_energies) {
    const e = s.final_energies;
    cards.append(card("Final energies", `elastic ${fmt(e.elastic)} J, dissipated ${fmt(e.dissipated)} J, drive ${fmt(e.drive_work)} J`));
  }
  const act = s.actual_motion;
  if (act) {
    cards.append(
      card(
        "Latch (actual motion)",
        act.latch_time === undefined || act.latch_time === null
          ? "not reached"
          : `at ${fmt(act.latch_time)} s, ${fmt(deg(act.latch_phi_dot))}°/s, ${fmt(act.latch_kinetic_energy)} J`,
        { id: "latch" },
      ),
    );
  }
  const net = s.cable_net;
  if (net) {
    cards.append(
      card("Net taut from", net.onset_angle === null || net.onset_angle === undefined ? "slack throughout" : `${fmt(deg(net.onset_angle))}°`),
    );
    if (net.peak_tension) {
      const p = net.peak_tension;
      cards.append(card("Peak net tension", `${fmt(p.value)} N (${p.group} ${p.element}) at ${fmt(deg(p.phi))}°`));
    }
  }
  const downloads = el(
    "div",
    { class: "toolbar" },
    el("button", { type: "button", onclick: () => download(`${path}/series?format=csv`, `${job.id}.csv`) }, "Download CSV"),
    el("button", { type: "button", onclick: () => download(`${path}/series?format=json`, `${job.id}.json`) }, "Download JSON"),
  );
  const xChoice = el(
    "select",
    { id: "x-axis", "aria-label": "Plot against" },
    el("option", { value: "t" }, "against time"),
    el("option", { value: "phi" }, "against angle"),
  );
  downloads.prepend(xChoice);
  const plots = el("div", { class: "plots" });
  const warnings = (s.warnings || []).map((w) => el("li", {}, w));
  const netSection = net ? el("section", { id: "net-section", class: "net" }) : "";
  content.replaceChildren(cards, downloads, plots, netSection, warnings.length ? el("ul", { class: "warnings" }, warnings) : "");
  const draw = () => {
    for (const p of Object.values(state.plots)) p.destroy();
    state.plots = {};
    plots.replaceChildren();
    drawPlots(plots, series, s, xChoice.value);
  };
  xChoice.addEventListener("change", draw);
  draw();
  // When the plots are on screen [ms since the page's navigation]: the next frame's start.
  requestAnimationFrame(() => (state.painted = performance.now()));
  if (net) showNet(netSection, path, net).catch((e) => report(e.message));
}

// ---- the net view ---------------------------------------------------------------------

/**
 * The net at a chosen angle: a slider over the solved angles (the summary's group
 * histories; else steps of 0.5 deg over the job's range), each angle's state fetched once
 * from `GET /v1/jobs/{id}/net` and kept.
 */
async function showNet(section, path, net) {
  const shown = showing();
  const { createNetView, RAMP_CSS } = await import("/ui/net-view.js");
  if (!shown()) return;
  const slider = el("input", { type: "range", id: "net-phi", min: "0", step: "1", "aria-label": "Deployment angle of the net view" });
  const label = el("output", { id: "net-phi-value", for: "net-phi" });
  const infoLine = el("p", { id: "net-info", class: "net-info" });
  const peak = net.peak_tension?.value ?? 0;
  const legend = el(
    "div",
    { class: "legend" },
    el("span", {}, "0 N"),
    el("span", { class: "ramp", style: `background: ${RAMP_CSS}` }),
    el("span", {}, `${fmt(peak)} N`),
    el("span", { class: "slack-key" }, "slack"),
    el("span", { class: "truss-key" }, "truss"),
  );
  const holder = el("div", { class: "net-view", id: "net-view" });
  section.replaceChildren(el("h2", {}, "Net"), el("div", { class: "toolbar" }, el("label", { for: "net-phi" }, "Angle "), slider, label), legend, holder, infoLine);
  const view = createNetView(holder);
  state.netView = view.info;
  state.views.push(view);
  // The first state (at 90 deg, the design) gives the range when the summary has no angles.
  const cache = new Map();
  const fetchState = (phiDeg) => {
    const key = phiDeg.toFixed(9);
    if (!cache.has(key)) cache.set(key, getJson(`${path}/net?phi_deg=${encodeURIComponent(phiDeg)}`));
    return cache.get(key);
  };
  const first = await fetchState(90);
  if (!shown()) return;
  let angles = (net.group_tensions?.phi || []).map(deg);
  if (angles.length < 2) {
    const [lo, hi] = first.phi_range_deg;
    const steps = Math.max(1, Math.round((hi - lo) / 0.5));
    angles = Array.from({ length: steps + 1 }, (_, i) => lo + ((hi - lo) * i) / steps);
  }
  // The solved angles are in range by construction; the ends are clamped to it exactly.
  angles = angles.map((a) => Math.min(first.phi_range_deg[1], Math.max(first.phi_range_deg[0], a)));
  slider.max = String(angles.length - 1);
  slider.value = String(angles.length - 1);
  let ticketed = 0;
  const show = async () => {
    const ticket = ++ticketed;
    const phiDeg = angles[Number(slider.value)];
    label.textContent = `${fmt(phiDeg)}°`;
    const st = Number(slider.value) === angles.length - 1 && Math.abs(phiDeg - 90) < 1e-9 ? first : await fetchState(phiDeg);
    if (ticket !== ticketed || !shown()) return;
    await view.show(st, peak);
    const largest = Math.max(0, ...st.elements.map((e) => e.tension));
    infoLine.textContent = `φ = ${fmt(st.phi_deg)}°: ${st.elements.length} elements, ${st.slack_elements} slack, largest tension ${fmt(largest)} N, net energy ${fmt(st.energy)} J, residual ${fmt(st.max_residual)} N (${view.info.renderer})`;
  };
  let timer = null;
  slider.addEventListener("input", () => {
    label.textContent = `${fmt(angles[Number(slider.value)])}°`;
    clearTimeout(timer);
    timer = setTimeout(() => show().catch((e) => report(e.message)), 120);
    state.timers.push(timer);
  });
  await show();
}

async function download(path, name) {
  const blob = await (await api(path)).blob();
  const a = el("a", { href: URL.createObjectURL(blob), download: name });
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

const COLORS = ["#1f5fbf", "#d1495b", "#2e933c", "#edae49", "#6a4c93", "#00798c"];

/** The plots of a result against time (`x` = "t") or the angle in degrees ("phi"). */
function drawPlots(container, series, summary, x) {
  const xs = x === "t" ? series.t : series.phi.map(deg);
  const xLabel = x === "t" ? "time [s]" : "angle φ [deg]";
  const intervals = (summary.feasibility?.infeasible_intervals || []).map((i) =>
    x === "t" ? [i.t_start, i.t_end] : [deg(i.phi_start), deg(i.phi_end)],
  );
  const make = (key, title, axes, curves, shade) => {
    const cols = curves.filter((c) => Array.isArray(c.values));
    if (cols.length === 0) return;
    const hooks = shade && intervals.length ? { drawClear: [(u) => shadeIntervals(u, intervals)] } : {};
    plot(container, key, title, [xs, ...cols.map((c) => c.values)], { x: xLabel, y: axes }, cols, { hooks });
  };
  const n = xs.length;
  const minTension = summary.feasibility?.min_tension;
  make(
    "force",
    "Driving force",
    [{ label: "force [N]" }],
    [
      { label: "driving force [N]", values: series.driving_force },
      { label: "actual driving force [N]", values: series.actual_driving_force, color: "#2e933c" },
      minTension === undefined ? {} : { label: "min tension [N]", values: new Array(n).fill(minTension), color: "#d1495b", dash: [6, 4] },
    ],
    true,
  );
  // With the actual motion, its kinetic energy: the scheduled one is not what happens.
  const kinetic = series.actual_kinetic_energy
    ? { label: "actual kinetic [J]", values: series.actual_kinetic_energy }
    : { label: "kinetic [J]", values: series.kinetic_energy };
  make("energy", "Energies", [{ label: "energy [J]" }], [
    kinetic,
    { label: "elastic [J]", values: series.elastic_energy },
    { label: "gravity [J]", values: series.gravity_energy },
    { label: "dissipated [J]", values: series.dissipated_energy },
    { label: "drive work [J]", values: series.drive_work },
  ]);
  make(
    "angle",
    "Angle and speed",
    [{ label: "angle [deg]" }, { label: "speed [deg/s]", scale: "speed" }],
    [
      { label: "planned φ [deg]", values: series.phi.map(deg) },
      { label: "actual φ [deg]", values: series.actual_phi?.map(deg) },
      { label: "planned φ̇ [deg/s]", values: series.phi_dot?.map(deg), scale: "speed", dash: [4, 3] },
      { label: "actual φ̇ [deg/s]", values: series.actual_phi_dot?.map(deg), scale: "speed", dash: [4, 3] },
    ],
  );
  groupTensionPlot(container, summary.cable_net?.group_tensions, x, xLabel);
  phasePlane(container, series, summary.plan);
}

/** `o` without its undefined fields: uPlot takes a field given as undefined for a value. */
const defined = (o) => Object.fromEntries(Object.entries(o).filter(([, v]) => v !== undefined));

/** A uPlot of `data` ([x, ...columns]) with `curves` ({label, scale, color, dash}). */
function plot(container, key, title, data, axes, curves, extra = {}) {
  const target = el("div", { class: "plot", id: `plot-${key}` });
  container.append(target);
  const opts = {
    title,
    width: Math.max(240, target.clientWidth || 600),
    height: 300,
    scales: { x: { time: false } },
    series: [{ label: axes.x, value: (u, v) => fmt(v) }].concat(
      curves.map((c, i) =>
        defined({
          label: c.label,
          scale: c.scale || "y",
          stroke: c.color || COLORS[i % COLORS.length],
          width: c.width ?? 1.5,
          dash: c.dash,
          spanGaps: c.spanGaps ?? true,
          points: c.points,
          paths: c.paths,
          value: (u, v) => fmt(v),
        }),
      ),
    ),
    axes: [{ label: axes.x }].concat(
      axes.y.map((a, i) => ({ label: a.label, scale: a.scale || "y", size: 70, side: i === 0 ? 3 : 1, grid: { show: i === 0 } })),
    ),
    ...extra,
  };
  // The plot follows its box's width (a window resized, a phone turned).
  let u = null;
  // (In the next frame: a size set in the observer's callback would be observed again in it.)
  const resize = new ResizeObserver(() =>
    requestAnimationFrame(() => {
      const width = Math.max(240, target.clientWidth);
      if (u && Math.abs(width - u.width) > 1) u.setSize({ width, height: u.height });
    }),
  );
  opts.hooks = { ...opts.hooks, destroy: [...(opts.hooks?.destroy || []), () => resize.disconnect()] };
  u = new uPlot(opts, data, target);
  resize.observe(target);
  state.plots[key] = u;
}

/** The net's tension history by element group: each group's largest tension, and the
 * fraction of its elements taut, over the solved angles (or the times they are reached). */
function groupTensionPlot(container, history, x, xLabel) {
  if (!history || history.groups.length === 0 || history.phi.length < 2) return;
  const rows = history.phi
    .map((phi, k) => ({ k, x: x === "t" ? history.t[k] : deg(phi) }))
    .filter((r) => r.x !== null && r.x !== undefined)
    .sort((a, b) => a.x - b.x);
  if (rows.length < 2) return;
  const curves = [];
  const data = [rows.map((r) => r.x)];
  history.groups.forEach((g, i) => {
    const color = COLORS[i % COLORS.length];
    curves.push({ label: `${g.group} largest [N]`, color });
    data.push(rows.map((r) => g.max_tension[r.k]));
    curves.push({ label: `${g.group} taut [%]`, color, dash: [4, 3], scale: "taut" });
    data.push(rows.map((r) => (100 * g.taut[r.k]) / Math.max(1, g.elements)));
  });
  plot(container, "net-tension", "Net tension by group", data, { x: xLabel, y: [{ label: "tension [N]" }, { label: "taut [%]", scale: "taut" }] }, curves, {
    scales: { x: { time: false }, taut: { range: [0, 100] } },
  });
}

/** Strictly increasing `xs` with their `ys`: uPlot's x values must increase. */
function increasing(xs, ys) {
  const ox = [];
  const oy = [];
  xs.forEach((v, i) => {
    if (Number.isFinite(v) && (ox.length === 0 || v > ox.at(-1))) {
      ox.push(v);
      oy.push(ys[i]);
    }
  });
  return [ox, oy];
}

/** A planned motion's phase plane: speed over angle, the corridor of speeds from which a
 * motion within every limit still reaches the latch shaded, the planned and the actual
 * motion drawn in it. */
function phasePlane(container, series, plan) {
  const c = plan?.corridor;
  if (!c || c.phi_deg.length < 2) return;
  const tables = [[c.phi_deg, c.speed_min_deg, c.speed_max_deg], increasing(series.phi.map(deg), series.phi_dot.map(deg))];
  const curves = [
    { label: "corridor least [deg/s]", color: "#7a9cc6", width: 1, spanGaps: false },
    { label: "corridor greatest [deg/s]", color: "#7a9cc6", width: 1, spanGaps: false },
    { label: "planned φ̇ [deg/s]", color: "#111111", width: 2 },
  ];
  if (series.actual_phi && series.actual_phi_dot) {
    tables.push(increasing(series.actual_phi.map(deg), series.actual_phi_dot.map(deg)));
    curves.push({ label: "actual φ̇ [deg/s]", color: "#2e933c", dash: [4, 3] });
  }
  const data = uPlot.join(tables);
  plot(container, "phase", "Phase plane and corridor", data, { x: "angle φ [deg]", y: [{ label: "speed [deg/s]" }] }, curves, {
    bands: [{ series: [2, 1], fill: "rgba(31, 95, 191, 0.12)" }],
  });
}

function shadeIntervals(u, intervals) {
  const ctx = u.ctx;
  ctx.save();
  ctx.fillStyle = "rgba(209, 73, 91, 0.15)";
  for (const [a, b] of intervals) {
    const x0 = u.valToPos(Math.min(a, b), "x", true);
    const x1 = u.valToPos(Math.max(a, b), "x", true);
    ctx.fillRect(x0, u.bbox.top, Math.max(1, x1 - x0), u.bbox.height);
  }
  ctx.restore();
}

// ---- studies --------------------------------------------------------------------------

async function studiesPage(main) {
  const shown = showing();
  const list = await getJson("/v1/studies?limit=100");
  if (!shown()) return;
  const body = el(
    "tbody",
    {},
    list.studies.map((st) =>
      el(
        "tr",
        { "data-id": st.id },
        el("td", {}, el("a", { href: `#/studies/${encodeURIComponent(st.id)}` }, st.name || st.id)),
        el("td", { class: `status-${st.state === "done" ? "succeeded" : st.state}` }, st.state),
        el("td", {}, el("progress", { max: String(Math.max(1, st.points)), value: String(st.done) }), ` ${st.done}/${st.points}`),
        el("td", {}, when(st.created_at_ms)),
      ),
    ),
  );
  main.replaceChildren(
    el("h1", {}, "Studies"),
    list.studies.length
      ? el("div", { class: "table-wrap" }, el("table", { id: "studies" }, el("thead", {}, el("tr", {}, ["Name", "State", "Points", "Created"].map((h) => el("th", {}, h)))), body))
      : el("p", {}, "No studies yet: submit one with POST /v1/studies or meshdeploy study STUDY.json --server URL."),
  );
}

/** A study's point is feasible when every `feasible_when` metric is `true`. */
const feasibleRow = (layout) => (row) => row.status === "succeeded" && layout.feasible_when.length > 0 && layout.feasible_when.every((m) => row[m] === true);

async function studyPage(main, id) {
  const shown = showing();
  const path = `/v1/studies/${encodeURIComponent(id)}`;
  const head = el("div");
  const mapBox = el("div", { class: "heatmap", id: "study-map" });
  const tableBox = el("div", { class: "table-wrap" });
  const rankBox = el("div");
  main.replaceChildren(head, rankBox, mapBox, tableBox);
  const sort = { key: "index", dir: 1 };
  let study = null;
  let rows = [];
  const open = (row) => {
    if (row.job_id) location.hash = `#/jobs/${encodeURIComponent(row.job_id)}`;
  };
  const render = () => {
    const layout = study.layout;
    const feasible = feasibleRow(layout);
    head.replaceChildren(
      el("h1", {}, study.name || study.id),
      el(
        "p",
        {},
        el("span", { id: "study-state", class: `status-${study.state === "done" ? "succeeded" : study.state}` }, study.state),
        " ",
        el("progress", { id: "study-progress", max: String(Math.max(1, study.points)), value: String(study.done) }),
        ` ${study.done}/${study.points} points`,
        study.cached ? `, ${study.cached} from the cache` : "",
        ". ",
        Object.entries(study.counts)
          .filter(([, n]) => n > 0)
          .map(([k, n]) => `${n} ${k}`)
          .join(", "),
        study.error ? el("span", { class: "status-failed" }, ` ${study.error}`) : "",
      ),
      study.state === "running"
        ? el("button", { type: "button", onclick: () => api(path, { method: "DELETE" }).catch((e) => report(e.message)) }, "Cancel study")
        : "",
    );
    const ranking = study.ranking;
    rankBox.replaceChildren(
      ranking && ranking.points.length
        ? el(
            "p",
            { id: "study-best" },
            `Best (${ranking.minimize ? "least" : "greatest"} ${ranking.minimize || ranking.maximize}): `,
            ranking.points.slice(0, 5).map((p, i) => [i ? ", " : "", el("a", { href: "#", onclick: (e) => (e.preventDefault(), open(rows.find((r) => r.index === p.index) || {})) }, `point ${p.index}`), ` ${fmt(p.value)}`]),
          )
        : "",
    );
    // The map: a heatmap of a two-axis grid, the metrics over the axis of a one-axis study.
    const metric = layout.columns.find((c) => rows.some((r) => typeof r[c] === "number"));
    mapBox.replaceChildren();
    for (const p of Object.values(state.plots)) p.destroy();
    state.plots = {};
    if (metric && layout.axes.length === 2) {
      import("/ui/study-view.js").then(({ heatmap }) => {
        if (!shown()) return;
        const drawn = heatmap(mapBox, { rows, layout, frontier: study.frontier, metric, feasible, onOpen: open, fmt });
        state.studyMap = drawn;
        if (drawn) mapBox.prepend(el("h2", {}, `${metric} (feasible region outlined${study.frontier ? ", frontier dashed" : ""})`));
      });
    } else if (layout.axes.length === 1) {
      studyLines(mapBox, rows, layout, feasible);
    }
    tableBox.replaceChildren(studyTable(rows, layout, sort, render, open));
  };
  let pending = null;
  // Refreshes may overlap (a row's, the end's): only the latest one asked is drawn.
  let asked = 0;
  const refresh = async () => {
    const ask = ++asked;
    const got = await Promise.all([getJson(path), getJson(`${path}/table?format=json`)]);
    if (ask !== asked || !shown()) return;
    [study, { rows }] = got;
    render();
  };
  // Rows arrive as events; the page reloads the study at most once a second while they do.
  const soon = () => {
    if (pending) return;
    pending = setTimeout(() => {
      pending = null;
      refresh().catch((e) => report(e.message));
    }, 1000);
    state.timers.push(pending);
  };
  await refresh();
  if (!shown()) return;
  if (study.state === "running") {
    await follow(`${path}/events`, (name) => {
      if (name === "row") soon();
      if (name === "done") refresh().catch((e) => report(e.message));
    });
    clearTimeout(pending);
    await refresh();
  }
}

/** The study's rows as a table sorted by a clicked column; a row opens its job. */
function studyTable(rows, layout, sort, render, open) {
  const keys = ["index", "kind", ...layout.axes.map((a) => a.path), ...layout.columns, "status", "error"];
  const value = (r, k) => r[k];
  const cmp = (a, b) => {
    const x = value(a, sort.key);
    const y = value(b, sort.key);
    if (x === y) return a.index - b.index;
    if (x === null || x === undefined) return 1;
    if (y === null || y === undefined) return -1;
    return (typeof x === "number" && typeof y === "number" ? x - y : String(x).localeCompare(String(y))) * sort.dir;
  };
  const sorted = [...rows].sort(cmp);
  const head = el(
    "tr",
    {},
    keys.map((k) =>
      el(
        "th",
        { "aria-sort": sort.key === k ? (sort.dir > 0 ? "ascending" : "descending") : "none" },
        el(
          "button",
          {
            type: "button",
            class: "sort",
            "data-key": k,
            onclick: () => {
              if (sort.key === k) sort.dir = -sort.dir;
              else Object.assign(sort, { key: k, dir: 1 });
              render();
            },
          },
          k,
          sort.key === k ? (sort.dir > 0 ? " ▲" : " ▼") : "",
        ),
      ),
    ),
  );
  const cell = (v) => (typeof v === "number" ? fmt(v) : v === null || v === undefined ? "" : String(v));
  const body = sorted.map((r) =>
    el(
      "tr",
      {
        class: "point",
        tabindex: "0",
        "data-index": r.index,
        "data-job": r.job_id || "",
        onclick: () => open(r),
        onkeydown: (e) => {
          if (e.key === "Enter") open(r);
        },
      },
      keys.map((k) => el("td", { class: typeof r[k] === "number" ? "num" : undefined }, cell(r[k]))),
    ),
  );
  return el("table", { id: "study-table" }, el("thead", {}, head), el("tbody", {}, body));
}

/** A one-axis study: each numeric metric over the axis, infeasible points marked. */
function studyLines(container, rows, layout, feasible) {
  const axis = layout.axes[0].path;
  const points = rows.filter((r) => typeof r[axis] === "number").sort((a, b) => a[axis] - b[axis]);
  const [xs, kept] = increasing(points.map((r) => r[axis]), points);
  for (const [i, metric] of layout.columns.entries()) {
    if (!kept.some((r) => typeof r[metric] === "number")) continue;
    const ys = kept.map((r) => (typeof r[metric] === "number" ? r[metric] : null));
    const bad = kept.map((r, k) => (layout.feasible_when.length && !feasible(r) ? ys[k] : null));
    plot(
      container,
      `study-${i}`,
      metric,
      [xs, ys, bad],
      { x: axis, y: [{ label: metric }] },
      [
        { label: metric, points: { show: true, size: 5 } },
        { label: "infeasible", color: "#d1495b", width: 0, points: { show: true, size: 9, fill: "#d1495b" }, paths: () => null },
      ],
      { scales: { x: { time: false, distr: layout.axes[0].scale === "log" ? 3 : 1 } } },
    );
  }
}

// ---- compare ------------------------------------------------------------------------

/** The quantities a comparison overlays: a series column, its label and its scale. */
const COMPARED = [
  ["driving_force", "driving force [N]", 1],
  ["actual_driving_force", "actual driving force [N]", 1],
  ["kinetic_energy", "kinetic energy [J]", 1],
  ["elastic_energy", "elastic energy [J]", 1],
  ["dissipated_energy", "dissipated energy [J]", 1],
  ["phi", "angle φ [deg]", 180 / Math.PI],
  ["phi_dot", "speed φ̇ [deg/s]", 180 / Math.PI],
];

async function comparePage(main) {
  const shown = showing();
  const params = new URLSearchParams(location.hash.split("?")[1] || "");
  const ids = (params.get("ids") || "").split(",").filter(Boolean);
  if (ids.length === 0) {
    main.replaceChildren(el("h1", {}, "Compare"), el("p", {}, "Tick succeeded jobs in the jobs list and press Compare selected."));
    return;
  }
  const jobs = await Promise.all(
    ids.map(async (id) => {
      const path = `/v1/jobs/${encodeURIComponent(id)}`;
      const [job, series] = await Promise.all([getJson(path), getJson(`${path}/series?format=json`)]);
      return { job, series };
    }),
  );
  if (!shown()) return;
  const what = el("select", { id: "compare-what", "aria-label": "Quantity" }, COMPARED.filter(([k]) => jobs.some((j) => j.series[k])).map(([k, label]) => el("option", { value: k }, label)));
  const xChoice = el("select", { id: "compare-x", "aria-label": "Plot against" }, el("option", { value: "t" }, "against time"), el("option", { value: "phi" }, "against angle"));
  const box = el("div", { class: "compare-plot" });
  const table = el(
    "table",
    { id: "compare-summary" },
    el("thead", {}, el("tr", {}, ["Job", "Peak driving force [N]", "Feasibility", "Final elastic energy [J]"].map((h) => el("th", {}, h)))),
    el(
      "tbody",
      {},
      jobs.map(({ job }) =>
        el(
          "tr",
          {},
          el("td", {}, el("a", { href: `#/jobs/${encodeURIComponent(job.id)}` }, job.name || job.id)),
          el("td", { class: "num" }, fmt(job.summary?.peak_driving_force?.value)),
          el("td", {}, job.summary?.feasibility?.verdict ?? "–"),
          el("td", { class: "num" }, fmt(job.summary?.final_energies?.elastic)),
        ),
      ),
    ),
  );
  main.replaceChildren(el("h1", {}, "Compare"), el("div", { class: "toolbar" }, what, xChoice), box, table);
  const draw = () => {
    for (const p of Object.values(state.plots)) p.destroy();
    state.plots = {};
    box.replaceChildren();
    const [key, label, factor] = COMPARED.find(([k]) => k === what.value);
    const shown = jobs.filter((j) => Array.isArray(j.series[key]));
    const tables = shown.map(({ series }) => increasing(xChoice.value === "t" ? series.t : series.phi.map(deg), series[key].map((v) => v * factor)));
    plot(
      box,
      "compare",
      label,
      uPlot.join(tables),
      { x: xChoice.value === "t" ? "time [s]" : "angle φ [deg]", y: [{ label }] },
      shown.map(({ job }) => ({ label: job.name || job.id })),
    );
  };
  what.addEventListener("change", draw);
  xChoice.addEventListener("change", draw);
  draw();
}

// ---- start --------------------------------------------------------------------------

const key = keyInput();
key.value = localStorage.getItem("meshdeploy.key") || "";
key.addEventListener("change", () => {
  if (key.value) localStorage.setItem("meshdeploy.key", key.value);
  else localStorage.removeItem("meshdeploy.key");
  route();
});
window.addEventListener("hashchange", route);
route();
