// The experimenter's page: studies, participant links, the live monitor, exports, withdrawals.
// Everything goes through the admin API with the token from the link (#token=...) or the form.
// Every value from the server is escaped before it goes into markup, whoever typed it.

import { Api } from "./api.js";
import { escape } from "./pages.js";

const api = new Api();
const $ = (selector) => document.querySelector(selector);
const OPPONENT = { non_te: "Non-TE", pos_te: "Pos-TE", neg_te: "Neg-TE", random: "practice" };
let monitorTimer = null;

function token() {
  const fromHash = new URLSearchParams(window.location.hash.slice(1)).get("token");
  if (fromHash) {
    sessionStorage.setItem("corridor:admin", fromHash);
    history.replaceState(null, "", window.location.pathname + window.location.search);
  }
  return sessionStorage.getItem("corridor:admin");
}

function percent(value) {
  return value === null || value === undefined ? "–" : `${Math.round(100 * value)}%`;
}

async function showStudies() {
  const studies = await api.request("GET", "/api/admin/studies");
  $("#studies").hidden = false;
  $("[data-studies] tbody").innerHTML = studies.map((s) => `<tr>
      <td><code>${escape(s.code)}</code></td><td>${escape(s.name)}</td>
      <td><code title="${escape(s.protocol_sha256)}">${escape(s.protocol_sha256.slice(0, 12))}</code></td>
      <td>${escape(s.participants)}</td>
      <td><a href="${escape(s.participant_link)}" data-test="participant-link">${escape(s.participant_link)}</a></td>
      <td><button type="button" data-open="${escape(s.code)}">Monitor</button></td></tr>`).join("");
  const wanted = new URLSearchParams(window.location.search).get("study") ?? studies.at(-1)?.code;
  if (wanted) openMonitor(wanted);
}

async function download(code, kind) {
  const response = await fetch(`/api/admin/studies/${code}/export/${kind}.csv`, {
    headers: { Authorization: `Bearer ${api.token}` },
  });
  const url = URL.createObjectURL(await response.blob());
  const link = Object.assign(document.createElement("a"), { href: url, download: `${code}-${kind}.csv` });
  link.click();
  URL.revokeObjectURL(url);
}

function progress(p) {
  return `<div class="block-progress">${p.blocks.map((b) => `<span
    class="${b.position === p.current_block && p.stage !== "complete" ? "current" : ""}"
    title="artefact ${escape(b.artefact_sha256)}">${b.position === 0 ? "P" : escape(b.position)}
    ${escape(OPPONENT[b.opponent] ?? b.opponent)}: ${escape(b.rounds_played)}/${escape(b.rounds)},
    ${percent(b.success_rate)}, ${b.timed_out_turns} t/o${b.inactive_rounds ? `, ${b.inactive_rounds} idle` : ""}</span>`).join("")}</div>`;
}

async function refreshMonitor(code) {
  const [m, withdrawals] = await Promise.all([
    api.request("GET", `/api/admin/studies/${code}/monitor`),
    api.request("GET", `/api/admin/studies/${code}/withdrawals`),
  ]);
  $("[data-monitor-summary]").textContent = `${m.participants.length} participants. ` +
    "Success so far: " + Object.entries(m.success_by_opponent)
      .map(([k, v]) => `${OPPONENT[k] ?? k} ${percent(v)}`).join(", ");
  $("[data-monitor] tbody").innerHTML = m.participants.map((p) => `<tr>
      <td><code>${escape(p.participant_id)}</code></td><td>${escape(p.arrival_index)}</td>
      <td>${escape(p.stage)}${p.paused ? ' <span class="paused">paused</span>' : ""}</td>
      <td>${escape(p.block_order.map((o) => OPPONENT[o] ?? o).join(" → "))}</td>
      <td>${progress(p)}</td>
      <td>${new Date(p.last_activity).toLocaleTimeString()}</td>
      <td><button type="button" class="secondary" data-withdraw="${escape(p.participant_id)}">Withdraw</button></td>
    </tr>`).join("");
  $("[data-withdrawals]").innerHTML = withdrawals.map((w) =>
    `<li><code>${escape(w.participant_public_id)}</code> at ${new Date(w.withdrawn_at).toLocaleString()}:
      ${escape(w.reason)} (${escape(Object.entries(w.rows_deleted).map(([k, v]) => `${v} ${k}`).join(", "))})</li>`)
    .join("") || "<li>None.</li>";
}

function openMonitor(code) {
  $("#monitor").hidden = false;
  $("#monitor").dataset.code = code;
  $("[data-monitor-title]").textContent = code;
  $("[data-exports]").innerHTML = ["rounds", "turns", "surveys", "participants"]
    .map((k) => `<button type="button" data-export="${k}">Export ${k}.csv</button>`).join("");
  clearInterval(monitorTimer);
  refreshMonitor(code);
  monitorTimer = setInterval(() => refreshMonitor(code), 3000);
}

document.addEventListener("click", async (event) => {
  const t = event.target.closest("button");
  if (!t) return;
  const code = $("#monitor").dataset.code;
  if (t.dataset.open) openMonitor(t.dataset.open);
  if (t.dataset.export) download(code, t.dataset.export);
  if (t.dataset.withdraw) {
    const reason = prompt(`Withdraw ${t.dataset.withdraw}? All their data will be deleted. Reason:`,
      "participant asked");
    if (reason === null) return;
    await api.request("DELETE", `/api/admin/studies/${code}/participants/${t.dataset.withdraw}`,
      { reason: reason || "participant asked" });
    refreshMonitor(code);
  }
});

$("[data-create]").addEventListener("submit", async (event) => {
  event.preventDefault();
  const error = $("[data-create-error]");
  error.textContent = "";
  try {
    const protocol = JSON.parse(event.target.protocol.value);
    await api.request("POST", "/api/admin/studies", { protocol });
    showStudies();
  } catch (e) {
    error.textContent = e.message;
  }
});

$("[data-login]").addEventListener("submit", (event) => {
  event.preventDefault();
  sessionStorage.setItem("corridor:admin", event.target.token.value);
  start();
});

async function start() {
  api.token = token();
  if (!api.token) {
    $("#login").hidden = false;
    return;
  }
  try {
    $("#login").hidden = true;
    await showStudies();
  } catch (e) {
    sessionStorage.removeItem("corridor:admin");
    $("#login").hidden = false;
    $("#studies").hidden = true;
  }
}

start();
