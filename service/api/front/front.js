// HBIM Symmetry's front page: a client of the public API only (no framework, no build step).
// The key (when the service has keys) lives in sessionStorage and goes in the Authorization
// header; links the browser opens carry a short-lived read token (POST /v1/access), never the key.
"use strict";

const KEY = "hbim-key";
const ACTIVE = new Set(["queued", "running"]);
const MAX_STREAMS = 4; // event streams at once (the service allows 8 per key)
const POLL_MS = 3000;
// the parameters a first analysis usually sets; the others wait under "More parameters"
const MAIN = new Set(["n_sides", "segment_bounds", "tower_id", "survey_date", "crs", "sensor"]);
const state = { open: false, token: null, tokenUntil: 0, params: [], jobs: [], comparisons: [], streams: new Map() };
const $ = (id) => document.getElementById(id);

function key() { return sessionStorage.getItem(KEY); }
function headers(extra = {}) { const k = key(); return k ? { ...extra, Authorization: `Bearer ${k}` } : extra; }

async function api(path, opts = {}) {
  const r = await fetch(path, { ...opts, headers: headers(opts.headers || {}) });
  if (r.status === 401 && !state.open) { askKey("The key was refused: enter a valid key."); throw new Error("unauthorized"); }
  return r;
}

async function problem(r) {
  try { const p = await r.json(); return p; } catch { return { detail: `${r.status} ${r.statusText}` }; }
}

function askKey(message) {
  $("key-error").textContent = message || "";
  if (!$("key-dialog").open) $("key-dialog").showModal();
  $("key-input").focus();
}

async function start() {
  const health = await (await fetch("/v1/health")).json();
  state.open = health.auth === "open";
  if (!state.open && !key()) { askKey(""); return; }
  if (!state.open && (await fetch("/v1/jobs?limit=1", { headers: headers() })).status === 401) {
    askKey("The key was refused: enter a valid key."); return;
  }
  $("who").textContent = state.open ? "Open mode: this service runs without keys (loopback only)." : "Signed in with a key for this tab.";
  if (!state.open) {
    const out = document.createElement("button");
    out.type = "button"; out.className = "secondary"; out.textContent = "Forget the key";
    out.addEventListener("click", () => { sessionStorage.removeItem(KEY); location.reload(); });
    $("who").append(" ", out);
  }
  await loadParameters();
  await refresh();
  setInterval(refresh, POLL_MS);
}

// --- links: a read token appended where a header cannot go ---------------------------------
async function token() {
  if (state.open) return null;
  if (state.token && Date.now() / 1000 < state.tokenUntil - 60) return state.token;
  const r = await api("/v1/access", { method: "POST" });
  const t = await r.json();
  state.token = t.token; state.tokenUntil = t.expires_at;
  return t.token;
}
function linked(url, t) { return t ? `${url}${url.includes("?") ? "&" : "?"}access=${encodeURIComponent(t)}` : url; }

// --- the parameter form, from GET /v1/parameters ------------------------------------------
async function loadParameters() {
  const r = await api("/v1/parameters");
  state.params = await r.json();
  const make = (p) => (p.kind === "object" ? objectField(p) : field(p));
  const more = el("details", { class: "more" }, el("summary", {}, "More parameters"));
  const inner = el("div", { class: "params" }, ...state.params.filter((p) => !MAIN.has(p.name)).map(make));
  more.append(inner);
  $("params").replaceChildren(...state.params.filter((p) => MAIN.has(p.name)).map(make), more);
}

function field(p) {
  const wrap = document.createElement("div");
  wrap.className = "param"; wrap.dataset.name = p.name;
  const id = `p-${p.name.replace(/\W/g, "-")}`;
  const label = document.createElement("label");
  label.htmlFor = id; label.textContent = p.name.split(".").pop() + (p.unit ? ` (${p.unit})` : "");
  let input;
  if (p.kind === "choice") {
    input = document.createElement("select");
    for (const c of p.choices) { const o = document.createElement("option"); o.value = c; o.textContent = c; input.append(o); }
    input.value = p.default ?? p.choices[0];
  } else {
    input = document.createElement("input");
    input.type = p.kind === "int" || p.kind === "number" ? "number" : "text";
    if (input.type === "number") { input.step = p.kind === "int" ? "1" : "any"; }
    const auto = p.kind === "heights" ? "auto" : p.none_means ? `auto: ${p.none_means}` : "";
    if (p.default !== null && p.default !== undefined && p.kind !== "heights") input.value = String(p.default);
    input.placeholder = p.default === null || p.kind === "heights" ? auto : "";
  }
  input.id = id; input.name = p.name; input.dataset.kind = p.kind;
  input.dataset.default = JSON.stringify(p.default);
  input.setAttribute("aria-describedby", `${id}-help ${id}-err`);
  const help = document.createElement("p");
  help.id = `${id}-help`; help.className = "help"; help.textContent = `${p.help}. ${cap(p.accepts)}.`;
  const err = document.createElement("p");
  err.id = `${id}-err`; err.className = "error"; err.setAttribute("role", "alert");
  wrap.append(label, input, help, err);
  return wrap;
}

