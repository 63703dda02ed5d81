// The dashboard: jobs with live progress, the convergence plot (per swarm for COOP-PSO, as the paper's
// Fig. 11), the 3-D path of the best parameters against the reference, the leaderboard. Plain JS; plotly.js
// is served by the app itself.
"use strict";

const state = {
  token: localStorage.getItem("quadmpc-token") || "", selected: null, stream: null, jobs: {}, lastPath: null,
  lastRefresh: 0, refreshTimer: null,
};
const $ = (id) => document.getElementById(id);
const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);
// A followed job's detail view is refreshed at most once per PROGRESS_REFRESH_MS (then once more at the end of
// the interval): a job sends up to five progress events a second and a refresh is two or three requests, which
// would spend the owner's request budget (the server's rate limit: 600 a minute by default) within a minute
// and leave the page, and every other client of that token, with 429s.
const PROGRESS_REFRESH_MS = 1500;

function headers(json) {
  const h = {};
  if (state.token) h["Authorization"] = "Bearer " + state.token;
  if (json) h["Content-Type"] = "application/json";
  return h;
}

async function api(path, opts = {}) {
  const r = await fetch(path, { ...opts, headers: { ...headers(!!opts.body), ...(opts.headers || {}) } });
  let body = null;
  const text = await r.text();
  try { body = text ? JSON.parse(text) : null; } catch (e) { body = text; }
  if (!r.ok) {
    let msg = r.status + " " + r.statusText;
    if (body && body.detail) {
      msg += ": " + (Array.isArray(body.detail) ? body.detail.map((d) => d.loc.join(".") + " " + d.msg).join("; ") : body.detail);
    }
    const err = new Error(msg);
    err.status = r.status;
    throw err;
  }
  return body;
}

function fmt(x, digits = 4) {
  if (x === null || x === undefined) return "–";
  if (typeof x !== "number") return String(x);
  return Math.abs(x) >= 1e5 || (Math.abs(x) < 1e-3 && x !== 0) ? x.toExponential(3) : x.toPrecision(digits);
}

function eta(s) {
  if (s === null || s === undefined) return "–";
  if (s < 90) return Math.round(s) + " s";
  if (s < 5400) return Math.round(s / 60) + " min";
  return (s / 3600).toFixed(1) + " h";
}

// -- catalogue ----------------------------------------------------------------------------------------------
async function loadCatalogue() {
  const [tuners, trajs] = await Promise.all([api("/v1/tuners"), api("/v1/trajectories")]);
  $("tuner").innerHTML = tuners.map((t) => `<option value="${t.name}" title="${t.summary.replace(/"/g, "&quot;")}">${t.name}</option>`).join("");
  $("tuner").value = tuners.some((t) => t.name === "coop-pso") ? "coop-pso" : tuners[0].name;
  $("trajectory").innerHTML = trajs.map((t) => `<option value="${t.name}">${t.name} (${t.duration} s)</option>`).join("");
}

// -- jobs ---------------------------------------------------------------------------------------------------
async function refreshJobs() {
  if (!state.token) return;
  let data;
  try {
    data = await api("/v1/jobs?limit=50");
    $("token-state").textContent = "token accepted";
  } catch (e) {
    $("token-state").textContent = e.message;
    return;
  }
  const tbody = $("jobs").querySelector("tbody");
  $("jobs-empty").hidden = data.jobs.length > 0;
  tbody.innerHTML = "";
  for (const j of data.jobs) {
    state.jobs[j.id] = j;
    const tr = document.createElement("tr");
    tr.dataset.id = j.id;
    tr.dataset.status = j.status;
    if (j.id === state.selected) tr.classList.add("selected");
    const pct = Math.round(100 * j.progress);
    tr.innerHTML = `<td title="${j.id}">${j.name || j.id.slice(0, 8)}</td><td>${j.tuner}</td><td>${j.trajectory}</td>` +
      `<td class="status ${j.status}">${j.status}</td>` +
      `<td><span class="bar"><span style="width:${pct}%"></span></span> <span class="evals">${j.evaluations}/${j.budget}</span></td>` +
      `<td class="best">${fmt(j.best_fitness)}</td><td>${j.status === "running" ? eta(j.eta_seconds) : "–"}</td>` +
      `<td>${TERMINAL.has(j.status) ? "" : '<button class="cancel">Cancel</button>'}</td>`;
    tr.addEventListener("click", (ev) => {
      if (ev.target.classList.contains("cancel")) {
        ev.stopPropagation();
        api(`/v1/jobs/${j.id}/cancel`, { method: "POST" }).then(refreshJobs).catch((e) => alert(e.message));
        return;
      }
      select(j.id);
    });
    tbody.appendChild(tr);
  }
  if (state.selected && state.jobs[state.selected]) showSummary(state.jobs[state.selected]);
}

