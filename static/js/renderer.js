// Draws the game screen from the plain view object that game.js gives. Nothing else here.

import { COLUMNS, MIDDLE_ROW, ROWS } from "./game.js";

const OBJECTIVE_TEXT = {
  meet: "MEET — end in the same column as your opponent",
  pass: "PASS — end in a different column from your opponent",
};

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
  }

  cell(p) {
    return this.cells[p.y * COLUMNS + p.x];
  }

  render(view) {
    // State as attributes too: for assistive tools, styling and browser tests.
    this.root.dataset.status = view.status;
    this.root.dataset.turn = view.status === "turn" ? `${view.block}/${view.roundIndex}/${view.turn}` : "";
    this.root.dataset.waiting = String(view.waiting);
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
      if (view.participant) this.tile(view.participant, "you", "▲", "You");
      if (view.opponent) this.tile(view.opponent, "opponent", "▼", "Them");
    }

    this.field("block").textContent = view.practice ? "Practice" : `Opponent ${view.block}`;
    this.field("round").textContent = view.roundLabel;
    const objective = this.field("objective");
    objective.textContent = view.objective ? OBJECTIVE_TEXT[view.objective] : "—";
    objective.dataset.objective = view.objective ?? "";
    this.field("score-you").textContent = view.scores.participant;
    this.field("score-opponent").textContent = view.scores.opponent;

    const countdown = this.field("countdown");
    const bar = this.field("countdown-bar");
    if (view.secondsLeft === null) {
      countdown.textContent = view.status === "outcome" ? "next round…" : "";
      bar.style.width = "0%";
    } else {
      countdown.textContent = view.waiting ? "…" : `${Math.ceil(view.secondsLeft)} s`;
      bar.style.width = `${Math.round(100 * view.fractionLeft)}%`;
      bar.classList.toggle("low", view.secondsLeft <= 2);
    }

    const note = this.field("note");
    note.textContent = view.problem
      ? view.problem
      : view.timedOut ? "Time was up: you moved straight." : "";

    const outcome = this.field("outcome");
    if (view.result) {
      outcome.hidden = false;
      outcome.dataset.success = view.result.success ? "yes" : "no";
      outcome.textContent = view.result.success
        ? `✔ Success — you wanted to ${view.result.objective} and you did.`
        : `✘ Failed — you wanted to ${view.result.objective}, but you did not.`;
    } else {
      outcome.hidden = true;
    }
    this.field("reaction").textContent = view.reaction
      ? `Round ${view.reactionRound}: “${view.reaction}”`
      : "The opponent's reaction appears here after each round.";

    for (const button of this.root.querySelectorAll("[data-action]")) {
      button.disabled = view.status !== "turn" || view.waiting;
    }
  }

  tile(p, who, symbol, label) {
    const c = this.cell(p);
    c.innerHTML = `<span class="tile ${who}" title="${label}">${symbol}<small>${label}</small></span>`;
  }
}
