// The one wiring point: hands the game its input, renderer and the API, and walks the
// participant through the pages in the order the server's stage says.
//
// Every failed request ends where the participant can act (ApiError.status):
// - 401, the server no longer knows the token (withdrawn, or another database): a page saying
//   the participation has ended; nothing is sent after it.
// - 409, the state moved on (another tab, a turn that timed out): the state is read again and
//   the participant carries on where the server says they are.
// - another 4xx, the server refused what was sent: the same, and the page says why.
// - transient (no answer, 429, 5xx) even after api.js's retries: a page to try again, or in the
//   game a note while the state is read again; the game's clock runs on at the server.

import { Api, ApiError, newRequestId } from "./api.js";
import { Game, LOBBY_HOLD_SECONDS } from "./game.js";
import { setLanguage, t, tHtml } from "./i18n.js";
import { bindInput } from "./input.js";
import * as pages from "./pages.js";
import { clock, GameRenderer } from "./renderer.js";
import { TokenStore } from "./storage.js";

const page = document.querySelector("#page");
const screen = document.querySelector("#game");
const overlay = screen.querySelector("[data-overlay]");
const params = new URLSearchParams(window.location.search);
const code = params.get("study");
const connection = document.querySelector("[data-connection]");
const api = new Api({
  onWaiting: (status) => {
    connection.hidden = status === null;
    if (status === null) return;
    connection.textContent = status === 429 || status === 500 ? t("connection.busy")
      : t("connection.lost");
  },
});
// A participant's token: in the browser's storage, so that a refresh or a new tab resumes; a
// preview's in the tab's own, so that each tab is a participant of its own (an experimenter
// plays both sides of a human block in two tabs).
let tokens = null;
const now = () => performance.now();

// The link's parameters the server keeps (a recruitment platform's ids); names and values
// beyond what it accepts (a tracker's, say) are left out rather than refused.
function urlParams() {
  return Object.fromEntries([...params].filter(([key, value]) => key !== "study"
    && /^[A-Za-z0-9_.-]{1,64}$/.test(key) && value.length <= 200 && !value.includes("\0"))
    .slice(0, 20));
}

// A failed request in plain words, for the participant.
function explain(error) {
  if (error.status === 0) return t("problem.lost");
  if (error.transient) return t("problem.busy");
  return t("problem.refused", { detail: pages.sentence(error.message) });
}

// Sends a request until it is answered: when api.js's retries end without an answer, a page
// says so, and the participant's "Try again" sends the same request again.
async function persist(request) {
  for (;;) {
    try {
      return await request();
    } catch (error) {
      if (!error.transient) throw error;
      await pages.unanswered(page, explain(error));
    }
  }
}

async function main() {
  if (!code) return pages.message(page, t("error.no_study"), t("error.no_study_text"));
  let study;
  try {
    study = await persist(() => api.study(code));
  } catch (error) {
    if (error.status !== 404) throw error;
    return pages.message(page, t("error.unknown_study"), pages.sentence(error.message));
  }
  setLanguage(study.language);
  document.title = study.title;
  document.querySelector("[data-preview]").hidden = !study.preview;
  tokens = new TokenStore(study.preview ? window.sessionStorage : window.localStorage, code);
  api.token = tokens.get();
  let state = null;
  if (!api.token) {
    state = await enrol(study);
    if (!state) return;
  }
  let note = null;
  for (;;) {
    try {
      state ??= await persist(() => api.state());
      if (state.stage === "complete") return pages.complete(page, state);
      state = await stage(state, note);
      note = null;
    } catch (error) {
      if (error.status === 401) {
        tokens.clear();
        return pages.ended(page);
      }
      if (!(error instanceof ApiError) || state === null) throw error; // not even state reads
      state = null;
      note = error.status === 409 ? null : explain(error);
    }
  }
}

// The link's check, then consent, then enrolment. A link that cannot enrol is refused before
// the consent is read; a returner the link proves carries on without consenting again. One
// request id per consent click, sent with every retry, so the server enrols once however often
// the answer is lost. Returns the state, or null when the person declines or the server
// refuses them (the page then says why).
async function enrol(study) {
  const admitted = (arrival) => {
    tokens.set(arrival.token);
    api.token = arrival.token;
    return arrival.state;
  };
  try {
    const arrival = await persist(() => api.arrive(code, urlParams()));
    if (arrival.returning) return admitted(arrival);
    if (!(await pages.consent(page, study))) {
      pages.declined(page);
      return null;
    }
    const requestId = newRequestId();
    return admitted(await persist(() => api.enroll(code, urlParams(), requestId)));
  } catch (error) {
    if (!(error instanceof ApiError)) throw error;
    const title = error.status === 429 ? t("refused.later")
      : error.status === 409 ? t("refused.cannot") : t("refused.link");
    pages.refused(page, title, error.message);
    return null;
  }
}