function objectField(p) {
  const set = document.createElement("fieldset");
  set.dataset.name = p.name;
  const legend = document.createElement("legend");
  legend.textContent = `${p.name}: ${p.help}`;
  const inner = document.createElement("div");
  inner.className = "params";
  inner.append(...p.members.map(field));
  const err = document.createElement("p");
  err.id = `p-${p.name}-err`; err.className = "error"; err.setAttribute("role", "alert");
  set.append(legend, inner, err);
  return set;
}

function cap(s) { return s ? s[0].toUpperCase() + s.slice(1) : s; }

function value(input) {
  const raw = input.value.trim();
  if (raw === "") return undefined;
  const kind = input.dataset.kind;
  if (kind === "int" || kind === "number") return Number(raw);
  if (kind === "heights") return raw.toLowerCase() === "auto" ? "auto" : raw.split(/[,\s]+/).filter(Boolean).map(Number);
  if (kind === "xy") return raw.split(/[,\s]+/).filter(Boolean).map(Number);
  return raw;
}

function formParams() {
  const out = {};
  for (const input of $("params").querySelectorAll("input, select")) {
    const v = value(input);
    if (v === undefined || JSON.stringify(v) === input.dataset.default) continue; // the default: not sent
    const path = input.name.split(".");
    if (path.length === 2) { out[path[0]] = out[path[0]] || {}; out[path[0]][path[1]] = v; } else out[input.name] = v;
  }
  return out;
}

function clearErrors() {
  for (const e of document.querySelectorAll("#upload-form .error")) e.textContent = "";
  for (const w of document.querySelectorAll(".param.invalid")) w.classList.remove("invalid");
}

function showFieldError(name, message) {
  const wrap = document.querySelector(`#params [data-name="${CSS.escape(name)}"]`)
    || document.querySelector(`#params [data-name="${CSS.escape(name.split(".")[0])}"]`);
  if (!wrap) { $("upload-message").textContent = message; return; }
  const closed = wrap.closest("details");
  if (closed) closed.open = true;
  wrap.classList.add("invalid");
  const err = wrap.querySelector(".error");
  err.textContent = message;
  const input = wrap.querySelector("input, select");
  if (input) input.focus();
}

// --- upload: streamed from the file by the browser, with progress and cancel --------------
let xhr = null;
function upload(ev) {
  ev.preventDefault();
  clearErrors();
  const file = $("file").files[0];
  if (!file) { $("err-file").textContent = "Choose a point cloud file first."; $("file").focus(); return; }
  const form = new FormData();
  form.append("params", JSON.stringify(formParams()));
  form.append("file", file, file.name);
  xhr = new XMLHttpRequest();
  xhr.open("POST", "/v1/jobs");
  if (key()) xhr.setRequestHeader("Authorization", `Bearer ${key()}`);
  xhr.upload.onprogress = (e) => {
    if (!e.lengthComputable) return;
    const pct = (100 * e.loaded) / e.total;
    $("upload-bar").value = pct;
    $("upload-text").textContent = `${mb(e.loaded)} of ${mb(e.total)} MB (${pct.toFixed(0)} %)`;
  };
  xhr.onload = async () => {
    busy(false);
    let body = {};
    try { body = JSON.parse(xhr.responseText); } catch { /* not JSON */ }
    if (xhr.status === 202) {
      $("upload-message").textContent = `Uploaded: job ${body.id} is ${body.status}.`;
      $("upload-form").reset(); await loadParameters(); await refresh();
    } else if (xhr.status === 401) {
      askKey("The key was refused: enter a valid key.");
    } else if (body.field) {
      showFieldError(body.field, body.detail);
    } else {
      $("upload-message").textContent = `Refused (${xhr.status} ${body.code || ""}): ${body.detail || xhr.statusText}`;
    }
  };
  xhr.onerror = () => { busy(false); $("upload-message").textContent = "The upload failed: the connection was lost."; };
  xhr.onabort = () => { busy(false); $("upload-message").textContent = "Upload cancelled."; };
  busy(true);
  xhr.send(form);
}
function busy(on) {
  // the bar stays after the upload with what it reached (100 %, or where it was cancelled or refused)
  $("submit").disabled = on; $("cancel-upload").hidden = !on; if (on) $("upload-progress").hidden = false;
  if (on) { $("upload-bar").value = 0; $("upload-text").textContent = "starting"; $("upload-message").textContent = ""; }
}
function mb(n) { return (n / 1048576).toFixed(1); }

