// The trial runner: the experimenter's tablet beside the corridor. It enrols the participant
// (consent and demographics), shows each trial's start position and objective to read out,
// starts and ends trials, draws both tracked positions on the grid, shows the outcome judged
// from the track with a one-tap override, repeats an interrupted trial, runs the survey after
// each policy and the pause between them, and shows the robot link's state. Everything it
// shows comes from /api/admin/robot (the server keeps the session; a reload resumes it).

import { escape } from "./pages.js";

const $ = (selector) => document.querySelector(selector);
const POLL_MS = 500;
const LABELS = { pos_te: "Pos-TE", neg_te: "Neg-TE", non_te: "Non-TE" };

const api = {
  token: null,
  async call(method, path, body) {
    const response = await fetch(`/api/admin/robot${path}`, {
      method,
      headers: { Authorization: `Bearer ${this.token}`, "Content-Type": "application/json" },
      body: body === undefined ? undefined : JSON.stringify(body),
    });
    const data = await response.json().catch(() => ({}));
    if (!response.ok) {
      const error = new Error(data.detail ?? `${response.status}`);
      error.status = response.status;
      throw error;
    }
    return data;
  },
};

const view = { study: null, studyInfo: null, session: null, state: null, timer: null };

function show(page) {
  for (const section of document.querySelectorAll("section.page")) section.hidden = section.id !== page;
}

function problem(error) {
  $("[data-error]").textContent = error ? String(error.message ?? error) : "";
}

async function guarded(work) {
  try {
    problem(null);
    return await work();
  } catch (error) {
    if (error.status === 401) {
      sessionStorage.removeItem("corridor:admin");
      show("login");
    }
    problem(error);
    return null;
  }
}

// --- studies and sessions ---------------------------------------------------------------------

async function chooseStudy() {
  const studies = await api.call("GET", "/studies");
  const select = $("[data-study]");
  select.innerHTML = studies.map((s) => `<option value="${escape(s.code)}">${escape(s.name)}
    (${escape(s.code)}, ${escape(s.status)})</option>`).join("");
  if (!studies.length) {
    problem("No robot study on this server: serve a protocol of kind in_person_robot.");
    return;
  }
  view.study = view.study && studies.some((s) => s.code === view.study) ? view.study : studies[0].code;
  select.value = view.study;
  await listSessions();
  show("choose");
}

async function listSessions() {
  view.studyInfo = await api.call("GET", `/studies/${view.study}`);
  const sessions = await api.call("GET", `/studies/${view.study}/sessions`);
  $("[data-sessions] tbody").innerHTML = sessions.map((s) => `<tr>
      <td>${s.session}</td><td><code>${escape(s.participant_id)}</code>${s.simulated ? " (simulated)" : ""}</td>
      <td>${escape(s.stage)}</td><td>${escape(s.link)}</td>
      <td><button type="button" class="secondary" data-open="${s.session}">Open</button></td></tr>`).join("")
    || `<tr><td colspan="5" class="muted">No sessions yet.</td></tr>`;
}

function showEnrol() {
  const info = view.studyInfo;
  $("[data-title]").textContent = info.texts.title;
  $("[data-consent]").innerHTML = info.texts.consent.split(/\n\s*\n/)
    .map((p) => `<p>${escape(p)}</p>`).join("");
  const form = $("[data-enrol]");
  form.reset();
  form.age.min = info.demographics.min_age;
  form.age.max = info.demographics.max_age;
  form.gender.innerHTML = `<option value="">Choose</option>${info.demographics.genders
    .map((g) => `<option>${escape(g)}</option>`).join("")}`;
  $("[data-enrol-error]").textContent = "";
  show("enrol");
}

async function enrol(event) {
  event.preventDefault();
  const form = event.target;
  try {
    const state = await api.call("POST", `/studies/${view.study}/sessions`, {
      consent: form.consent.checked, age: Number(form.age.value), gender: form.gender.value,
    });
    openSession(state.session, state, state.robot_token);
  } catch (error) {
    $("[data-enrol-error]").textContent = error.message;
  }
}

// --- one session --------------------------------------------------------------------------------

function openSession(id, state = null, robotToken = null) {
  view.session = id;
  $("[data-token-note]").textContent = robotToken
    ? `The robot's token for this session (give it to the robot now; it is not shown again): ${robotToken}`
    : "";
  show("session");
  if (state) render(state);
  clearInterval(view.timer);
  view.timer = setInterval(() => refresh(), POLL_MS);
  refresh();
}

