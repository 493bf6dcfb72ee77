// The study form: draws a draft protocol as fields, hands every edit back as a new draft, and
// shows the server's problems beside the fields they are about. What the fields mean and how a
// value goes into the draft is protocol.js's; this module only reads and writes the page.

import { escape } from "./pages.js";
import {
  GROUPS, OPPONENT_LABELS, OPPONENT_TYPES, addItem, artefactOptions, chooseArtefacts,
  chooseOpponentTypes, editItem, formatValue, getPath, moveItem, parseValue, problemsByPlace,
  removeItem, setPath, surveyItems,
} from "./protocol.js";

const FIELDS = new Map(GROUPS.flatMap((g) => g.fields).map((f) => [f.path, f]));
const percent = (x) => `${Math.round(100 * x)} %`;

// A field's problem slot; its id ties it to the field (aria-describedby, see showProblems).
const slotId = (place) => `problem-${place.replace(/[^\w-]/g, "_")}`;

function problemSlot(place) {
  return `<span class="problem" id="${slotId(place)}" data-problem="${escape(place)}" role="alert"></span>`;
}

function fieldMarkup(field, draft) {
  const value = formatValue(field, getPath(draft, field.path));
  const path = escape(field.path);
  let input;
  if (field.kind === "boolean") {
    input = `<input type="checkbox" data-path="${path}" ${value ? "checked" : ""}>`;
    return `<label class="field check" data-place="${path}">${input} ${escape(field.label)}
      ${problemSlot(field.path)}</label>`;
  }
  if (field.kind === "choice") {
    const options = field.options.map(([v, label]) => `<option value="${escape(v)}"
      ${v === value ? "selected" : ""}>${escape(label)}</option>`).join("");
    input = `<select data-path="${path}">${options}</select>`;
  } else if (field.kind === "textarea" || field.kind === "lines") {
    input = `<textarea data-path="${path}" rows="${field.rows ?? 4}">${escape(value)}</textarea>`;
  } else {
    const number = field.kind === "integer" || field.kind === "number";
    const step = field.kind === "integer" ? "1" : field.step ?? "any";
    input = `<input data-path="${path}" ${number ? `type="number" step="${step}"` : 'type="text"'}
      value="${escape(value)}">`;
  }
  const wide = field.wide || (field.kind === "textarea" && (field.rows ?? 4) > 2);
  return `<label class="field${wide ? " wide" : ""}" data-place="${path}">
    <span>${escape(field.label)}</span>${input}${problemSlot(field.path)}</label>`;
}

function seedLabel(option) {
  if (!option.seed) return `<code>${escape(option.ref)}</code>`;
  const s = option.seed;
  return `seed ${escape(s.seed)} <small class="muted">φ ${escape(s.phi)}, collaboration
    ${percent(s.success_collaboration)}, competition ${percent(s.success_competition)},
    <code title="${escape(s.sha256)}">${escape(s.sha256.slice(0, 8))}</code></small>`;
}

export class ProtocolForm {
  // onChange(draft): after every edit, with the new draft.
  constructor(root, { onChange }) {
    this.root = root;
    this.onChange = onChange;
    this.draft = {};
    this.shipped = [];
    this.options = {};
    root.addEventListener("input", (event) => this.edited(event.target));
    root.addEventListener("click", (event) => this.clicked(event.target.closest("button")));
  }

  show(draft, shipped = this.shipped) {
    this.draft = draft;
    this.shipped = shipped;
    const groups = GROUPS.map((group, n) => `<fieldset class="group">
        <legend>${escape(group.title)}</legend>
        ${group.note ? `<p class="muted hint">${escape(group.note)}</p>` : ""}
        ${group.fields.map((f) => fieldMarkup(f, draft)).join("")}
      </fieldset>${n === 1 ? this.opponentsMarkup() : ""}${n === 3 ? this.itemsMarkup() : ""}`);
    this.root.innerHTML = `${groups.join("")}
      <p class="problem general" data-problem="" role="alert"></p>`;
  }

  opponentsMarkup() {
    const used = getPath(this.draft, "blocks.opponents") ?? [];
    const rows = OPPONENT_TYPES.map((type) => {
      this.options[type] = artefactOptions(this.draft, type, this.shipped);
      const on = used.includes(type);
      const seeds = this.options[type].map((o) => `<label class="seed">
          <input type="checkbox" data-artefact-of="${type}" value="${escape(o.ref)}"
            ${o.checked ? "checked" : ""} ${on ? "" : "disabled"}> ${seedLabel(o)}</label>`).join("");
      return `<div class="opponent" data-place="opponents.${type}">
          <label class="check"><input type="checkbox" data-opponent-type="${type}" ${on ? "checked" : ""}>
            <strong>${OPPONENT_LABELS[type]}</strong> opponent: one block</label>
          <div class="seeds">${seeds}</div>${problemSlot(`opponents.${type}`)}</div>`;
    }).join("");
    return `<fieldset class="group" data-place="blocks.opponents">
        <legend>Opponents (block order counterbalanced; each participant gets one seed of each)</legend>
        ${rows}${problemSlot("blocks.opponents")}</fieldset>`;
  }