async function submitJob(ev) {
  ev.preventDefault();
  const body = {
    tuner: $("tuner").value,
    trajectory: $("trajectory").value,
    budget: parseInt($("budget").value, 10),
    seed: parseInt($("seed").value || "0", 10),
    idempotency_key: "dash-" + Date.now().toString(36) + "-" + Math.random().toString(36).slice(2, 10),
  };
  if ($("duration").value) body.duration = parseFloat($("duration").value);
  if ($("init").value) body.init = $("init").value;  // a warm start in the first generation
  if ($("options").value.trim()) {
    try { body.options = JSON.parse($("options").value); } catch (e) { $("submit-state").textContent = "options: not JSON"; return; }
  }
  $("submit-state").textContent = "submitting…";
  try {
    const job = await api("/v1/jobs", { method: "POST", body: JSON.stringify(body) });
    $("submit-state").textContent = "queued " + job.id.slice(0, 8);
    await refreshJobs();
    select(job.id);
  } catch (e) {
    $("submit-state").textContent = e.message;
  }
}

// -- one job: live stream, convergence, 3-D path ------------------------------------------------------------
function showSummary(j) {
  $("detail-status").textContent = j.status;
  $("detail-status").className = "status " + j.status;
  $("detail-summary").textContent = `${j.tuner} on ${j.trajectory}${j.duration ? " (" + j.duration + " s)" : ""}, seed ${j.seed}: ` +
    `${j.evaluations} of ${j.budget} flights, ${j.generations} generations, best fitness ${fmt(j.best_fitness, 6)}` +
    (j.rate ? `, ${j.rate.toFixed(1)} flights/s` : "") + (j.error ? ` — ${j.error}` : "") +
    (j.failure_count && j.status !== "failed" ? ` — ${j.failure_count} flight(s) raised an error; first: ${j.first_failure.error}` : "");
  const tb = $("params").querySelector("tbody");
  tb.innerHTML = j.best_params ? Object.entries(j.best_params).map(([k, v]) => `<tr><td>${k}</td><td>${fmt(v, 6)}</td></tr>`).join("") : "";
}

// Downloads go through fetch: a plain link cannot send the Authorization header. The file is saved from a blob.
async function download(path, filename) {
  $("download-state").textContent = "downloading…";
  try {
    const r = await fetch(path, { headers: headers(false) });
    if (!r.ok) throw new Error(r.status + " " + r.statusText);
    const url = URL.createObjectURL(await r.blob());
    const a = document.createElement("a");
    a.href = url;
    a.download = filename;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
    $("download-state").textContent = "";
  } catch (e) {
    $("download-state").textContent = "download failed: " + e.message;
  }
}

function downloadLink(id, path, filename) {
  const a = $(id);
  a.href = path;
  a.onclick = (ev) => { ev.preventDefault(); download(path, filename); };
}

async function select(id) {
  state.selected = id;
  state.lastPath = null;
  for (const tr of $("jobs").querySelectorAll("tbody tr")) tr.classList.toggle("selected", tr.dataset.id === id);
  $("detail").hidden = false;
  $("detail-id").textContent = id.slice(0, 8);
  downloadLink("flights-csv", `/v1/jobs/${id}/flights?format=csv`, `job-${id}.flights.csv`);
  downloadLink("flights-json", `/v1/jobs/${id}/flights?format=json`, `job-${id}.flights.json`);
  downloadLink("params-json", `/v1/jobs/${id}/params`, `job-${id}.params.json`);
  if (state.stream) state.stream.abort();
  $("convergence").innerHTML = "";
  $("path3d").innerHTML = "";
  const job = await api(`/v1/jobs/${id}`);
  showSummary(job);
  await drawConvergence(id);
  if (job.best_vector) drawPath(id, job.evaluations);
  if (!TERMINAL.has(job.status)) follow(id);
}

async function follow(id) {
  // EventSource cannot send the Authorization header, so read the SSE stream with fetch.
  const ctrl = new AbortController();
  state.stream = ctrl;
  let lastId = 0;
  while (state.selected === id && !ctrl.signal.aborted) {
    try {
      const r = await fetch(`/v1/jobs/${id}/events?after=${lastId}`, { headers: headers(false), signal: ctrl.signal });
      if (!r.ok) return;
      const reader = r.body.getReader();
      const dec = new TextDecoder();
      let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += dec.decode(value, { stream: true });
        let k;
        while ((k = buf.indexOf("\n\n")) >= 0) {
          const block = buf.slice(0, k);
          buf = buf.slice(k + 2);
          const ev = { event: "message", data: "" };
          for (const line of block.split("\n")) {
            if (line.startsWith("id: ")) lastId = parseInt(line.slice(4), 10);
            else if (line.startsWith("event: ")) ev.event = line.slice(7);
            else if (line.startsWith("data: ")) ev.data += line.slice(6);
          }
          if (ev.data) await onEvent(id, ev.event, JSON.parse(ev.data));
          if (TERMINAL.has(ev.event)) return;
        }
      }
    } catch (e) {
      if (ctrl.signal.aborted) return;
    }
    await new Promise((res) => setTimeout(res, 1000));
  }
}