async function refresh() {
  if (view.session === null) return;
  try {
    render(await api.call("GET", `/sessions/${view.session}`));
  } catch (error) {
    problem(error);
  }
}

function render(state) {
  view.state = state;
  const link = $("[data-link]");
  link.className = `link ${state.link.state}`;
  link.textContent = {
    never: "Robot link: not connected yet",
    connected: `Robot link: connected (${state.link.seconds_since ?? 0} s ago)`,
    silent: `Robot link: silent for ${state.link.seconds_since} s`,
  }[state.link.state];
  $("[data-participant]").textContent = state.participant_id;
  $("[data-session-id]").textContent = state.session;
  const current = state.blocks.find((b) => b.position === state.current_block);
  $("[data-block]").textContent = current
    ? `policy ${current.position} of ${state.blocks.length}: ${LABELS[current.opponent] ?? current.opponent}`
    : "";
  $("[data-blocks]").innerHTML = state.blocks.map((b) => `<li class="${b === current ? "current" : ""}">
      ${b.position}. ${escape(LABELS[b.opponent] ?? b.opponent)}: ${b.ended} / ${b.trials} trials
      ${b.interrupted ? `(${b.interrupted} interrupted)` : ""}</li>`).join("");
  const stage = state.stage;
  $("[data-play]").hidden = stage !== "play";
  $("[data-survey]").hidden = stage !== "survey";
  $("[data-pause]").hidden = stage !== "pause";
  $("[data-complete]").hidden = stage !== "complete";
  if (stage === "play") renderTrial(state);
  if (stage === "survey") renderSurvey(state.survey);
  if (stage === "pause") $("[data-pause-until]").textContent = new Date(state.pause_until).toLocaleTimeString();
  if (stage === "complete") $("[data-debrief]").textContent = view.studyInfo?.texts.debrief ?? "";
  renderLast(state.last_trial);
  drawGrid(state.trial ?? state.last_trial, state.region);
}

function renderTrial(state) {
  const trial = state.trial;
  const card = $("[data-trial-card]");
  card.className = `trial-card ${trial?.status ?? ""}`;
  const last = state.last_trial;
  const repeat = !trial && last?.status === "interrupted";
  $("[data-next]").textContent = repeat ? `Repeat trial ${last.index}` : "Set up the next trial";
  $("[data-next]").disabled = Boolean(trial);
  $("[data-start-trial]").disabled = trial?.status !== "ready";
  $("[data-end-trial]").disabled = trial?.status !== "running";
  $("[data-interrupt]").disabled = !trial;
  if (!trial) {
    $("[data-trial-number]").textContent = "No trial set up";
    $("[data-start]").textContent = "—";
    $("[data-objective]").textContent = "—";
    $("[data-trial-status]").textContent = "";
    return;
  }
  const block = state.blocks.find((b) => b.position === trial.block);
  $("[data-trial-number]").textContent = `Trial ${trial.index} of ${block.trials}`
    + (trial.attempt > 1 ? ` (repeat, attempt ${trial.attempt})` : "");
  $("[data-start]").textContent = String(trial.start_position);
  $("[data-objective]").textContent = trial.objective.toUpperCase();
  const decided = trial.steps.length;
  $("[data-trial-status]").textContent = trial.status === "ready"
    ? "Read out the start position and the objective, then start."
    : `Running: ${decided} of 5 decisions` + (trial.held_positions ? `, ${trial.held_positions} positions held` : "")
      + (trial.gap_too_long ? " — tracker gap too long" : "");
}

function renderLast(last) {
  const button = $("[data-override]");
  if (!last) {
    $("[data-last-text]").textContent = "None yet.";
    $("[data-last-outcome]").textContent = "";
    button.hidden = true;
    return;
  }
  if (last.status === "interrupted") {
    $("[data-last-text]").textContent = `Trial ${last.index} (attempt ${last.attempt}) was interrupted`
      + ` (${last.interrupted_reason}); it counts for nothing and is repeated next.`;
    $("[data-last-outcome]").textContent = "";
    button.hidden = true;
    return;
  }
  const changed = last.final_outcome !== last.judged_outcome;
  $("[data-last-text]").textContent = `Trial ${last.index}: objective ${last.objective.toUpperCase()}; `
    + `judged ${last.judged_outcome.toUpperCase()} from the track`
    + (changed ? `, changed by ${last.overridden_by}` : "")
    + (last.gap_too_long ? "; tracker gap too long" : "");
  $("[data-last-outcome]").textContent = `${last.final_outcome.toUpperCase()} — ${last.success ? "success" : "no success"}`;
  const other = last.final_outcome === "meet" ? "pass" : "meet";
  button.hidden = false;
  button.dataset.trial = last.id;
  button.dataset.outcome = other;
  button.textContent = `It was a ${other.toUpperCase()}`;
}