// One stage's page and its answer to the server; returns the participant's next state.
// `note`: why the page is shown again.
// The page's texts come with the state (`state.page`): the server sends a page's words only
// once the participant is there.
async function stage(state, note) {
  if (state.stage === "demographics") {
    const d = await pages.demographics(page, state.page, note);
    return persist(() => api.demographics(d.age, d.gender));
  }
  if (state.stage === "instructions") {
    await pages.instructions(page, state.page, note);
    return persist(() => api.instructions());
  }
  if (state.stage === "play") return play(state, note);
  if (state.stage === "survey") {
    const responses = await pages.survey(page, state.page, state.block, state.blocks, note);
    return persist(() => api.survey(state.block, responses));
  }
  await pages.debrief(page, state.page, state.participant_id, note);
  return persist(() => api.debrief());
}

// The prompt is the button's description: a screen reader says it with the focused button.
function showOverlay(text, buttonLabel, note) {
  overlay.hidden = false;
  overlay.innerHTML = `<div class="card"><p id="overlay-prompt">${pages.escape(text)}</p>
    ${note ? `<p class="note" role="alert">${pages.escape(note)}</p>` : ""}
    <button type="button" data-test="overlay-button"
      aria-describedby="overlay-prompt">${buttonLabel}</button></div>`;
  const button = overlay.querySelector("button");
  button.focus();
  return new Promise((resolve) => {
    const go = () => {
      button.disabled = true;
      document.removeEventListener("keydown", onKey);
      resolve();
    };
    const onKey = (event) => {
      if (event.key === "Enter") {
        event.preventDefault();
        go();
      }
    };
    button.addEventListener("click", go, { once: true });
    document.addEventListener("keydown", onKey);
  });
}

// Why a human block ended before its rounds, as the protocol lets the participant be told
// (`partner` and `lobby.told`), from the last view of it: nobody came to the lobby in time, or
// the partner left mid-block (the fallback `skip`). Null when it ended as blocks do.
function departure(last) {
  if (last?.status === "lobby") return last.lobby?.told ? t("lobby.skipped") : t("lobby.skipped_untold");
  if (last?.partner === "human" && last.round && last.round.index < last.rounds) {
    return t("game.partner_left");
  }
  return null;
}

