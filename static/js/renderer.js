// Draws the game screen from the plain view object that game.js gives. Nothing else here.

import { Announcer, positions } from "./announcer.js";
import { COLUMNS, MIDDLE_ROW, ROWS } from "./game.js";
import { t } from "./i18n.js";

// Seconds as minutes and seconds, "1:05".
export function clock(seconds) {
  const s = Math.max(0, Math.floor(seconds));
  return `${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}`;
}

export class GameRenderer {
  constructor(root) {
    this.root = root;
    this.corridor = root.querySelector("[data-corridor]");
    this.cells = [];
    for (let y = 0; y < ROWS; y += 1) {
      for (let x = 0; x < COLUMNS; x += 1) {
        const cell = document.createElement("div");
        cell.className = "cell" + (y === MIDDLE_ROW ? " middle" : "");
        cell.dataset.x = x;
        cell.dataset.y = y;
        this.corridor.append(cell);
        this.cells.push(cell);
      }
    }
    this.field = (name) => root.querySelector(`[data-field="${name}"]`);
    this.live = root.querySelector("[data-live]");
    this.announcer = new Announcer();
    this.board = null;
  }

  cell(p) {
    return this.cells[p.y * COLUMNS + p.x];
  }

  render(view) {
    // State as attributes too: for assistive tools, styling and browser tests.
    this.root.dataset.status = view.status;
    this.root.dataset.turn = view.status === "turn" ? `${view.block}/${view.roundIndex}/${view.turn}` : "";
    this.root.dataset.waiting = String(view.waiting);
    this.root.dataset.awaiting = String(view.awaitingPartner);
    this.root.dataset.partner = view.partner ?? "";
    for (const cell of this.cells) {
      cell.className = "cell" + (Number(cell.dataset.y) === MIDDLE_ROW ? " middle" : "");
      cell.textContent = "";
    }
    for (const p of view.participantTrail) this.cell(p).classList.add("trail-you");
    for (const p of view.opponentTrail) this.cell(p).classList.add("trail-opponent");
    if (view.participant && view.opponent &&
        view.participant.x === view.opponent.x && view.participant.y === view.opponent.y) {
      const c = this.cell(view.participant);
      c.classList.add("both");
      c.innerHTML = '<span class="tile you">▲</span><span class="tile opponent">▼</span>';
    } else {
      if (view.participant) this.tile(view.participant, "you", "▲", t("game.you"));
      if (view.opponent) this.tile(view.opponent, "opponent", "▼", t("game.them"));
    }
    // The board as words: the picture's description holds both positions.
    const board = t("game.board", { rows: ROWS, columns: COLUMNS, positions: positions(view) }).trim();
    if (board !== this.board) this.corridor.setAttribute("aria-label", (this.board = board));
    const said = this.announcer.next(view);
    if (said && this.live) this.live.textContent = said;

    this.field("block").textContent = view.practice ? t("game.practice") : t("game.block", { block: view.block });
    this.field("round").textContent = view.roundLabel;
    const objective = this.field("objective");
    objective.textContent = view.objective ? t(`objective.${view.objective}`) : "—";
    objective.dataset.objective = view.objective ?? "";
    this.field("score-you").textContent = view.scores.participant;
    this.field("score-opponent").textContent = view.scores.opponent;

    const countdown = this.field("countdown");
    const bar = this.field("countdown-bar");
    if (view.secondsLeft === null) {
      countdown.textContent = view.status === "outcome" ? t("game.next_round") : "";
      bar.style.width = "0%";
    } else {
      // One's own move on its way: "…"; in, the partner's awaited: their time runs on.
      countdown.textContent = view.waiting && !view.awaitingPartner ? "…"
        : t("game.seconds", { n: Math.ceil(view.secondsLeft) });
      bar.style.width = `${Math.round(100 * view.fractionLeft)}%`;
      bar.classList.toggle("low", view.secondsLeft <= 2);
    }

    const note = this.field("note");
    note.textContent = view.problem
      ? view.problem
      : view.timedOut ? t("game.timed_out") : "";

    this.field("awaiting").textContent = !view.awaitingPartner ? ""
      : view.partner ? t("game.awaiting_partner") : t("game.awaiting_opponent");
    // A human block's opponent, when the protocol tells: the other participant, or the
    // fallback agent in their place.
    this.field("partner").textContent = view.partner ? t(`game.partner_${view.partner}`) : "";
    const waited = this.field("lobby-waited");
    if (waited && view.lobby) {
      const text = clock(Math.min(view.lobby.waited, view.lobby.max));
      if (waited.textContent !== text) waited.textContent = text;
    }

    const outcome = this.field("outcome");
    if (view.result) {
      outcome.hidden = false;
      outcome.dataset.success = view.result.success ? "yes" : "no";
      outcome.textContent = t(`outcome.${view.result.success ? "success" : "failure"}.${view.result.objective}`);
    } else {
      outcome.hidden = true;
    }
    this.field("reaction").textContent = view.reaction
      ? t("game.reaction", { round: view.reactionRound, text: view.reaction })
      : t("game.reaction_empty");

    for (const button of this.root.querySelectorAll("[data-action]")) {
      button.disabled = view.status !== "turn" || view.waiting;
    }
  }

  tile(p, who, symbol, label) {
    const c = this.cell(p);
    const long = label.length > 4 ? ' class="long"' : ""; // "Gegner": smaller, to fit the circle
    c.innerHTML = `<span class="tile ${who}" title="${label}">${symbol}<small${long}>${label}</small></span>`;
  }
}
