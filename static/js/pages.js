// The study's pages around the game: consent, demographics, instructions, survey, debrief,
// completion. Each renders into the page element and resolves with what the participant gave.
// The page's own words come from the study language's catalogue (i18n.js); the protocol's texts
// are shown as the experimenter wrote them.

import { t, tHtml } from "./i18n.js";

function paragraphs(text) {
  return text
    .split(/\n\s*\n/)
    .map((p) => `<p>${escape(p)}</p>`)
    .join("");
}

export function escape(text) {
  return String(text).replace(/[&<>"']/g, (c) =>
    ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

// A server's message ("too many moves: at most 600 in 60 s") as a sentence for the page.
export function sentence(text) {
  const s = String(text).trim();
  return s.charAt(0).toUpperCase() + s.slice(1) + (/[.!?]$/.test(s) ? "" : ".");
}

// `note`: why the page is shown again (the server refused the last answer), above the page.
function show(root, html, note = null) {
  root.hidden = false;
  root.innerHTML = (note ? `<p class="note" role="alert" data-test="note">${escape(note)}</p>` : "")
    + html;
  const first = root.querySelector("input, select, button");
  if (first) first.focus();
}

// `check(form)`: the fields to correct, [[field, message]], empty when the answer may go; each
// is marked (aria-invalid) and its message tied to it (aria-describedby), the first focused.
function submitted(root, check = () => []) {
  return new Promise((resolve) => {
    const form = root.querySelector("form");
    form.addEventListener("submit", (event) => {
      event.preventDefault();
      if (!fieldsValid(form, check(form))) return;
      const button = form.querySelector("button[type=submit]");
      if (button) button.disabled = true;
      resolve(event.submitter?.value ?? "submit");
    });
  });
}

function fieldsValid(form, problems) {
  for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
  for (const slot of form.querySelectorAll(".field-error")) slot.textContent = "";
  for (const [field, text] of problems) {
    const inputs = field instanceof RadioNodeList ? [...field] : [field];
    const slot = form.querySelector(`#${inputs[0].getAttribute("aria-describedby")}`);
    slot.textContent = text;
    for (const input of inputs) input.setAttribute("aria-invalid", "true");
  }
  const first = problems[0]?.[0];
  if (first) (first instanceof RadioNodeList ? first[0] : first).focus();
  return problems.length === 0;
}

export async function consent(root, study) {
  show(root, `<h1>${escape(study.title)}</h1><h2>${t("consent.heading")}</h2>
    ${paragraphs(study.consent)}
    <form class="actions">
      <button type="submit" value="agree" data-test="agree">${t("consent.agree")}</button>
      <button type="submit" value="decline" class="secondary">${t("consent.decline")}</button>
    </form>`);
  return (await submitted(root)) === "agree";
}

export function declined(root) {
  show(root, `<h2>${t("declined.heading")}</h2><p>${t("declined.text")} ${t("page.close")}</p>`);
}

export async function demographics(root, texts, note) {
  const options = texts.genders.map((g) => `<option>${escape(g)}</option>`).join("");
  show(root, `<h2>${t("demographics.heading")}</h2>
    <form class="fields" novalidate>
      <label>${t("demographics.age")} <input name="age" type="number" inputmode="numeric" required
        min="${texts.min_age}" max="${texts.max_age}" aria-describedby="age-error">
        <span class="field-error" id="age-error"></span></label>
      <label>${t("demographics.gender")} <select name="gender" required aria-describedby="gender-error">
        <option value="">${t("demographics.choose")}</option>
        ${options}</select><span class="field-error" id="gender-error"></span></label>
      <div class="actions"><button type="submit">${t("page.continue")}</button></div>
    </form>`, note);
  await submitted(root, (form) => {
    const age = Number(form.age.value);
    const ageOk = form.age.value.trim() !== "" && Number.isInteger(age)
      && age >= texts.min_age && age <= texts.max_age;
    return [
      ...(ageOk ? [] : [[form.age, t("demographics.age_error", { min: texts.min_age, max: texts.max_age })]]),
      ...(form.gender.value ? [] : [[form.gender, t("demographics.gender_error")]]),
    ];
  });
  const form = root.querySelector("form");
  return { age: Number(form.age.value), gender: form.gender.value };
}

export async function instructions(root, texts, note) {
  show(root, `<h2>${t("instructions.heading")}</h2>${paragraphs(texts.instructions)}
    <div class="legend"><span class="tile you">▲<small>${t("game.you")}</small></span> ${t("instructions.you")}
      <span class="tile opponent">▼<small>${t("game.opponent")}</small></span> ${t("instructions.opponent")}</div>
    <form class="actions"><button type="submit">${texts.practice_rounds ? t("instructions.start_practice") : t("instructions.start")}</button></form>`, note);
  await submitted(root);
}

export async function survey(root, texts, block, blocks, note) {
  const scale = [1, 2, 3, 4, 5];
  // The ends' words are said with 1 and 5 too (a screen reader reads a radio's own label).
  const ends = { 1: texts.scale_min_label, 5: texts.scale_max_label };
  const items = texts.items.map((item) => `
    <fieldset class="likert" data-item="${item.key}">
      <legend>${escape(item.text)}</legend>
      <div class="scale">
        <span class="end" aria-hidden="true">${escape(texts.scale_min_label)}</span>
        ${scale.map((v) => `<label><input type="radio" name="${item.key}" value="${v}"
          required aria-describedby="${item.key}-error"><span>${v}${ends[v] ? `<span
          class="visually-hidden"> (${escape(ends[v])})</span>` : ""}</span></label>`).join("")}
        <span class="end" aria-hidden="true">${escape(texts.scale_max_label)}</span>
      </div>
      <span class="field-error" id="${item.key}-error"></span>
    </fieldset>`).join("");
  show(root, `<h2>${t("survey.heading", { block, blocks })}</h2>
    <p>${t("survey.intro")}</p>
    <form novalidate>${items}<div class="actions"><button type="submit">${t("page.continue")}</button></div></form>`, note);
  await submitted(root, (form) => texts.items.filter((i) => !form[i.key].value)
    .map((i) => [form[i.key], t("survey.error")]));
  const form = root.querySelector("form");
  return Object.fromEntries(texts.items.map((i) => [i.key, Number(form[i.key].value)]));
}

// The participant code is shown here, where the debrief asks them to quote it to withdraw.
export async function debrief(root, texts, participantId, note) {
  show(root, `<h2>${t("debrief.heading")}</h2>${paragraphs(texts.debrief)}
    <p>${tHtml("code.participant", { code: `<strong data-test="debrief-code">${escape(participantId)}</strong>` })}</p>
    <form class="actions"><button type="submit">${t("debrief.finish")}</button></form>`, note);
  await submitted(root);
}

// The last page: the participant code, the completion code, and the redirect (to the
// recruitment platform) a few seconds later, so that the code is seen first. A preview goes
// nowhere: it says where a participant would go.
export const REDIRECT_SECONDS = 5;

export function complete(root, state) {
  const { code, redirect_url: url, preview } = state.completion ?? {};
  const redirect = url && !preview;
  show(root, `<h2>${t("complete.heading")}</h2>
    <p>${tHtml("code.participant", { code: `<strong>${escape(state.participant_id)}</strong>` })}</p>
    ${code ? `<p>${tHtml("complete.code", { code: `<strong class="code" data-test="completion-code">${escape(code)}</strong>` })}</p>` : ""}
    ${redirect ? `<p>${t("complete.redirect")}
      <a class="button" href="${escape(url)}" data-test="redirect">${t("complete.go")}</a></p>` : ""}
    ${url && preview ? `<p class="note" data-test="preview-redirect">${tHtml("complete.preview",
      { url: `<code>${escape(url)}</code>` })}</p>` : ""}
    ${redirect ? "" : `<p>${t("page.close")}</p>`}`);
  if (redirect) setTimeout(() => window.location.assign(url), REDIRECT_SECONDS * 1000);
}

export function message(root, title, text) {
  show(root, `<h2>${escape(title)}</h2><p>${escape(text)}</p>`);
}

// The server no longer knows this participant's token: withdrawn (or another study database).
export function ended(root) {
  show(root, `<h2 data-test="ended">${t("ended.heading")}</h2>
    <p>${t("ended.text")}</p>
    <p>${t("page.close")}</p>`);
}

// The server refused to enrol the participant, and says why (`detail`).
export function refused(root, title, detail) {
  show(root, `<h2 data-test="refused">${escape(title)}</h2><p>${escape(sentence(detail))}</p>
    <p>${t("page.close")}</p>`);
}

// No usable answer from the server, even after retrying: resolves when the participant asks to
// try again (the caller then sends the same request again).
export async function unanswered(root, text) {
  show(root, `<h2 data-test="unanswered">${t("unanswered.heading")}</h2>
    <p>${tHtml("unanswered.text", { problem: escape(text) })}</p>
    <form class="actions"><button type="submit" data-test="try-again">${t("unanswered.retry")}</button></form>`);
  await submitted(root);
}
