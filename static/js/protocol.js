// A draft protocol as the experimenter's form edits it: which fields the form shows, reading and
// writing them by their dotted path, the opponents and their artefacts, the survey items.
// No DOM here: protocol-form.js draws the form and hands values back; the server's schema
// (POST /api/admin/protocols/check) is the only judge of what is valid.

export const OPPONENT_TYPES = ["non_te", "pos_te", "neg_te"];
export const OPPONENT_LABELS = {
  non_te: "Non-TE", pos_te: "Pos-TE", neg_te: "Neg-TE", random: "practice", human: "Human",
  adaptive: "Adaptive",
};

// Every plain field the form edits, in groups. kind: text, textarea, integer, number, boolean,
// lines (a list, one entry per line); nullable: an empty box means null (the schema's "none");
// wide: the whole row of the form.
export const GROUPS = [
  {
    title: "Study",
    fields: [
      { path: "name", label: "Name (for you; participants see the title below)", kind: "text" },
      {
        path: "kind", label: "Kind of study", kind: "choice", default: "web",
        options: [["web", "Web: participants play online"], ["in_person_robot", "In person: a participant walks against a robot (the robot section below)"]],
      },
    ],
  },
  {
    title: "Blocks and timing",
    fields: [
      { path: "blocks.rounds", label: "Rounds per block", kind: "integer" },
      { path: "practice.rounds", label: "Practice rounds (0: none)", kind: "integer" },
      { path: "timing.turn_seconds", label: "Seconds per turn", kind: "number", step: "0.1" },
      { path: "timing.grace_seconds", label: "Grace for network delay (s)", kind: "number", step: "0.05" },
      { path: "timing.outcome_seconds", label: "Seconds the outcome stays on screen", kind: "number", step: "0.1" },
      { path: "timing.idle_rounds_before_pause", label: "Rounds with no input before play pauses", kind: "integer" },
    ],
  },
  {
    title: "Recruitment and completion",
    fields: [
      { path: "participation.id_parameter", label: "Recruitment id parameter of the link (empty: none — a lab study whose links carry no id; then anyone with the link enrols, once per browser)", kind: "text", nullable: true, wide: true },
      { path: "participation.id_required", label: "Refuse a link without it (a lab study: empty the parameter above instead)", kind: "boolean" },
      { path: "participation.session_parameter", label: "Session id parameter (a returner resumes only with the session id of their first visit; empty: only in the same browser)", kind: "text", nullable: true, wide: true },
      { path: "participation.abandon_after_minutes", label: "Abandoned after this many minutes without a request", kind: "number", step: "1" },
      { path: "participation.target_finished", label: "Close the study after this many finished participants (empty: no target)", kind: "integer", nullable: true },
      { path: "completion.code", label: "Completion code (from the recruitment platform)", kind: "text", nullable: true },
      { path: "completion.redirect_url", label: "Redirect at the end ({code} stands for the code; empty: none)", kind: "text", nullable: true, wide: true },
    ],
  },
  {
    title: "Analysis (the report's model)",
    fields: [
      { path: "analysis.formula", label: "GLMM formula, lme4's syntax (e.g. random slopes: (1 + opponent | participant_id))", kind: "text", wide: true },
    ],
  },
  {
    title: "Survey scale",
    fields: [
      { path: "survey.scale_min_label", label: "Label of 1", kind: "text" },
      { path: "survey.scale_max_label", label: "Label of 5", kind: "text" },
    ],
  },
  {
    title: "Demographics asked before the instructions",
    fields: [
      { path: "demographics.min_age", label: "Youngest age that may take part", kind: "integer" },
      { path: "demographics.max_age", label: "Oldest age", kind: "integer" },
      { path: "demographics.genders", label: "Gender options (one per line)", kind: "lines", rows: 5 },
    ],
  },
  {
    title: "Texts the participant reads (paragraphs separated by a blank line)",
    note: "These stand for the settings and are filled in for the participant: {rounds_per_block}, "
      + "{total_rounds}, {practice_rounds}, {opponents}, {turn_seconds}, {minutes} (the expected "
      + "duration), {min_age}.",
    fields: [
      { path: "texts.title", label: "Title", kind: "text" },
      { path: "texts.consent", label: "Information and consent", kind: "textarea", rows: 8 },
      { path: "texts.instructions", label: "Instructions", kind: "textarea", rows: 8 },
      { path: "texts.practice_done", label: "After the practice", kind: "textarea", rows: 2 },
      { path: "texts.block_start", label: "Before each new opponent", kind: "textarea", rows: 2 },
      { path: "texts.idle_prompt", label: "When play pauses for lack of input", kind: "textarea", rows: 2 },
      { path: "texts.opponent_success", label: "Opponent's reaction when it succeeded", kind: "text" },
      { path: "texts.opponent_failure", label: "Opponent's reaction when it failed", kind: "text" },
      { path: "texts.debrief", label: "Debrief", kind: "textarea", rows: 6 },
    ],
  },
  {
    title: "In-person robot sessions (kind: in person; rounds per block above are its trials)",
    note: "The region in metres, in the tracker's frame: its origin is the corner of the robot's "
      + "start line on column 0's side; the heading is the direction of its long axis. The grid is "
      + "the game's 11 x 5.",
    fields: [
      { path: "robot.region.width_m", label: "Region width (m)", kind: "number", step: "0.1" },
      { path: "robot.region.length_m", label: "Region length (m)", kind: "number", step: "0.1" },
      { path: "robot.region.frame", label: "Frame the positions come in", kind: "text" },
      { path: "robot.region.heading_deg", label: "Heading of the long axis (degrees)", kind: "number", step: "1" },
      { path: "robot.region.tolerance_m", label: "Tolerance outside the region (m)", kind: "number", step: "0.05" },
      {
        path: "robot.meet.rule", label: "A meet is judged by", kind: "choice", default: "same_column",
        options: [["same_column", "the same column at the finish line"], ["lateral_distance", "a lateral distance at most the threshold"]],
      },
      { path: "robot.meet.lateral_threshold_m", label: "Lateral threshold (m)", kind: "number", step: "0.05" },
      { path: "robot.pace_mps", label: "Robot pace (m/s)", kind: "number", step: "0.05" },
      { path: "robot.stream_hz", label: "Position stream rate (Hz)", kind: "number", step: "1" },
      { path: "robot.max_gap_seconds", label: "Longest tracker gap before a trial is marked (s)", kind: "number", step: "0.1" },
      { path: "robot.link_timeout_seconds", label: "Robot silent this long: trial interrupted (s)", kind: "number", step: "0.5" },
      { path: "robot.survey_after_each_block", label: "Survey after each policy", kind: "boolean" },
      { path: "robot.pause_between_blocks_minutes", label: "Pause between policies (minutes)", kind: "number", step: "1" },
    ],
  },
];