async function onEvent(id, kind, data) {
  if (state.selected !== id) return;
  if (TERMINAL.has(kind)) {
    clearTimeout(state.refreshTimer);
    state.refreshTimer = null;
    await refreshDetail(id, true);
    refreshJobs();
    return;
  }
  if (kind !== "progress") return;
  const wait = state.lastRefresh + PROGRESS_REFRESH_MS - Date.now();
  if (wait > 0) {
    if (!state.refreshTimer) {
      state.refreshTimer = setTimeout(() => {
        state.refreshTimer = null;
        if (state.selected === id) refreshDetail(id, false).catch(() => {});
      }, wait);
    }
    return;
  }
  await refreshDetail(id, false);
}

async function refreshDetail(id, final) {
  state.lastRefresh = Date.now();
  const job = await api(`/v1/jobs/${id}`);
  if (state.selected !== id) return;
  showSummary(job);
  await drawConvergence(id);
  if (final || !state.lastPath || Date.now() - state.lastPath > 3000) {
    if (job.best_vector) drawPath(id, job.evaluations);
  }
}

async function drawConvergence(id) {
  const h = await api(`/v1/jobs/${id}/history`);
  const g = h.generations;
  const x = g.map((r) => r.evaluations);
  const traces = [{ x, y: g.map((r) => r.best_fitness), name: "best", mode: "lines+markers", line: { width: 3 } }];
  if (g.length && "best_fitness_mpc" in g[0]) {
    traces.push({ x, y: g.map((r) => r.best_fitness_mpc), name: "MPC swarm (P1)", mode: "lines", line: { dash: "dot" } });
    traces.push({ x, y: g.map((r) => r.best_fitness_pid), name: "PID swarm (P2)", mode: "lines", line: { dash: "dash" } });
  }
  Plotly.react("convergence", traces, {
    title: { text: "Convergence" + (g.length && "best_fitness_mpc" in g[0] ? " per swarm (cf. Fig. 11)" : "") },
    xaxis: { title: { text: "flights" } }, yaxis: { title: { text: "best fitness (eq. 35)" }, type: "log" },
    margin: { t: 40, r: 10, b: 90 }, legend: { orientation: "h", y: -0.28 },
  }, { responsive: true, displaylogo: false });
  $("convergence").dataset.points = String(g.length);
}

async function drawPath(id, evaluations) {
  state.lastPath = Date.now();
  let f;
  try { f = await api(`/v1/jobs/${id}/flight?points=600`); } catch (e) { return; }
  if (state.selected !== id) return;
  const col = (a, i) => a.map((p) => p[i]);
  Plotly.react("path3d", [
    { type: "scatter3d", mode: "lines", name: "reference", x: col(f.reference, 0), y: col(f.reference, 1), z: col(f.reference, 2), line: { dash: "dash", width: 5, color: "#d9822b" } },
    { type: "scatter3d", mode: "lines", name: "best parameters", x: col(f.position, 0), y: col(f.position, 1), z: col(f.position, 2), line: { width: 5, color: "#3b7ddd" } },
  ], {
    title: { text: `Best flight after ${evaluations} flights: fitness ${fmt(f.fitness, 5)}${f.crashed ? " (" + f.crash_reason + ")" : ""}` },
    scene: { xaxis: { title: { text: "x [m]" } }, yaxis: { title: { text: "y [m]" } }, zaxis: { title: { text: "z [m]" } } },
    margin: { t: 40, l: 0, r: 0, b: 0 }, legend: { orientation: "h" },
  }, { responsive: true, displaylogo: false });
  $("path3d").dataset.fitness = String(f.fitness);
}

// -- leaderboard --------------------------------------------------------------------------------------------
async function refreshLeaderboard() {
  const rows = await api("/v1/leaderboard?limit=20");
  $("leaderboard").querySelector("tbody").innerHTML = rows.map((r) =>
    `<tr><td>${r.rank}</td><td>${r.tuner}</td><td>${r.trajectory}${r.duration ? " (" + r.duration + " s)" : ""}</td>` +
    `<td>${r.budget}</td><td>${r.seed}</td><td>${fmt(r.best_fitness, 6)}</td><td>${r.owner}</td></tr>`).join("");
}

// -- start --------------------------------------------------------------------------------------------------
function useToken(t) {
  state.token = t.trim();
  localStorage.setItem("quadmpc-token", state.token);
  $("token").value = state.token;
  refreshJobs();
}

window.addEventListener("DOMContentLoaded", async () => {
  const m = location.hash.match(/token=([^&]+)/);
  if (m) { useToken(decodeURIComponent(m[1])); history.replaceState(null, "", location.pathname); }
  $("token").value = state.token;
  $("token-form").addEventListener("submit", (ev) => { ev.preventDefault(); useToken($("token").value); });
  $("job-form").addEventListener("submit", submitJob);
  await loadCatalogue();
  refreshJobs();
  refreshLeaderboard();
  setInterval(refreshJobs, 2000);
  setInterval(refreshLeaderboard, 10000);
});