// --- jobs, comparisons, towers --------------------------------------------------------------
async function refresh() {
  try {
    const [jobs, cmps] = await Promise.all([api("/v1/jobs?limit=100"), api("/v1/comparisons?limit=100")]);
    state.jobs = (await jobs.json()).items;
    state.comparisons = (await cmps.json()).items;
  } catch (e) { return; }
  const t = await token();
  const seen = JSON.stringify([state.jobs, state.comparisons, t]);
  if (seen !== state.seen) { // only what changed is drawn again (a select being used keeps its focus)
    state.seen = seen;
    renderJobs(t); renderCompare(); renderComparisons(t); renderTowers(t);
  }
  follow();
}

function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null) e.setAttribute(k, v);
  e.append(...kids.filter((k) => k !== null && k !== undefined));
  return e;
}

function when(ts) { return ts ? new Date(ts).toLocaleString() : ""; }

function jobCard(j, t) {
  const p = j.params || {};
  const status = el("span", { class: `status ${j.status}`, "data-status": j.status }, j.status);
  const live = ACTIVE.has(j.status)
    ? el("span", { class: "live" }, ` ${j.stage || ""} ${(100 * (j.progress || 0)).toFixed(0)} %`) : null;
  const meta = el("p", { class: "meta" },
    `N = ${p.n_sides}, tower ${p.tower_id || "(from its position)"}${p.survey_date ? `, surveyed ${p.survey_date}` : ""}, submitted ${when(j.created_at)}`);
  const links = el("p", { class: "links" });
  if (j.status === "succeeded") {
    if (j.artifacts.includes("viewer.html")) links.append(el("a", { href: linked(`/v1/jobs/${j.id}/viewer`, t), target: "_blank", rel: "noopener", "data-link": "viewer" }, "3D viewer"));
    for (const name of j.artifacts) {
      links.append(el("a", { href: linked(`/v1/jobs/${j.id}/artifacts/${encodeURIComponent(name)}`, t), target: "_blank", rel: "noopener", "data-link": name }, name));
    }
  }
  const err = j.error ? el("p", { class: "error", role: "alert" }, `${j.error.code}: ${j.error.message}`) : null;
  const warns = j.warnings && j.warnings.length
    ? el("ul", { class: "warnings" }, ...j.warnings.map((w) => el("li", {}, `${w.code}: ${w.message}`))) : null;
  const del = el("button", { type: "button", class: "danger" }, ACTIVE.has(j.status) ? "Cancel and delete" : "Delete");
  del.addEventListener("click", () => remove(`/v1/jobs/${j.id}`, j.filename));
  return el("li", { class: "card", "data-job": j.id },
    el("div", { class: "head" }, el("span", { class: "name" }, j.filename), el("span", {}, status, live)),
    meta, err, warns, links, el("div", { class: "actions" }, del));
}

function renderJobs(t) {
  $("jobs-empty").hidden = state.jobs.length > 0;
  $("job-list").replaceChildren(...state.jobs.map((j) => jobCard(j, t)));
}

function renderCompare() {
  const done = state.jobs.filter((j) => j.status === "succeeded");
  // a choice the user made is kept; one left from when fewer analyses were done (A = B) is not
  const chosen = $("compare-a").value !== $("compare-b").value;
  for (const [id, pick] of [["compare-a", 1], ["compare-b", 0]]) {
    const sel = $(id), keep = sel.value;
    sel.replaceChildren(...done.map((j) => el("option", { value: j.id }, `${j.filename} (${when(j.created_at)})`)));
    sel.value = chosen && done.some((j) => j.id === keep) ? keep : done[Math.min(pick, done.length - 1)]?.id || "";
  }
  $("compare-submit").disabled = done.length < 2;
}

