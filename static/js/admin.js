// The experimenter's page, its one wiring point: studies and their links; the study form (with
// its JSON twin, file upload and download, preview); the live monitor (status, funnel, balance,
// success over rounds, participants, withdrawals); the report, the archive and the exports.
// Everything goes through the admin API with the token from the link (#token=...) or the form.
// Every value from the server is escaped before it goes into markup, whoever typed it.

import { Api } from "./api.js";
import { funnelChart, successChart } from "./charts.js";
import { balanceRows, funnelRows, lobbyView, successSeries, typeSummary } from "./monitor.js";
import { escape } from "./pages.js";
import { OPPONENT_LABELS } from "./protocol.js";
import { ProtocolForm } from "./protocol-form.js";
import { robotSessionRows, robotSummary } from "./robot-monitor.js";

const api = new Api();
const $ = (selector) => document.querySelector(selector);
const label = (opponent) => OPPONENT_LABELS[opponent] ?? opponent;
const percent = (value) => (value === null || value === undefined ? "–" : `${Math.round(100 * value)}%`);
const STATUS_TEXT = {
  open: ["Open", "new participants are enrolled"],
  paused: ["Paused", "no new enrolments for now; those already in play on"],
  closed: ["Closed", "no new enrolments any more; those already in may finish"],
};
let monitorTimer = null;
let shipped = [];

function token() {
  const fromHash = new URLSearchParams(window.location.hash.slice(1)).get("token");
  if (fromHash) {
    sessionStorage.setItem("corridor:admin", fromHash);
    history.replaceState(null, "", window.location.pathname + window.location.search);
  }
  return sessionStorage.getItem("corridor:admin");
}

// --- Files: the browser cannot send the token with a plain link, so fetch, then hand over. ---

async function fetchBlob(path) {
  const response = await fetch(path, { headers: { Authorization: `Bearer ${api.token}` } });
  if (!response.ok) {
    const text = await response.text();
    let detail = response.statusText;
    try {
      detail = JSON.parse(text).detail ?? detail;
    } catch {
      // not JSON: the status text says enough
    }
    throw new Error(detail);
  }
  return response.blob();
}

