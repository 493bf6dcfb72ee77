// The one wiring point: hands the game its input, renderer and the API, and walks the
// participant through the pages in the order the server's stage says.

import { Api, ApiError } from "./api.js";
import { Game } from "./game.js";
import { bindInput } from "./input.js";
import * as pages from "./pages.js";
import { GameRenderer } from "./renderer.js";
import { TokenStore } from "./storage.js";

const page = document.querySelector("#page");
const screen = document.querySelector("#game");
const overlay = screen.querySelector("[data-overlay]");
const params = new URLSearchParams(window.location.search);
const code = params.get("study");
const connection = document.querySelector("[data-connection]");
const api = new Api({
  onConnection: (up) => {
    connection.hidden = up;
  },
});
const tokens = new TokenStore(window.localStorage, code);
const now = () => performance.now();

function urlParams() {
  return Object.fromEntries([...params].filter(([key]) => key !== "study"));
}

async function main() {
  if (!code) return pages.message(page, "No study", "This link does not name a study.");
  const study = await api.study(code);
  document.title = study.title;
  api.token = tokens.get();
  let state = null;
  if (api.token) {
    try {
      state = await api.state();
    } catch (error) {
      if (error.status !== 401) throw error;
      tokens.clear();
      api.token = null;
    }
  }
  if (!state) {
    if (!(await pages.consent(page, study))) return pages.declined(page);
    const enrolled = await api.enroll(code, urlParams());
    tokens.set(enrolled.token);
    api.token = enrolled.token;
    state = enrolled.state;
  }
  for (;;) {
    if (state.stage === "demographics") {
      const d = await pages.demographics(page, study);
      state = await retrying(() => api.demographics(d.age, d.gender));
    } else if (state.stage === "instructions") {
      await pages.instructions(page, study);
      state = await retrying(() => api.instructions());
    } else if (state.stage === "play") {
      state = await play(study, state);
    } else if (state.stage === "survey") {
      const responses = await pages.survey(page, study, state.block);
      state = await retrying(() => api.survey(state.block, responses));
    } else if (state.stage === "debrief") {
      await pages.debrief(page, study);
      state = await retrying(() => api.debrief());
    } else {
      return pages.complete(page, state);
    }
  }
}

// A stage's request that fails because the stage moved on (another tab) reloads the state.
async function retrying(request) {
  try {
    return await request();
  } catch (error) {
    if (error.status === 409) return api.state();
    throw error;
  }
}

function showOverlay(html, buttonLabel) {
  overlay.hidden = false;
  overlay.innerHTML = `<div class="card">${html}
    <button type="button" data-test="overlay-button">${buttonLabel}</button></div>`;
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

// Plays the current block until the stage or block changes; returns the new participant state.
async function play(study, state) {
  page.hidden = true;
  screen.hidden = false;
  const renderer = screen.renderer ?? (screen.renderer = new GameRenderer(screen));
  const game = new Game();
  const block = state.block;
  let timer = null;
  let frame = null;
  let finish;
  const finished = new Promise((resolve) => { finish = resolve; });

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
  const accept = async (next) => {
    if (next.stage !== "play" || next.block !== block) return finish(next);
    game.load(next.game, now());
    if (next.game.status === "ready") {
      const text = block === 0 ? study.instructions.split(/\n\s*\n/).at(-1)
        : block === 1 && study.practice_rounds ? study.practice_done : study.block_start;
      await showOverlay(`<p>${pages.escape(text)}</p>`, block === 0 ? "Start practice" : "Start");
      overlay.hidden = true;
      return accept(await retrying(() => api.start()));
    }
    if (next.game.status === "paused") {
      await showOverlay(`<p>${pages.escape(study.idle_prompt)}</p>`, "I am still here");
      overlay.hidden = true;
      return accept(await retrying(() => api.resume()));
    }
    overlay.hidden = true;
    schedule();
  };
  const refresh = async () => {
    try {
      await accept(await api.state());
    } catch (error) {
      game.problem = `${error.message} Trying again…`; // the server's clock runs on meanwhile
      timer = setTimeout(refresh, 2000);
    }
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
      if (!(error instanceof ApiError) || error.status === 0 || error.status === 409) {
        return refresh(); // timed out meanwhile, or the connection dropped: ask for the truth
      }
      throw error;
    }
  });

  draw();
  await accept(state);
  const next = await finished;
  unbind();
  clearTimeout(timer);
  cancelAnimationFrame(frame);
  screen.hidden = true;
  return next;
}

main().catch((error) => {
  screen.hidden = true;
  pages.message(page, "Something went wrong", error.message ?? String(error));
});
