// The monitor's section for a robot study (issue 28): each session live, from the monitor's
// `robot` (null for a web study). Pure: markup from the server's answer, every value escaped.

import { escape } from "./pages.js";
import { OPPONENT_LABELS } from "./protocol.js";

const label = (opponent) => OPPONENT_LABELS[opponent] ?? opponent;
const LINK_TEXT = { connected: "connected", silent: "silent", never: "never connected" };

function ago(seconds) {
  if (seconds === null || seconds === undefined) return "–";
  if (seconds < 60) return `${seconds.toFixed(1)} s ago`;
  return `${Math.floor(seconds / 60)} min ${Math.round(seconds % 60)} s ago`;
}

function trialNow(s) {
  if (s.trial) {
    const repeat = s.trial.attempt > 1 ? ` (repeat, attempt ${escape(s.trial.attempt)})` : "";
    return `trial ${escape(s.trial.index)}${repeat}: ${escape(s.trial.status)}`;
  }
  if (s.stage === "survey") return "survey";
  if (s.stage === "pause") return `pause until ${escape(new Date(s.pause_until).toLocaleTimeString())}`;
  return s.stage === "complete" ? "finished" : "between trials";
}

export function robotSessionRows(robot) {
  return robot.sessions.map((s) => `<tr data-robot-session="${escape(s.session)}">
      <td><code>${escape(s.participant_id)}</code>${s.simulated ? ' <span class="tag">simulated</span>' : ""}</td>
      <td>${s.policy ? `block ${escape(s.current_block)}: ${escape(label(s.policy))}` : "–"}</td>
      <td>${s.blocks.map((b) => `<span class="tag" title="block ${escape(b.position)}">${escape(label(b.policy))}
        ${escape(b.ended)}/${escape(b.trials)}${b.interrupted ? `, ${escape(b.interrupted)} interrupted` : ""}</span>`).join(" ")}</td>
      <td>${trialNow(s)}</td>
      <td><span class="link-state ${escape(s.link)}">${escape(LINK_TEXT[s.link])}</span>
        <span class="muted">${s.link === "never" ? "" : escape(ago(s.link_seconds_since))}</span></td>
      <td>${escape(ago(s.last_decision_seconds_since))}</td>
    </tr>`).join("");
}

export function robotSummary(robot) {
  const l = robot.links;
  return `${robot.sessions.length} sessions; trials running now: ${robot.running}. Robot links of
    the unfinished sessions: ${l.connected} connected, ${l.silent} silent (no message for
    ${robot.link_timeout_seconds} s), ${l.never} never connected.`;
}