  itemsMarkup() {
    const items = surveyItems(this.draft).map((item, i) => `<li class="item">
        <label class="field" data-place="survey.items.${i}.key"><span>Key (a column of the data)</span>
          <input type="text" data-item-part="key" data-index="${i}" value="${escape(item.key)}">
          ${problemSlot(`survey.items.${i}.key`)}</label>
        <label class="field" data-place="survey.items.${i}.text"><span>Statement</span>
          <textarea data-item-part="text" data-index="${i}" rows="2">${escape(item.text)}</textarea>
          ${problemSlot(`survey.items.${i}.text`)}</label>
        <div class="item-actions">
          <button type="button" class="secondary" data-item-move="${i}" data-step="-1"
            aria-label="Move up" ${i === 0 ? "disabled" : ""}>↑</button>
          <button type="button" class="secondary" data-item-move="${i}" data-step="1"
            aria-label="Move down">↓</button>
          <button type="button" class="secondary" data-item-remove="${i}">Remove</button>
        </div></li>`).join("");
    return `<fieldset class="group" data-place="survey.items">
        <legend>Survey after each block (rated 1 to 5)</legend>
        <ol class="items">${items}</ol>${problemSlot("survey.items")}
        <button type="button" class="secondary" data-item-add>Add an item</button></fieldset>`;
  }

  edited(input) {
    let next = this.draft;
    if (input.dataset.path) {
      const field = FIELDS.get(input.dataset.path);
      const raw = field.kind === "boolean" ? input.checked : input.value;
      next = setPath(next, field.path, parseValue(field, raw));
    } else if (input.dataset.opponentType) {
      const checked = [...this.root.querySelectorAll("[data-opponent-type]:checked")]
        .map((box) => box.dataset.opponentType);
      next = chooseOpponentTypes(next, checked);
      for (const box of this.root.querySelectorAll(`[data-artefact-of=${input.dataset.opponentType}]`)) {
        box.disabled = !input.checked;
      }
    } else if (input.dataset.artefactOf) {
      const type = input.dataset.artefactOf;
      const checked = [...this.root.querySelectorAll(`[data-artefact-of=${type}]:checked`)]
        .map((box) => box.value);
      next = chooseArtefacts(next, type, this.options[type], checked);
    } else if (input.dataset.itemPart) {
      next = editItem(next, Number(input.dataset.index), input.dataset.itemPart, input.value);
    } else {
      return;
    }
    this.draft = next;
    this.onChange(next);
  }

  clicked(button) {
    if (!button || !this.root.contains(button)) return;
    let next = null;
    if (button.dataset.itemAdd !== undefined) next = addItem(this.draft);
    if (button.dataset.itemRemove !== undefined) next = removeItem(this.draft, Number(button.dataset.itemRemove));
    if (button.dataset.itemMove !== undefined) {
      next = moveItem(this.draft, Number(button.dataset.itemMove), Number(button.dataset.step));
    }
    if (next === null) return;
    this.show(next);
    this.onChange(next);
    if (button.dataset.itemAdd !== undefined) this.root.querySelector(".items li:last-child input")?.focus();
  }

  // problems and warnings: [{field, message}] from the server; each shown at its field or
  // nearest section. A problem stops the study being made; a warning (a text's number that the
  // settings contradict) is for the experimenter to judge.
  showProblems(problems, warnings = []) {
    const slots = new Map([...this.root.querySelectorAll("[data-problem]")]
      .map((slot) => [slot.dataset.problem, slot]));
    const places = new Set([...slots.keys()].filter(Boolean));
    const byPlace = problemsByPlace(problems, places);
    const warnedAt = problemsByPlace(warnings, places);
    for (const [place, slot] of slots) {
      const messages = byPlace.get(place) ?? [];
      const warned = (warnedAt.get(place) ?? []).map((m) => `Check: ${m}`);
      slot.textContent = [...messages, ...warned].join(" ");
      const box = slot.closest("[data-place]");
      box?.classList.toggle("invalid", messages.length > 0);
      box?.classList.toggle("warned", messages.length === 0 && warned.length > 0);
      // The field's own inputs (not a nested place's) are marked and described by the slot.
      for (const input of box?.querySelectorAll("input, textarea, select") ?? []) {
        if (input.closest("[data-place]") !== box) continue;
        if (messages.length || warned.length) input.setAttribute("aria-describedby", slot.id);
        else input.removeAttribute("aria-describedby");
        if (messages.length) input.setAttribute("aria-invalid", "true");
        else input.removeAttribute("aria-invalid");
      }
    }
  }
}
