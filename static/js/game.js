// Game state and logic for the game screen. No DOM here: it takes the server's GameView and the
// time, and gives the renderer a plain view object. The server is the authority; this module
// only keeps the countdown display, refuses a second move for the same turn, and says when to
// ask the server again (a turn's deadline, the next round's opening, a human partner's move).

import { t, tn } from "./i18n.js";

export const ROWS = 11;
export const COLUMNS = 5;
export const MIDDLE_ROW = 5;
export const ACTIONS = ["left", "straight", "right"];
export const KEY_ACTIONS = { ArrowLeft: "left", ArrowUp: "straight", ArrowRight: "right" };

// How long after the server's grace for a late move (GameView.grace_seconds, the protocol's
// timing.grace_seconds) the page asks for the decided turn: a margin for the network's jitter.
export const REFRESH_MARGIN_SECONDS = 0.05;
// In a human block's lobby the page holds a request open (GET /api/game/lobby: the server keeps
// the seat meanwhile and answers as soon as the wait ends, else after LOBBY_HOLD_SECONDS) and
// asks again from its answer, not from a timer: a hidden tab's timers are throttled (Chrome: once
// a minute after 5 min), which lost the seat after the lobby's idle time. After one's move, while
// the human partner's is still to come, the page asks often (the turn resolves in the partner's
// request).
export const LOBBY_HOLD_SECONDS = 20;
export const PARTNER_POLL_MS = 250;

export class Game {
  constructor() {
    this.server = null; // the last GameView
    this.receivedAt = 0; // ms, local clock, when it arrived
    this.pending = null; // the move sent and not yet answered
    this.sentTurn = null; // "block/round/turn" of the last move sent
    this.problem = null; // e.g. the connection is lost; shown until the server answers again
  }

  // `problem`: what went wrong with the request before this view, if anything.
  load(view, now, problem = null) {
    this.server = view;
    this.receivedAt = now;
    this.pending = null;
    this.problem = problem;
  }

  // The move sent got no result (refused, or no answer): if the server still has the turn open,
  // the participant may move again.
  moveFailed() {
    this.pending = null;
    this.sentTurn = null;
  }

  turnKey() {
    const v = this.server;
    return v && v.status === "turn" ? `${v.block}/${v.round.index}/${v.turn}` : null;
  }

  secondsLeft(now) {
    const v = this.server;
    if (!v || v.status !== "turn") return null;
    return Math.max(0, v.seconds_left - (now - this.receivedAt) / 1000);
  }

  canMove(now) {
    const key = this.turnKey();
    return key !== null && this.pending === null && this.sentTurn !== key
      && !this.server.awaiting_partner && this.secondsLeft(now) > 0;
  }

  // The move to send for the open turn, or null when no move may be sent now.
  beginMove(action, now) {
    if (!ACTIONS.includes(action) || !this.canMove(now)) return null;
    const v = this.server;
    const shownFor = v.turn_seconds - v.seconds_left + (now - this.receivedAt) / 1000;
    this.sentTurn = this.turnKey();
    this.pending = {
      block: v.block,
      round: v.round.index,
      turn: v.turn,
      action,
      client_reaction_ms: Math.round(Math.max(0, shownFor) * 1000),
    };
    return this.pending;
  }

  // After a move's answer: the next view comes with it (MoveResult.state.game).
  applyResult(result, now) {
    if (result.state.game) this.load(result.state.game, now);
    else this.pending = null;
  }

  // Milliseconds until the server should be asked again, or null when nothing will change.
  refreshIn(now) {
    const v = this.server;
    if (!v || this.pending) return null;
    if (v.status === "lobby") return null; // the held lobby request asks (application.js)
    if (v.status === "turn") {
      const deadline = (this.secondsLeft(now) + v.grace_seconds + REFRESH_MARGIN_SECONDS) * 1000;
      return v.awaiting_partner ? Math.min(PARTNER_POLL_MS, deadline) : deadline;
    }
    if (v.status === "outcome") return Math.max(0, v.opens_in * 1000 - (now - this.receivedAt));
    return null;
  }

  // Everything the renderer needs, as plain data.
  view(now) {
    const v = this.server;
    if (!v) return null;
    const path = (ps) => (ps && ps.length ? ps : []);
    const round = v.round;
    const mine = path(round?.participant_path);
    const theirs = path(round?.opponent_path);
    const left = this.secondsLeft(now);
    const ended = v.status === "outcome" || v.status === "paused";
    const result = ended ? v.last_round : null;
    const lobby = v.status === "lobby" && v.lobby ? {
      waited: v.lobby.waited_seconds + (now - this.receivedAt) / 1000,
      max: v.lobby.max_wait_seconds,
      told: v.lobby.told,
    } : null;
    return {
      status: v.status,
      practice: v.practice,
      block: v.block,
      roundIndex: round ? round.index : null,
      rounds: v.rounds,
      roundLabel: round ? t("game.round", { round: round.index, rounds: v.rounds })
        : tn("game.rounds", v.rounds),
      objective: round ? round.objective : null,
      participant: mine.at(-1) ?? null,
      opponent: theirs.at(-1) ?? null,
      participantTrail: mine.slice(0, -1),
      opponentTrail: theirs.slice(0, -1),
      scores: { participant: v.participant_score, opponent: v.opponent_score },
      secondsLeft: left,
      fractionLeft: left === null ? null : left / v.turn_seconds,
      turn: v.turn,
      // A move of this turn is on its way or in (then the human partner's is awaited).
      waiting: this.pending !== null || Boolean(v.awaiting_partner && v.status === "turn"),
      awaitingPartner: Boolean(v.awaiting_partner && v.status === "turn"),
      // Who sits across a human block, when the protocol tells ("human", "agent": the
      // fallback agent in a person's place); null for an agent block or when not told.
      partner: v.partner ?? null,
      lobby,
      timedOut: Boolean(v.last_turn?.timed_out),
      // The last resolved turn of the round shown: both moves, for the live region.
      lastTurn: v.last_turn && round ? {
        key: `${v.block}/${round.index}/${v.last_turn.index}`,
        you: v.last_turn.participant_action,
        opponent: v.last_turn.opponent_action,
        timedOut: v.last_turn.timed_out,
      } : null,
      problem: this.problem,
      result,
      reaction: v.last_round ? v.last_round.opponent_reaction : null,
      reactionRound: v.last_round ? v.last_round.index : null,
    };
  }
}