// Plays the current block until the stage or block changes; returns the new participant state.
// Rejects with the ApiError of a 401 (the caller says the participation has ended).
async function play(state, note) {
  page.hidden = true;
  screen.hidden = false;
  const renderer = screen.renderer ?? (screen.renderer = new GameRenderer(screen));
  const game = new Game();
  const block = state.block;
  let timer = null;
  let frame = null;
  let over = false;
  let epoch = 0; // counts the participant's leaving the lobby
  let held = -1; // the epoch whose lobby request is held by the server now
  let finish;
  let fail;
  const finished = new Promise((resolve, reject) => {
    finish = resolve;
    fail = reject;
  });

  const draw = () => {
    const view = game.view(now());
    if (view) renderer.render(view);
    frame = requestAnimationFrame(draw);
  };
  const schedule = () => {
    clearTimeout(timer);
    const wait = game.refreshIn(now());
    if (wait !== null) timer = setTimeout(refresh, wait + 50);
  };
  // Shows the server's state, and asks the participant where the game waits for them.
  // `problem`: what went wrong with the last request, shown until the next state arrives.
  const accept = async (next, problem = null) => {
    if (over) return undefined;
    if (next.stage !== "play" || next.block !== block) {
      const gone = departure(game.server);
      if (gone) {
        game.server = null; // no key moves now; the board stays as it was
        await showOverlay(gone, t("page.continue"));
      }
      return finish(next);
    }
    game.load(next.game, now(), problem);
    if (next.game.status === "lobby") return lobby(next.game, problem);
    if (overlay.querySelector("[data-lobby]")) overlay.replaceChildren(); // paired, or left
    if (next.game.status === "ready") {
      const label = block === 0 ? t("game.start_practice") : t("game.start");
      return ask(next.game.prompt, label, problem, () => api.start());
    }
    if (next.game.status === "paused") {
      return ask(next.game.prompt, t("game.still_here"), problem, () => api.resume());
    }
    overlay.hidden = true;
    return schedule();
  };
  // A human block's lobby: the wait, its limit, and a way to leave (back to Start). Drawn once
  // and then only its time changes (renderer.js), so the focus stays on the button; a lobby
  // request held by the server keeps the seat (waitInLobby).
  const lobby = (view, problem) => {
    if (!overlay.querySelector("[data-lobby]")) {
      const { told } = view.lobby;
      const max = clock(view.lobby.max_wait_seconds);
      overlay.hidden = false;
      overlay.innerHTML = `<div class="card" data-lobby data-test="lobby">
        <h2 id="lobby-heading">${told ? t("lobby.heading") : t("lobby.heading_untold")}</h2>
        <p id="lobby-wait">${tHtml("lobby.waited", { time: '<span data-field="lobby-waited"'
          + ` data-test="lobby-waited">${clock(view.lobby.waited_seconds)}</span>` })}
          ${told ? t("lobby.limit", { max }) : t("lobby.limit_untold", { max })}</p>
        <p class="note" role="alert" data-field="lobby-problem" hidden></p>
        <button type="button" class="secondary" data-test="leave"
          aria-describedby="lobby-heading lobby-wait">${t("lobby.leave")}</button></div>`;
      const button = overlay.querySelector("button");
      button.addEventListener("click", () => {
        button.disabled = true;
        leave();
      }, { once: true });
      button.focus();
    }
    const note = overlay.querySelector("[data-field=lobby-problem]");
    note.hidden = !problem;
    note.textContent = problem ?? "";
    waitInLobby(); // not awaited: its answer comes when the wait ends, or in 20 s
    return undefined;
  };
  // One held lobby request at a time (per wait: Leave starts a new epoch), the next sent from
  // its answer, never from a timer (game.js, LOBBY_HOLD_SECONDS).
  const waitInLobby = async () => {
    clearTimeout(timer);
    if (over || held === epoch) return;
    const asked = epoch;
    held = asked;
    let next;
    try {
      next = await api.waitInLobby(LOBBY_HOLD_SECONDS);
    } catch (error) {
      if (held === asked) held = -1;
      if (asked === epoch) await recover(error);
      return;
    }
    if (held === asked) held = -1;
    if (asked === epoch) await accept(next).catch(recover);
  };
  const leave = async () => {
    epoch += 1; // a look at the lobby still on its way is not shown after this
    clearTimeout(timer);
    try {
      await accept(await api.leave());
    } catch (error) {
      await recover(error);
    }
  };
  const ask = async (text, label, problem, request) => {
    await showOverlay(text, label, problem);
    overlay.hidden = true;
    return over ? undefined : accept(await request());
  };
  // Any failed request: a 401 ends play; anything else reads the state again, saying what went
  // wrong unless the state merely moved on (409). The turn's keys work again.
  const recover = (error) => {
    if (!(error instanceof ApiError) || error.status === 401) return fail(error);
    game.moveFailed();
    return refresh(error.status === 409 ? null : explain(error));
  };
  const refresh = async (problem = null) => {
    clearTimeout(timer);
    if (over) return undefined;
    const asked = epoch;
    let next;
    try {
      next = await api.state();
      if (asked !== epoch) return undefined;
    } catch (error) {
      if (asked !== epoch) return undefined;
      if (!(error instanceof ApiError) || error.status === 401) return fail(error);
      game.problem = t("problem.retrying", { problem: explain(error) }); // the server's clock runs on
      timer = setTimeout(() => refresh(problem), 2000);
      return undefined;
    }
    return accept(next, problem).catch(recover);
  };
  const unbind = bindInput(screen, async (action) => {
    const move = game.beginMove(action, now());
    if (!move) return;
    clearTimeout(timer);
    try {
      const result = await api.move(move);
      game.applyResult(result, now());
      await accept(result.state);
    } catch (error) {
      await recover(error);
    }
  });

  draw();
  accept(state, note).catch(recover);
  try {
    return await finished;
  } finally {
    over = true;
    unbind();
    clearTimeout(timer);
    cancelAnimationFrame(frame);
    overlay.hidden = true;
    screen.hidden = true;
  }
}

main().catch((error) => {
  screen.hidden = true;
  pages.message(page, t("error.crash"), error.message ?? String(error));
});
