// What the live region says as the game goes, for screen readers: each round's start with the
// objective; each turn with both positions and the time; the seconds left at fixed points (not
// every tick); both moves once a turn resolves; the round's outcome and the score; a problem;
// in a human block, who sits across when it changes (the other participant, the fallback agent
// in their place) and that one's move is in while the partner's is awaited.
// No DOM here: `next(view)` takes game.js's view each frame and returns the words to say when
// there is something new, else null (renderer.js puts them in the live region).

import { MIDDLE_ROW } from "./game.js";
import { t, tn } from "./i18n.js";

// Seconds left at which the time is said again, when the turn is longer than that.
export const SPOKEN_SECONDS = [10, 5, 2];

function rows(p) {
  const n = Math.abs(p.y - MIDDLE_ROW);
  return n === 0 ? t("say.on_finish") : tn("say.rows", n);
}

export function positions(view) {
  if (!view.participant || !view.opponent) return "";
  return t("say.positions", {
    you_column: view.participant.x + 1,
    you_rows: rows(view.participant),
    opponent_column: view.opponent.x + 1,
    opponent_rows: rows(view.opponent),
  });
}

function moves(last) {
  const opponent = t(`say.move.${last.opponent}`);
  return last.timedOut ? t("say.timed_out", { opponent })
    : t("say.moves", { you: t(`say.move.${last.you}`), opponent });
}

export class Announcer {
  constructor() {
    this.turn = null; // the turn last announced ("block/round/turn")
    this.spoken = new Set(); // its seconds already said
    this.moves = null; // the resolved turn whose moves were said
    this.round = null; // the round whose outcome was said
    this.problem = null;
    this.partner = null; // "block/partner" last said
    this.awaited = null; // the turn whose wait for the partner's move was said
  }

  next(view) {
    const said = [];
    if (view.problem && view.problem !== this.problem) said.push(view.problem);
    this.problem = view.problem;
    if (view.partner) {
      const key = `${view.block}/${view.partner}`;
      if (key !== this.partner) {
        this.partner = key;
        said.push(t(`say.partner_${view.partner}`));
      }
    }
    const last = view.lastTurn;
    if (last && last.key !== this.moves) {
      this.moves = last.key;
      said.push(moves(last));
    }
    if (view.result && view.status !== "turn") {
      const key = `${view.block}/${view.result.index}`;
      if (key !== this.round) {
        this.round = key;
        said.push(t(`outcome.${view.result.success ? "success" : "failure"}.${view.result.objective}`),
          t("say.score", { you: view.scores.participant, opponent: view.scores.opponent }));
      }
    }
    if (view.status === "turn" && view.secondsLeft !== null && !view.waiting) {
      const key = `${view.block}/${view.roundIndex}/${view.turn}`;
      const seconds = Math.ceil(view.secondsLeft);
      if (key !== this.turn) {
        this.turn = key;
        this.spoken = new Set(SPOKEN_SECONDS.filter((s) => s >= seconds));
        if (view.turn === 1) {
          said.push(t("say.round", { round: view.roundIndex, rounds: view.rounds,
            objective: t(`objective.${view.objective}`) }));
        }
        said.push(t("say.turn", { step: view.turn, positions: positions(view),
          seconds: tn("say.seconds", seconds) }));
      } else {
        const due = SPOKEN_SECONDS.filter((s) => s >= seconds && !this.spoken.has(s));
        if (due.length) {
          for (const s of due) this.spoken.add(s);
          said.push(tn("say.seconds", Math.min(...due)));
        }
      }
    }
    if (view.awaitingPartner) {
      const key = `${view.block}/${view.roundIndex}/${view.turn}`;
      if (key !== this.awaited) {
        this.awaited = key;
        said.push(view.partner ? t("game.awaiting_partner") : t("game.awaiting_opponent"));
      }
    }
    return said.length ? said.join(" ") : null;
  }
}