export function getPath(object, path) {
  return path.split(".").reduce((value, key) => (value == null ? undefined : value[key]), object);
}

// A copy of `object` with `value` at `path` (missing sections are made).
export function setPath(object, path, value) {
  const [key, ...rest] = path.split(".");
  const copy = { ...(object ?? {}) };
  copy[key] = rest.length ? setPath(copy[key], rest.join("."), value) : value;
  return copy;
}

// A form box's text as the value the protocol holds.
export function parseValue(field, text) {
  if (field.kind === "boolean") return Boolean(text);
  if (field.kind === "lines") return String(text).split("\n").map((l) => l.trim()).filter(Boolean);
  const blank = String(text).trim() === "";
  if (field.kind === "integer" || field.kind === "number") return blank ? null : Number(text);
  return blank && field.nullable ? null : String(text);
}

export function formatValue(field, value) {
  if (field.kind === "boolean") return Boolean(value);
  if (field.kind === "choice") return value ?? field.default;
  if (field.kind === "lines") return (value ?? []).join("\n");
  return value === null || value === undefined ? "" : String(value);
}

// The artefact choices of one opponent type: every shipped seed of it, then any other reference
// the draft names (a file path), each with whether the draft uses it.
export function artefactOptions(draft, type, shipped) {
  const chosen = getPath(draft, `opponents.${type}.artefacts`) ?? "shipped";
  const seeds = shipped.filter((o) => o.agent_type === type);
  const named = chosen === "shipped" ? seeds.map((o) => o.sha256) : chosen;
  const options = seeds.map((o) => ({ ref: o.sha256, seed: o, checked: named.includes(o.sha256) }));
  for (const ref of named) {
    if (!options.some((o) => o.ref === ref)) options.push({ ref, seed: null, checked: true });
  }
  return options;
}