function renderComparisons(t) {
  $("comparison-list").replaceChildren(...state.comparisons.map((c) => {
    const links = el("p", { class: "links" });
    if (c.status === "succeeded") {
      for (const name of c.artifacts) {
        links.append(el("a", { href: linked(`/v1/comparisons/${c.id}/artifacts/${encodeURIComponent(name)}`, t), target: "_blank", rel: "noopener", "data-link": name }, name));
      }
    }
    const err = c.error ? el("p", { class: "error", role: "alert" }, `${c.error.code}: ${c.error.message}`) : null;
    const del = el("button", { type: "button", class: "danger" }, "Delete");
    del.addEventListener("click", () => remove(`/v1/comparisons/${c.id}`, "this comparison"));
    return el("li", { class: "card", "data-comparison": c.id },
      el("div", { class: "head" }, el("span", { class: "name" }, `${name(c.b)} - ${name(c.a)}`),
        el("span", { class: `status ${c.status}`, "data-status": c.status }, c.status)),
      err, links, el("div", { class: "actions" }, del));
  }));
}
function name(id) { return (state.jobs.find((j) => j.id === id) || { filename: id }).filename; }

function renderTowers(t) {
  const ids = [...new Set(state.jobs.filter((j) => j.status === "succeeded").map((j) => j.params.tower_id).filter(Boolean))];
  $("tower-list").replaceChildren(...ids.map((id) => el("li", {},
    el("a", { href: linked(`/v1/towers/${encodeURIComponent(id)}/history.html`, t), target: "_blank", rel: "noopener" }, id))));
}

async function remove(path, what) {
  if (!confirm(`Delete ${what} and its files?`)) return;
  const r = await api(path, { method: "DELETE" });
  if (r.status !== 204) { const p = await problem(r); alert(`Not deleted: ${p.detail}`); }
  await refresh();
}

async function compare(ev) {
  ev.preventDefault();
  const a = $("compare-a").value, b = $("compare-b").value;
  if (!a || !b || a === b) { $("compare-message").textContent = "Pick two different analyses."; return; }
  const r = await api("/v1/comparisons", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ a, b }) });
  const body = await problem(r);
  $("compare-message").textContent = r.ok ? `Comparison ${body.id} is ${body.status}.` : `Refused (${r.status}): ${body.detail}`;
  await refresh();
}

// --- live progress: the event stream of each active job (fetch, so the key goes in a header) --
function follow() {
  for (const j of state.jobs) {
    if (!ACTIVE.has(j.status) || state.streams.has(j.id) || state.streams.size >= MAX_STREAMS) continue;
    const ctl = new AbortController();
    state.streams.set(j.id, ctl);
    stream(j.id, ctl).finally(() => { state.streams.delete(j.id); });
  }
}

async function stream(id, ctl) {
  const r = await fetch(`/v1/jobs/${id}/events`, { headers: headers(), signal: ctl.signal }).catch(() => null);
  if (!r || !r.ok || !r.body) return;
  const reader = r.body.getReader(), dec = new TextDecoder();
  let buf = "";
  for (;;) {
    const { value: chunk, done } = await reader.read().catch(() => ({ done: true }));
    if (done) break;
    buf += dec.decode(chunk, { stream: true });
    let cut;
    while ((cut = buf.indexOf("\n\n")) >= 0) {
      const event = buf.slice(0, cut); buf = buf.slice(cut + 2);
      const data = event.split("\n").filter((l) => l.startsWith("data:")).map((l) => l.slice(5)).join("");
      if (data) update(id, JSON.parse(data));
    }
  }
  await refresh();
}

function update(id, msg) {
  const card = document.querySelector(`[data-job="${id}"]`);
  if (!card) return;
  const status = card.querySelector(".status"), live = card.querySelector(".live");
  if (msg.status) { status.textContent = msg.status; status.className = `status ${msg.status}`; status.dataset.status = msg.status; }
  if (live) live.textContent = ` ${msg.stage || ""} ${(100 * (msg.progress || 0)).toFixed(0)} %`;
}

// --- wiring --------------------------------------------------------------------------------
document.addEventListener("DOMContentLoaded", () => {
  $("key-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    sessionStorage.setItem(KEY, $("key-input").value.trim());
    $("key-dialog").close();
    start();
  });
  $("upload-form").addEventListener("submit", upload);
  $("cancel-upload").addEventListener("click", () => xhr && xhr.abort());
  $("compare-form").addEventListener("submit", compare);
  const drop = $("drop");
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => {
    e.preventDefault(); drop.classList.remove("over");
    if (e.dataTransfer.files.length) $("file").files = e.dataTransfer.files;
  });
  start();
});
