// The meshdeploy dashboard: plain modules on the REST API of the server that serves it.
// Pages by URL hash: `#/` the jobs, `#/jobs/{id}` one job. Live updates read the SSE
// streams with `fetch` (not EventSource), so they carry the API key when the server asks
// for one. Errors are shown in the banner and kept in `window.meshdeploy.errors`.

const state = {
  errors: [],
  plots: {},
  timers: [],
  aborts: [],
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
  for (const c of children.flat()) {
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
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      let name = "message";
      const data = [];
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) name = line.slice(6).trim();
        else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
      }
      if (data.length) onEvent(name, JSON.parse(data.join("\n")));
    }
  }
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
  state.timers = [];
  state.aborts = [];
  state.plots = {};
}

async function route() {
  leave();
  const main = $("#main");
  const m = location.hash.match(/^#\/jobs\/([^/?]+)/);
  try {
    if (m) await jobPage(main, decodeURIComponent(m[1]));
    else if (location.hash.startsWith("#/new")) await newJobPage(main);
    else await jobsPage(main);
  } catch (e) {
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
  main.replaceChildren(
    el("h1", {}, "Jobs"),
    el("div", { class: "toolbar" }, filter, more),
    el(
      "table",
      { id: "jobs" },
      el("thead", {}, el("tr", {}, ["Name", "Status", "Progress", "Created", ""].map((h) => el("th", {}, h)))),
      body,
    ),
  );
  let cursor = null;
  const query = (c) => {
    const q = new URLSearchParams({ limit: "50" });
    if (status) q.set("status", status);
    if (c) q.set("cursor", c);
    return `/v1/jobs?${q}`;
  };
  const row = (job) =>
    el(
      "tr",
      { "data-id": job.id },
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
    await refresh();
  };
  // The first page refreshes every 2 s; older pages are added below it on request.
  let older = [];
  const refresh = async () => {
    const page = await getJson(query(null));
    if (older.length === 0) cursor = page.next_cursor;
    body.replaceChildren(...page.jobs.map(row), ...older.map(row));
    more.hidden = !cursor;
  };
  more.addEventListener("click", async () => {
    const page = await getJson(query(cursor));
    older = older.concat(page.jobs);
    cursor = page.next_cursor;
    await refresh();
  });
  await refresh();
  state.timers.push(setInterval(() => refresh().catch((e) => report(e.message)), 2000));
}

async function jobPage(main, id) {
  const path = `/v1/jobs/${encodeURIComponent(id)}`;
  let job = await getJson(path);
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
  if (job.status === "queued" || job.status === "running") {
    await follow(`${path}/events?chunk_rows=100000`, (name, data) => {
      if (name === "progress" || name === "done" || name === "failed" || name === "cancelled") {
        job = data;
        showHead();
      }
    });
    job = await getJson(path);
    showHead();
  }
  if (job.status !== "succeeded") {
    content.replaceChildren(el("p", { class: "status-failed" }, job.error || job.status));
    return;
  }
  const series = await getJson(`${path}/series?format=json`);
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
  const examples = await getJson("/ui/examples.json");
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
  content.replaceChildren(cards, downloads, plots, warnings.length ? el("ul", { class: "warnings" }, warnings) : "");
  const draw = () => {
    for (const p of Object.values(state.plots)) p.destroy();
    state.plots = {};
    plots.replaceChildren();
    drawPlots(plots, series, s, xChoice.value);
  };
  xChoice.addEventListener("change", draw);
  draw();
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
    const target = el("div", { class: "plot", id: `plot-${key}` });
    container.append(target);
    const opts = {
      title,
      width: Math.max(300, target.clientWidth || 600),
      height: 300,
      scales: { x: { time: false } },
      series: [{ label: xLabel, value: (u, v) => fmt(v) }].concat(
        cols.map((c, i) => ({
          label: c.label,
          scale: c.scale || "y",
          stroke: c.color || COLORS[i % COLORS.length],
          width: 1.5,
          dash: c.dash,
          value: (u, v) => fmt(v),
        })),
      ),
      axes: [{ label: xLabel }].concat(
        axes.map((a, i) => ({ label: a.label, scale: a.scale || "y", size: 70, side: i === 0 ? 3 : 1, grid: { show: i === 0 } })),
      ),
      hooks: shade && intervals.length ? { drawClear: [(u) => shadeIntervals(u, intervals)] } : {},
    };
    state.plots[key] = new uPlot(opts, [xs, ...cols.map((c) => c.values)], target);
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