function renderSurvey(survey) {
  const form = $("[data-survey]");
  if (form.dataset.block === String(survey.block)) return; // keep what is being answered
  form.dataset.block = survey.block;
  const [low, high] = survey.scale;
  $("[data-items]").innerHTML = survey.items.map((item) => `<fieldset>
      <legend>${escape(item.text)}</legend><div class="scale"><span class="muted">${escape(low)}</span>
      ${[1, 2, 3, 4, 5].map((n) => `<label><input type="radio" name="${escape(item.key)}" value="${n}" required> ${n}</label>`).join("")}
      <span class="muted">${escape(high)}</span></div></fieldset>`).join("");
}

// The region seen from above: the robot's start row at the top, the participant's at the bottom.
function drawGrid(trial, region) {
  const svg = $("[data-grid]");
  const cw = 250 / region.columns;
  const rh = 650 / region.rows;
  let cells = "";
  for (let r = 0; r < region.rows; r += 1) {
    for (let c = 0; c < region.columns; c += 1) {
      const kind = r === 5 ? "finish" : r === region.rows - 1 ? "start" : "";
      cells += `<rect class="cell ${kind}" x="${c * cw}" y="${r * rh}" width="${cw}" height="${rh}"></rect>`;
    }
  }
  for (let c = 0; c < region.columns; c += 1) {
    cells += `<text class="label" x="${c * cw + cw / 2 - 5}" y="${650 - 6}">${c}</text>`;
  }
  const dot = (who, p) => {
    if (!p) return "";
    const x = (p.lateral_m / region.width_m) * 250;
    const y = (p.long_m / region.length_m) * 650;
    return `<circle class="${who}" data-dot="${who}" cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="14"></circle>`;
  };
  const positions = trial?.positions ?? {};
  svg.innerHTML = `${cells}${dot("robot", positions.robot)}${dot("human", positions.human)}`;
}

// --- wiring -------------------------------------------------------------------------------------

async function act(method, path, body) {
  const done = await guarded(() => api.call(method, path, body));
  await refresh();
  return done;
}

function wire() {
  $("[data-login]").addEventListener("submit", (event) => {
    event.preventDefault();
    api.token = event.target.token.value;
    sessionStorage.setItem("corridor:admin", api.token);
    guarded(chooseStudy);
  });
  $("[data-study]").addEventListener("change", (event) => {
    view.study = event.target.value;
    guarded(listSessions);
  });
  $("[data-new]").addEventListener("click", showEnrol);
  $("[data-back]").addEventListener("click", () => show("choose"));
  $("[data-enrol]").addEventListener("submit", enrol);
  $("[data-sessions]").addEventListener("click", (event) => {
    const button = event.target.closest("[data-open]");
    if (button) openSession(Number(button.dataset.open));
  });
  $("[data-leave]").addEventListener("click", () => {
    clearInterval(view.timer);
    view.session = null;
    guarded(chooseStudy);
  });
  $("[data-next]").addEventListener("click", () => act("POST", `/sessions/${view.session}/trials`));
  $("[data-start-trial]").addEventListener("click", () => act("POST", `/trials/${view.state.trial.id}/start`));
  $("[data-end-trial]").addEventListener("click", () => act("POST", `/trials/${view.state.trial.id}/end`));
  $("[data-interrupt]").addEventListener("click", () => act("POST", `/trials/${view.state.trial.id}/interrupt`, { reason: "stopped" }));
  $("[data-override]").addEventListener("click", (event) => {
    const { trial, outcome } = event.target.dataset;
    act("POST", `/trials/${trial}/outcome`, { outcome, by: $("[data-by]").value || "experimenter" });
  });
  $("[data-end-pause]").addEventListener("click", () => act("POST", `/sessions/${view.session}/pause/end`));
  $("[data-survey]").addEventListener("submit", (event) => {
    event.preventDefault();
    const form = event.target;
    const responses = {};
    for (const input of form.querySelectorAll("input[type=radio]:checked")) responses[input.name] = Number(input.value);
    act("POST", `/sessions/${view.session}/survey`, { block: Number(form.dataset.block), responses });
  });
}

wire();
api.token = new URLSearchParams(window.location.hash.slice(1)).get("token")
  ?? sessionStorage.getItem("corridor:admin");
if (api.token) {
  sessionStorage.setItem("corridor:admin", api.token);
  guarded(chooseStudy);
} else {
  show("login");
}
