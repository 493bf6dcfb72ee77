// What the monitor shows, worked out from the server's answers: the funnel's rows, the balance
// of block orders, success over the rounds of a block in stretches. No DOM here (charts.js
// draws, admin.js wires).

import { OPPONENT_LABELS } from "./protocol.js";

export const CONDITIONS = ["collaboration", "competition"];

export function stepLabel(step) {
  if (step === "enrolled") return "Enrolled (consented)";
  if (step === "practice") return "Practice";
  if (step === "finished") return "Finished";
  return `Block ${step.replace("block", "")}`;
}

// The funnel's rows: who reached each step, split into those who went on, those still there,
// and those who stopped there (abandoned, withdrawn); widths are shares of the enrolled.
// `skipped`: of those who reached it, who skipped its block (a human block nobody came to).
export function funnelRows(funnel) {
  const total = Math.max(1, funnel[0]?.reached ?? 0);
  return funnel.map((s, n) => {
    const further = n + 1 < funnel.length ? funnel[n + 1].reached : 0;
    const parts = { further, active: s.active, abandoned: s.abandoned, withdrawn: s.withdrawn,
      finished: s.finished };
    const share = Object.fromEntries(Object.entries(parts).map(([k, v]) => [k, v / total]));
    return { step: s.step, label: stepLabel(s.step), reached: s.reached, skipped: s.skipped ?? 0,
      ...parts, share };
  });
}

export function permutations(items) {
  if (items.length <= 1) return [items];
  return items.flatMap((first, i) =>
    permutations(items.filter((_, j) => j !== i)).map((rest) => [first, ...rest]));
}

// Every block order of the protocol's opponents with its number of finishers (0 included), and
// how far the least and most used are apart.
// A protocol naming `human` more than once has fewer distinct orders than permutations: each
// is one row.
export function balanceRows(opponents, blockOrders) {
  const distinct = [...new Map(permutations(opponents).map((o) => [o.join("|"), o])).values()];
  const rows = distinct.map((order) => ({
    order,
    label: order.map((o) => OPPONENT_LABELS[o] ?? o).join(" → "),
    finished: blockOrders[order.join("|")] ?? 0,
  }));
  const counts = rows.map((r) => r.finished);
  return { rows, spread: rows.length ? Math.max(...counts) - Math.min(...counts) : 0 };
}

// Success per opponent and condition over the rounds of a block (an in-person robot study's
// trials: `unit`), pooled over participants, in stretches of `width` rounds (about `bins` of
// them) so that each point rests on a few rounds.
export function successSeries(plot, bins = 20) {
  const width = Math.max(1, Math.ceil(plot.rounds / bins));
  const series = {};
  for (const condition of CONDITIONS) {
    series[condition] = plot.opponents.map((opponent) => {
      const stretches = new Map();
      for (const c of plot.cells) {
        if (c.condition !== condition || c.opponent !== opponent) continue;
        const k = Math.floor((c.round_index - 1) / width);
        const s = stretches.get(k) ?? { rounds: 0, successes: 0 };
        s.rounds += c.rounds;
        s.successes += c.successes;
        stretches.set(k, s);
      }
      const points = [...stretches.entries()].sort((a, b) => a[0] - b[0]).map(([k, s]) => {
        const first = 1 + k * width;
        const last = Math.min(first + width - 1, plot.rounds);
        return { first, last, middle: (first + last) / 2, ...s, rate: s.successes / s.rounds };
      });
      return { opponent, label: OPPONENT_LABELS[opponent] ?? opponent, points };
    });
  }
  return { width, rounds: plot.rounds, unit: plot.unit ?? "round", series };
}

export const TYPE_LABELS = { non_te: "Non-TE", pos_te: "Pos-TE", neg_te: "Neg-TE", random: "Random" };

// A participant's live types (GET .../types, one entry): the closest type with its posterior,
// for all blocks and per block; null before any round is scored.
export function typeSummary(entry) {
  if (!entry) return null;
  if (!entry.posterior) return entry.pending_rounds ? { pending: entry.pending_rounds } : null;
  const share = (t) => Math.round(100 * t.posterior[t.closest]);
  return {
    closest: entry.closest,
    label: TYPE_LABELS[entry.closest] ?? entry.closest,
    percent: share(entry),
    rounds: entry.rounds,
    gain: entry.gain_per_move,
    pending: entry.pending_rounds,
    parts: Object.entries(entry.posterior).map(([type, p]) => ({ type, p })),
    blocks: entry.blocks.map((b) => ({
      position: b.position,
      opponent: b.opponent,
      rounds: b.rounds,
      closest: b.closest,
      label: b.closest ? (TYPE_LABELS[b.closest] ?? b.closest) : null,
      percent: b.posterior ? share(b) : null,
      missing: b.missing,
    })),
  };
}

// The lobby of a study's human blocks (SPEC §7; the monitor's `lobby`, null without them): a
// row per block position (who waits now, longest first; the pairs made; the waits that ended
// without a partner; the waits' mean and longest), the pairs latest first (at most `most`), and
// a line saying the protocol's rule.
export function lobbyView(lobby, most = 20) {
  if (!lobby) return null;
  const seconds = (s) => (s === null ? "–" : `${Math.round(s)} s`);
  const fallback = lobby.fallback === "skip" ? "the block is skipped"
    : `the ${OPPONENT_LABELS[lobby.fallback] ?? lobby.fallback} agent takes the seat`;
  const rows = lobby.blocks.map((b) => ({
    block: b.block,
    waiting: b.waiting.map((w) => ({ code: w.participant_id, waited: seconds(w.waited_seconds),
      silent: w.silent })),
    pairs: b.pairs_made,
    agent: b.fallbacks.agent,
    skipped: b.fallbacks.skipped,
    lost: b.fallbacks.partner_lost,
    left: b.fallbacks.left,
    idle: b.fallbacks.idle,
    waits: b.waits,
    mean: seconds(b.mean_wait_seconds),
    longest: seconds(b.max_wait_seconds),
  }));
  const pairs = lobby.blocks.flatMap((b) => b.pairs)
    .sort((x, y) => (x.made_at < y.made_at ? 1 : x.made_at > y.made_at ? -1 : 0)).slice(0, most)
    .map((p) => ({ block: p.block, made_at: p.made_at, state: p.state,
      codes: p.participant_ids.map((c) => c ?? "(withdrawn)") }));
  const waiting = rows.reduce((n, r) => n + r.waiting.filter((w) => !w.silent).length, 0);
  const made = rows.reduce((n, r) => n + r.pairs, 0);
  return {
    rows,
    pairs,
    waiting,
    made,
    rule: `A participant waits up to ${seconds(lobby.max_wait_seconds)} for another; then ${fallback}. `
      + `A waiting page silent for ${seconds(lobby.lobby_idle_seconds)} loses its seat.`,
  };
}