function saveBlob(blob, filename) {
  const url = URL.createObjectURL(blob);
  const link = Object.assign(document.createElement("a"), { href: url, download: filename });
  link.click();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

// --- Studies -----------------------------------------------------------------------------------

async function showStudies(wanted = null) {
  const studies = await api.request("GET", "/api/admin/studies");
  $("#studies").hidden = false;
  $("[data-studies] tbody").innerHTML = studies.map((s) => `<tr>
      <td><code>${escape(s.code)}</code></td><td>${escape(s.name)}</td>
      <td><span class="status ${escape(s.status)}">${escape(STATUS_TEXT[s.status][0])}</span></td>
      <td>${escape(s.participants)}${s.target_finished ? ` <span class="muted">(target ${escape(s.target_finished)} finished)</span>` : ""}</td>
      <td><code class="link" data-test="participant-link" title="the study URL for the recruitment platform, which fills in the ids">${escape(s.participant_link)}</code></td>
      <td class="buttons"><button type="button" data-open="${escape(s.code)}">Monitor</button>
        <button type="button" class="secondary" data-copy="${escape(s.code)}">New study from this one</button></td></tr>`).join("");
  const code = wanted ?? new URLSearchParams(window.location.search).get("study") ?? studies.at(-1)?.code;
  if (code) openMonitor(code);
}

// --- The study form ---------------------------------------------------------------------------

const form = new ProtocolForm($("[data-protocol-form]"), { onChange: (draft) => edited(draft, "form") });
let draft = null;
let checkTimer = null;
let checked = null; // the last answer of the schema, for the current draft
const FIX_FIRST = "Fix the problems shown beside the fields first.";

function edited(next, from) {
  draft = next;
  checked = null;
  if (from !== "json") {
    $("[data-json]").value = JSON.stringify(draft, null, 2);
    $("[data-json-error]").textContent = "";
  }
  if (from !== "form") form.show(draft, shipped);
  clearTimeout(checkTimer);
  checkTimer = setTimeout(check, 250);
}

async function check() {
  const sent = draft;
  const answer = await api.request("POST", "/api/admin/protocols/check", { protocol: sent });
  if (sent !== draft) return null; // edited meanwhile: that edit's check follows
  checked = answer;
  form.showProblems(answer.problems, answer.warnings ?? []);
  const n = answer.problems.length;
  const w = answer.warnings?.length ?? 0;
  $("[data-check]").textContent = n ? `${n} problem${n > 1 ? "s" : ""} to fix (shown beside the fields).`
    : [`Ready: a valid protocol (sha256 ${answer.sha256.slice(0, 12)}…).`,
      `A participant needs about ${Math.round(answer.minutes)} minutes`,
      `(at most ${Math.round(answer.at_most_minutes)} if every step runs to its timer).`,
      w ? `${w} number${w > 1 ? "s" : ""} in the texts the settings contradict (shown beside them).` : "",
    ].join(" ").trim();
  $("[data-check]").classList.toggle("bad", n > 0);
  if (!n && $("[data-builder-error]").textContent === FIX_FIRST) $("[data-builder-error]").textContent = "";
  return answer;
}

async function openBuilder(protocol) {
  if (!shipped.length) shipped = await api.request("GET", "/api/admin/opponents");
  $("#builder").hidden = false;
  $("[data-builder-error]").textContent = "";
  $("[data-preview-link]").hidden = true;
  const start = protocol ?? (await api.request("POST", "/api/admin/protocols/check",
    { protocol: { name: "my-study" } })).protocol;
  edited(start, "file");
  $("#builder").scrollIntoView({ behavior: "smooth", block: "start" });
}

// The draft as the schema accepts it (defaults filled in), or null with the problems shown.
async function validDraft() {
  clearTimeout(checkTimer);
  const answer = checked ?? (await check());
  if (!answer || answer.problems.length) {
    $("[data-builder-error]").textContent = FIX_FIRST;
    return null;
  }
  $("[data-builder-error]").textContent = "";
  return answer.protocol;
}

async function preview() {
  const protocol = await validDraft();
  if (!protocol) return;
  const tab = window.open("", "_blank"); // now, while the click still counts (popup blockers)
  try {
    const study = await api.request("POST", "/api/admin/previews", { protocol });
    const link = `${study.participant_link}`;
    $("[data-preview-link]").hidden = false;
    $("[data-preview-link]").innerHTML = `Preview: <a href="${escape(link)}" target="_blank"
      data-test="preview-link">${escape(link)}</a> (a throwaway study; nothing you do there is
      recorded in any study, and it is deleted after a day). Each tab opened on the link is a
      participant of its own: with a human block, open it in a second tab to play the other side.`;
    if (tab) tab.location.href = link;
  } catch (error) {
    tab?.close();
    $("[data-builder-error]").textContent = error.message;
  }
}

async function create() {
  const protocol = await validDraft();
  if (!protocol) return;
  try {
    const study = await api.request("POST", "/api/admin/studies", { protocol });
    $("#builder").hidden = true;
    await showStudies(study.code);
  } catch (error) {
    $("[data-builder-error]").textContent = error.message;
  }
}

$("[data-json]").addEventListener("input", (event) => {
  let parsed;
  try {
    parsed = JSON.parse(event.target.value);
  } catch (error) {
    $("[data-json-error]").textContent = `Not JSON yet: ${error.message}`;
    return;
  }
  if (parsed === null || typeof parsed !== "object" || Array.isArray(parsed)) {
    $("[data-json-error]").textContent = "A protocol is a JSON object: { … }.";
    return;
  }
  $("[data-json-error]").textContent = "";
  edited(parsed, "json");
});

$("[data-upload]").addEventListener("change", async (event) => {
  const [file] = event.target.files;
  event.target.value = "";
  if (!file) return;
  try {
    const parsed = JSON.parse(await file.text());
    if (parsed === null || typeof parsed !== "object" || Array.isArray(parsed)) throw new Error("not a JSON object");
    edited(parsed, "file");
    $("[data-builder-error]").textContent = "";
  } catch (error) {
    $("[data-builder-error]").textContent = `${file.name} is not a protocol file: ${error.message}`;
  }
});

// --- The monitor --------------------------------------------------------------------------------

function progress(p) {
  return `<div class="block-progress">${p.blocks.map((b) => `<span
    class="${b.position === p.current_block && p.stage !== "complete" ? "current" : ""}"
    title="artefact ${escape(b.artefact_sha256)}">${b.position === 0 ? "P" : escape(b.position)}
    ${escape(label(b.opponent))}: ${escape(b.rounds_played)}/${escape(b.rounds)},
    ${percent(b.success_rate)}, ${escape(b.timed_out_turns)} t/o${b.inactive_rounds ? `, ${escape(b.inactive_rounds)} idle` : ""}</span>`).join("")}</div>`;
}

function showStatus(m) {
  const [name, note] = STATUS_TEXT[m.status];
  const status = $("[data-status]");
  status.textContent = name;
  status.className = `status ${m.status}`;
  const target = m.target_finished ? ` Target: ${m.target_finished} finished (closes itself then).` : "";
  $("[data-status-note]").textContent = `${note}.${target}`;
  const buttons = { open: [["paused", "Pause enrolment"], ["closed", "Close the study"]],
    paused: [["open", "Open again"], ["closed", "Close the study"]], closed: [] }[m.status];
  const actions = $("[data-status-actions]");
  const wanted = buttons.map(([s]) => s).join();
  if (actions.dataset.shown !== wanted) {
    actions.dataset.shown = wanted;
    actions.innerHTML = buttons.map(([s, text]) => `<button type="button"
      class="${s === "closed" ? "danger" : "secondary"}" data-set-status="${s}">${text}</button>`).join(" ");
  }
}

function showBalance(m) {
  const { rows, spread } = balanceRows(m.opponents, m.balance.block_orders);
  const orders = rows.map((r) => `<tr><td>${escape(r.label)}</td>
    <td class="count">${escape(r.finished)}</td></tr>`).join("");
  const artefacts = m.opponents.filter((o) => m.balance.artefacts[o]).map((opponent) =>
    `<tr><td>${escape(label(opponent))}</td><td>${Object.entries(m.balance.artefacts[opponent]).map(([sha, n]) =>
      `<code title="${escape(sha)}">${escape(sha.slice(0, 8))}</code> ${escape(n)}`).join(", ")}</td></tr>`).join("");
  $("[data-balance]").innerHTML = `<table class="table compact"><thead><tr><th>Block order</th>
      <th>Finished</th></tr></thead><tbody>${orders}</tbody></table>
    <p class="muted">Most and least used order differ by ${escape(spread)}.</p>
    ${artefacts ? `<table class="table compact"><thead><tr><th>Opponent</th><th>Finished per artefact</th></tr></thead>
      <tbody>${artefacts}</tbody></table>` : ""}
    ${partnerLine(m.balance.partners)}`;
}

// The finishers' human blocks by who sat across at their end (SPEC §7).
const PARTNER_TEXT = { human: "another participant", agent_fallback: "the fallback agent",
  ended_early: "nobody (the pair ended early)", skipped: "nobody (skipped)" };

function partnerLine(partners) {
  const parts = Object.entries(partners ?? {});
  if (!parts.length) return "";
  return `<p data-test="partners">Human blocks of the finishers, across at the end: ${parts.map(([k, n]) =>
    `${escape(PARTNER_TEXT[k] ?? k)} ${escape(n)}`).join(", ")}.</p>`;
}

// The participants' rows the search box leaves: its text in their code or recruitment id.
function matching(participants) {
  const wanted = $("[data-participant-search]").value.trim().toLowerCase();
  if (!wanted) return participants;
  return participants.filter((p) => p.participant_id.toLowerCase().includes(wanted)
    || (p.recruitment_id ?? "").toLowerCase().includes(wanted));
}

let shownMonitor = null;
let shownTypes = {};

// Which agent type the participant plays like (the monitor's live types): the closest type and
// its posterior over all blocks, a bar of the whole posterior, and each block's closest.
function typesCell(t) {
  if (!t) return '<span class="muted">no round yet</span>';
  if (!t.parts) return `<span class="muted">scoring… (${escape(t.pending)} rounds to go)</span>`;
  let x = 0; // the posterior as a stacked bar (SVG: the page's policy allows no inline style)
  const bar = t.parts.map((part) => {
    const rect = `<rect class="type-${escape(part.type)}" x="${x.toFixed(2)}" y="0"
      width="${(100 * part.p).toFixed(2)}" height="8"></rect>`;
    x += 100 * part.p;
    return rect;
  }).join("");
  const blocks = t.blocks.map((b) => `<span title="${escape(b.missing ?? `${b.rounds} rounds`)}">B${escape(b.position)}
    ${escape(label(b.opponent))}: ${b.label ? `${escape(b.label)} ${escape(b.percent)} %` : "–"}</span>`).join("");
  return `<div class="types"><strong data-test="closest">${escape(t.label)}</strong> ${escape(t.percent)} %
    <span class="muted">(${escape(t.rounds)} rounds${t.gain !== null ? `, ${t.gain >= 0 ? "+" : ""}${escape(t.gain.toFixed(2))}
      nats/move vs random` : ""}${t.pending ? `; ${escape(t.pending)} more to score` : ""})</span>
    <svg class="type-bar" viewBox="0 0 100 8" preserveAspectRatio="none" role="img"
      aria-label="posterior: ${escape(t.parts.map((part) =>
        `${part.type} ${Math.round(100 * part.p)} %`).join(", "))}">${bar}</svg>
    <div class="block-progress">${blocks}</div></div>`;
}

function participantRows(m) {
  $("[data-monitor] tbody").innerHTML = matching(m.participants).map((p) => `<tr>
      <td><code>${escape(p.participant_id)}</code>${p.simulated ? ' <span class="tag">simulated</span>' : ""}</td>
      <td><code data-test="recruitment-id">${escape(p.recruitment_id ?? "")}</code>${p.platform_status
        ? ` <span class="tag">${escape(p.platform_status)}</span>` : ""}</td>
      <td>${escape(p.arrival_index)}</td>
      <td>${escape(p.stage)}${p.paused ? ' <span class="paused">paused</span>' : ""}
        ${p.status === "abandoned" ? '<span class="paused">abandoned</span>' : ""}</td>
      <td>${escape(p.block_order.map(label).join(" → "))}</td>
      <td>${progress(p)}</td>
      <td data-types="${escape(p.participant_id)}">${typesCell(typeSummary(shownTypes[p.participant_id]))}</td>
      <td>${new Date(p.last_activity).toLocaleTimeString()}</td>
      <td><button type="button" class="secondary" data-withdraw="${escape(p.participant_id)}"
        aria-label="Withdraw ${escape(p.participant_id)}">Withdraw</button></td>
    </tr>`).join("");
}

// The bonus file's summary (when the protocol sets a bonus) and the target's actions.
async function showRecruitment(code, m) {
  let bonus = "";
  try {
    const b = await api.request("GET", `/api/admin/studies/${code}/bonus`);
    bonus = `<button type="button" class="secondary" data-download-bonus>Download the bonus file</button>
      <span class="muted" data-test="bonus-summary">${escape(b.participants)} finishers, total
      ${escape(b.total.toFixed(2))} (${escape(b.bonus_per_point)} a point)${b.without_id
        ? `; ${escape(b.without_id)} without a recruitment id left out` : ""}</span>`;
  } catch (error) {
    if (error.status !== 409) throw error; // no bonus in this protocol
  }
  $("[data-bonus]").innerHTML = bonus;
  const reopen = m.status === "closed" && m.closed_at_target;
  const target = m.target_finished !== null && m.status !== "closed";
  $("[data-target-actions]").innerHTML = reopen || target ? `<label>Target of finished
      participants <input type="number" min="1" value="${escape(m.target_finished ?? "")}"
      data-new-target></label> <button type="button" class="secondary" data-raise-target>${reopen
        ? "Raise the target and open again" : "Change the target"}</button>` : "";
}

async function refreshMonitor(code) {
  const simulated = $("[data-include-simulated]").checked ? "?include_simulated=true" : "";
  const [m, withdrawals, plot, types] = await Promise.all([
    api.request("GET", `/api/admin/studies/${code}/monitor${simulated}`),
    api.request("GET", `/api/admin/studies/${code}/withdrawals`),
    api.request("GET", `/api/admin/studies/${code}/success-over-rounds`),
    api.request("GET", `/api/admin/studies/${code}/types${simulated}`),
  ]);
  if ($("#monitor").dataset.code !== code) return;
  showStatus(m);
  if (m.opponents.includes("adaptive") && !$("[data-export=switches]")) { // its decisions' export
    $("[data-exports]").insertAdjacentHTML("beforeend",
      '<button type="button" class="secondary" data-export="switches">Export switches.csv</button>');
  }
  const s = m.statuses;
  const tests = m.simulated && !simulated ? ` (${m.simulated} simulated left out)` : "";
  $("[data-monitor-summary]").textContent = `${m.participants.length} participants${tests}: ${s.active} active,
    ${s.finished} finished, ${s.abandoned} abandoned, ${s.withdrawn} withdrawn. Success so far: `
    + Object.entries(m.success_by_opponent).map(([k, v]) => `${label(k)} ${percent(v)}`).join(", ")
    + (m.lobby ? `. In the lobby: ${lobbyView(m.lobby).waiting} waiting` : "");
  $("[data-funnel]").innerHTML = funnelChart(funnelRows(m.funnel));
  showBalance(m);
  $("[data-plot]").innerHTML = successChart(successSeries(plot));
  shownMonitor = m;
  shownTypes = Object.fromEntries(types.participants.map((t) => [t.participant_id, t]));
  participantRows(m);
  await showRecruitment(code, m);
  $("[data-withdrawals]").innerHTML = withdrawals.map((w) =>
    `<li><code>${escape(w.participant_public_id)}</code> at ${new Date(w.withdrawn_at).toLocaleString()}:
      ${escape(w.reason)} (${escape(Object.entries(w.rows_deleted).map(([k, v]) => `${v} ${k}`).join(", "))})</li>`)
    .join("") || "<li>None.</li>";
  showRefusals(m.refusals);
  showRobotSessions(m);
  showLobby(m);
}

// The lobby of the human blocks (SPEC §7): hidden for a study without them.
function showLobby(m) {
  const section = $("[data-lobby]");
  const view = lobbyView(m.lobby);
  section.hidden = !view;
  if (!view) return;
  $("[data-lobby-rule]").textContent = view.rule;
  $("[data-lobby-blocks] tbody").innerHTML = view.rows.map((r) => `<tr data-block="${escape(r.block)}">
      <td class="nowrap">Block ${escape(r.block)}</td>
      <td data-test="lobby-waiting">${r.waiting.map((w) => `<span class="nowrap"><code>${escape(w.code)}</code> ${escape(w.waited)}</span>${
        w.silent ? ' <span class="tag" title="no request for the idle time: the seat is free">silent</span>' : ""}`)
        .join(", ") || '<span class="muted">nobody</span>'}</td>
      <td class="count" data-test="lobby-pairs">${escape(r.pairs)}</td>
      <td data-test="lobby-fallbacks">${escape(r.agent)} agent seated, ${escape(r.skipped)} skipped;
        ${escape(r.lost)} handed over mid-block</td>
      <td data-test="lobby-left">${escape(r.left)} left, ${escape(r.idle)} silent</td>
      <td data-test="lobby-wait">${escape(r.mean)} / ${escape(r.longest)}
        <span class="muted">(${escape(r.waits)} waits)</span></td></tr>`).join("");
  $("[data-lobby-pairs] tbody").innerHTML = view.pairs.map((p) => `<tr>
      <td>${p.codes.map((c) => `<code>${escape(c)}</code>`).join(" + ")}</td>
      <td>Block ${escape(p.block)}</td><td>${new Date(p.made_at).toLocaleTimeString()}</td>
      <td data-test="pair-state">${escape(p.state)}</td></tr>`).join("")
    || '<tr><td colspan="4" class="muted">No pairs yet.</td></tr>';
}

// A robot study's sessions (issue 28): hidden for a web study.
function showRobotSessions(m) {
  const section = $("[data-robot-monitor]");
  section.hidden = !m.robot;
  if (!m.robot) return;
  $("[data-robot-summary]").textContent = robotSummary(m.robot);
  $("[data-robot-sessions] tbody").innerHTML = robotSessionRows(m.robot)
    || '<tr><td colspan="6" class="muted">No sessions yet.</td></tr>';
}

function openMonitor(code) {
  $("#monitor").hidden = false;
  $("#monitor").dataset.code = code;
  $("[data-status-actions]").dataset.shown = "";
  $("[data-monitor-title]").textContent = code;
  $("[data-report-note]").textContent = "";
  $("[data-exports]").innerHTML = ["rounds", "turns", "surveys", "participants"]
    .map((k) => `<button type="button" class="secondary" data-export="${k}">Export ${k}.csv</button>`).join("");
  clearInterval(monitorTimer);
  const refresh = () => refreshMonitor(code).catch((error) => {
    $("[data-monitor-summary]").textContent = `The monitor could not be read: ${error.message}`;
  });
  refresh();
  monitorTimer = setInterval(refresh, 3000);
}

// The report's and the archive's query: whom they hold, and (the archive) with identifiers.
function reportQuery(archive = false) {
  const query = new URLSearchParams();
  if ($("[data-include-unfinished]").checked) query.set("include_unfinished", "true");
  if (archive && $("[data-include-identifiers]").checked) query.set("identifiers", "true");
  return query.size ? `?${query}` : "";
}

const REFUSAL_TEXT = {
  unproven_resume: "a known recruitment id without its session id (someone else, or the person on another device)",
  finished: "the id of a participant who finished",
  withdrawn: "the id of a withdrawn participant",
  missing_id: "a link without the recruitment id",
};

function showRefusals(refusals) {
  const counts = Object.entries(refusals.counts).filter(([, n]) => n > 0);
  $("[data-refusals]").innerHTML = counts.map(([reason, n]) => {
    const latest = refusals.latest.find((r) => r.reason === reason);
    const who = latest?.participant_id ? `, naming <code>${escape(latest.participant_id)}</code>` : "";
    return `<li>${escape(n)} × ${escape(REFUSAL_TEXT[reason] ?? reason)} (latest
      ${escape(new Date(latest?.at).toLocaleString())}${who})</li>`;
  }).join("") || "<li>None.</li>";
}

async function openReport(code) {
  const note = $("[data-report-note]");
  const tab = window.open("", "_blank"); // now, while the click still counts (popup blockers)
  note.textContent = "Rendering the report (a few seconds)…";
  try {
    const blob = await fetchBlob(`/api/admin/studies/${code}/report.html${reportQuery()}`);
    const url = URL.createObjectURL(new Blob([blob], { type: "text/html" }));
    if (tab) tab.location.href = url;
    else window.location.assign(url);
    note.textContent = "";
  } catch (error) {
    tab?.close();
    note.textContent = error.message;
  }
}

async function downloadArchive(code) {
  const note = $("[data-report-note]");
  note.textContent = "Packing the archive…";
  try {
    saveBlob(await fetchBlob(`/api/admin/studies/${code}/archive.zip${reportQuery(true)}`), `corridor-${code}.zip`);
    note.textContent = "";
  } catch (error) {
    note.textContent = error.message;
  }
}

async function setStatus(code, status) {
  if (status === "closed" && !window.confirm(`Close study ${code}? Nobody new can enrol after this, `
    + "for good (those already in may finish).")) return;
  await api.request("PATCH", `/api/admin/studies/${code}`, { status });
  await Promise.all([refreshMonitor(code), showStudies(code)]);
}

document.addEventListener("click", async (event) => {
  const t = event.target.closest("button");
  if (!t) return;
  const code = $("#monitor").dataset.code;
  if (t.dataset.open) openMonitor(t.dataset.open);
  if (t.dataset.copy) openBuilder(await api.request("GET", `/api/admin/studies/${t.dataset.copy}/protocol.json`));
  if (t.dataset.newStudy !== undefined) openBuilder(null);
  if (t.dataset.draftDefault !== undefined) openBuilder(null);
  if (t.dataset.downloadDraft !== undefined) {
    saveBlob(new Blob([`${JSON.stringify(draft, null, 2)}\n`], { type: "application/json" }),
      `${(draft?.name || "protocol").replace(/[^\w.-]+/g, "-")}.json`);
  }
  if (t.dataset.preview !== undefined) preview();
  if (t.dataset.create !== undefined) create();
  if (t.dataset.closeBuilder !== undefined) $("#builder").hidden = true;
  if (t.dataset.setStatus) setStatus(code, t.dataset.setStatus);
  if (t.dataset.openReport !== undefined) openReport(code);
  if (t.dataset.downloadArchive !== undefined) downloadArchive(code);
  if (t.dataset.export) {
    saveBlob(await fetchBlob(`/api/admin/studies/${code}/export/${t.dataset.export}.csv`), `${code}-${t.dataset.export}.csv`);
  }
  if (t.dataset.downloadBonus !== undefined) {
    saveBlob(await fetchBlob(`/api/admin/studies/${code}/export/bonus.csv`), `${code}-bonus.csv`);
  }
  if (t.dataset.raiseTarget !== undefined) {
    const target = Number($("[data-new-target]").value);
    const closed = shownMonitor?.status === "closed";
    try {
      await api.request("PATCH", `/api/admin/studies/${code}`,
        closed ? { target_finished: target, status: "open" } : { target_finished: target });
      $("[data-recruitment-note]").textContent = `Target: ${target} finished participants${closed ? "; the study is open again" : ""}.`;
    } catch (error) {
      $("[data-recruitment-note]").textContent = error.message;
    }
    await Promise.all([refreshMonitor(code), showStudies(code)]);
  }
  if (t.dataset.runTest !== undefined) {
    try {
      const started = await api.request("POST", `/api/admin/studies/${code}/simulations`,
        { participants: Number($("[data-test-count]").value) });
      $("[data-include-simulated]").checked = true;
      $("[data-recruitment-note]").textContent = `${started.message}: shown below as they play.`;
      refreshMonitor(code);
    } catch (error) {
      $("[data-recruitment-note]").textContent = error.message;
    }
  }
  if (t.dataset.withdraw) {
    const reason = prompt(`Withdraw ${t.dataset.withdraw}? All their data will be deleted. Reason:`,
      "participant asked");
    if (reason === null) return;
    await api.request("DELETE", `/api/admin/studies/${code}/participants/${t.dataset.withdraw}`,
      { reason: reason || "participant asked" });
    refreshMonitor(code);
  }
});

$("[data-participant-search]").addEventListener("input", () => shownMonitor && participantRows(shownMonitor));
$("[data-include-simulated]").addEventListener("change", () => refreshMonitor($("#monitor").dataset.code));
$("[data-import-statuses]").addEventListener("change", async (event) => {
  const [file] = event.target.files;
  event.target.value = "";
  if (!file) return;
  const code = $("#monitor").dataset.code;
  try {
    const done = await api.request("POST", `/api/admin/studies/${code}/platform-statuses`,
      { csv: await file.text() });
    const statuses = Object.entries(done.statuses).map(([k, n]) => `${n} ${k}`).join(", ");
    $("[data-recruitment-note]").textContent = `${file.name}: ${done.matched} participants marked`
      + `${statuses ? ` (${statuses})` : ""}; ${done.unmatched} ids of the file are no participant here.`;
    refreshMonitor(code);
  } catch (error) {
    $("[data-recruitment-note]").textContent = `${file.name}: ${error.message}`;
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
    $("[data-token-error]").textContent = "";
    $("[data-login]").token.removeAttribute("aria-invalid");
  } catch (e) {
    sessionStorage.removeItem("corridor:admin");
    $("#login").hidden = false;
    $("#studies").hidden = true;
    const field = $("[data-login]").token;
    if (field.value) { // a token typed here and refused: said at the field
      $("[data-token-error]").textContent = `That token was not accepted: ${e.message}`;
      field.setAttribute("aria-invalid", "true");
      field.focus();
    }
  }
}

start();