// The draft with `type`'s artefacts set to the checked references: "shipped" when that is every
// shipped seed and nothing else (the default's own spelling), else the list.
export function chooseArtefacts(draft, type, options, checkedRefs) {
  const refs = options.map((o) => o.ref).filter((ref) => checkedRefs.includes(ref));
  const shippedRefs = options.filter((o) => o.seed).map((o) => o.ref);
  const everyShipped = shippedRefs.length > 0 && refs.length === shippedRefs.length
    && shippedRefs.every((ref) => refs.includes(ref));
  return setPath(draft, `opponents.${type}.artefacts`, everyShipped ? "shipped" : refs);
}

// The draft with the opponent types of its blocks set to the checked ones, in the usual order;
// an adaptive block (set in the JSON, docs/types.md) is kept.
export function chooseOpponentTypes(draft, checkedTypes) {
  const adaptive = (getPath(draft, "blocks.opponents") ?? []).includes("adaptive") ? ["adaptive"] : [];
  let next = setPath(draft, "blocks.opponents",
    [...OPPONENT_TYPES.filter((t) => checkedTypes.includes(t)), ...adaptive]);
  for (const type of checkedTypes) {
    if (getPath(next, `opponents.${type}`) === undefined) {
      next = setPath(next, `opponents.${type}`, { artefacts: "shipped" });
    }
  }
  return next;
}

export function surveyItems(draft) {
  return getPath(draft, "survey.items") ?? [];
}

function withItems(draft, items) {
  return setPath(draft, "survey.items", items);
}

// A new item with a key not used yet (the experimenter may rename it).
export function addItem(draft) {
  const items = surveyItems(draft);
  const keys = new Set(items.map((i) => i.key));
  let n = items.length + 1;
  while (keys.has(`item_${n}`)) n += 1;
  return withItems(draft, [...items, { key: `item_${n}`, text: "" }]);
}

export function removeItem(draft, index) {
  return withItems(draft, surveyItems(draft).filter((_, i) => i !== index));
}

// `index` moved by `step` (-1 up, +1 down); a move past either end leaves the items as they are.
export function moveItem(draft, index, step) {
  const items = [...surveyItems(draft)];
  const to = index + step;
  if (to < 0 || to >= items.length) return draft;
  [items[index], items[to]] = [items[to], items[index]];
  return withItems(draft, items);
}

export function editItem(draft, index, part, value) {
  return withItems(draft, surveyItems(draft).map((item, i) => (i === index ? { ...item, [part]: value } : item)));
}

// The server's problems grouped by where the form shows them: a field's path, or the nearest
// section the form has (opponents.pos_te.artefacts → its opponent row); "" for the rest.
export function problemsByPlace(problems, places) {
  const byPlace = new Map();
  for (const problem of problems) {
    const parts = problem.field.split(".");
    let place = "";
    for (let n = parts.length; n > 0; n -= 1) {
      const candidate = parts.slice(0, n).join(".");
      if (places.has(candidate)) {
        place = candidate;
        break;
      }
    }
    if (!byPlace.has(place)) byPlace.set(place, []);
    byPlace.get(place).push(place === problem.field || !problem.field ? problem.message
      : `${problem.field}: ${problem.message}`);
  }
  return byPlace;
}
