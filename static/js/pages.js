// The study's pages around the game: consent, demographics, instructions, survey, debrief,
// completion. Each renders into the page element and resolves with what the participant gave.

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

function submitted(root) {
  return new Promise((resolve) => {
    const form = root.querySelector("form");
    form.addEventListener("submit", (event) => {
      event.preventDefault();
      const button = form.querySelector("button[type=submit]");
      if (button) button.disabled = true;
      resolve(event.submitter?.value ?? "submit");
    });
  });
}

export async function consent(root, study) {
  show(root, `<h1>${escape(study.title)}</h1><h2>Information and consent</h2>
    ${paragraphs(study.consent)}
    <form class="actions">
      <button type="submit" value="agree" data-test="agree">I agree</button>
      <button type="submit" value="decline" class="secondary">I do not agree</button>
    </form>`);
  return (await submitted(root)) === "agree";
}

export function declined(root) {
  show(root, `<h2>Thank you</h2><p>You chose not to take part. Nothing was recorded.
    You may close this page.</p>`);
}

export async function demographics(root, texts, note) {
  const options = texts.genders.map((g) => `<option>${escape(g)}</option>`).join("");
  show(root, `<h2>About you</h2>
    <form class="fields">
      <label>Age <input name="age" type="number" inputmode="numeric" required
        min="${texts.min_age}" max="${texts.max_age}"></label>
      <label>Gender <select name="gender" required><option value="">Choose…</option>
        ${options}</select></label>
      <div class="actions"><button type="submit">Continue</button></div>
    </form>`, note);
  await submitted(root);
  const form = root.querySelector("form");
  return { age: Number(form.age.value), gender: form.gender.value };
}

export async function instructions(root, texts, note) {
  show(root, `<h2>How to play</h2>${paragraphs(texts.instructions)}
    <div class="legend"><span class="tile you">▲<small>You</small></span> blue, bottom
      <span class="tile opponent">▼<small>Opponent</small></span> purple, top</div>
    <form class="actions"><button type="submit">${texts.practice_rounds ? "Start the practice" : "Start"}</button></form>`, note);
  await submitted(root);
}

export async function survey(root, texts, block, blocks, note) {
  const scale = [1, 2, 3, 4, 5];
  const items = texts.items.map((item) => `
    <fieldset class="likert" data-item="${item.key}">
      <legend>${escape(item.text)}</legend>
      <div class="scale">
        <span class="end">${escape(texts.scale_min_label)}</span>
        ${scale.map((v) => `<label><input type="radio" name="${item.key}" value="${v}"
          required><span>${v}</span></label>`).join("")}
        <span class="end">${escape(texts.scale_max_label)}</span>
      </div>
    </fieldset>`).join("");
  show(root, `<h2>About opponent ${block} of ${blocks}</h2>
    <p>Please rate how much you agree with each statement about the opponent you just played.</p>
    <form>${items}<div class="actions"><button type="submit">Continue</button></div></form>`, note);
  await submitted(root);
  const form = root.querySelector("form");
  return Object.fromEntries(texts.items.map((i) => [i.key, Number(form[i.key].value)]));
}

// The participant code is shown here, where the debrief asks them to quote it to withdraw.
export async function debrief(root, texts, participantId, note) {
  show(root, `<h2>Debrief</h2>${paragraphs(texts.debrief)}
    <p>Your participant code is <strong data-test="debrief-code">${escape(participantId)}</strong>.</p>
    <form class="actions"><button type="submit">Finish</button></form>`, note);
  await submitted(root);
}

// The last page: the participant code, the completion code, and the redirect (to the
// recruitment platform) a few seconds later, so that the code is seen first. A preview goes
// nowhere: it says where a participant would go.
export const REDIRECT_SECONDS = 5;

export function complete(root, state) {
  const { code, redirect_url: url, preview } = state.completion ?? {};
  const redirect = url && !preview;
  show(root, `<h2>All done — thank you!</h2>
    <p>Your participant code is <strong>${escape(state.participant_id)}</strong>.</p>
    ${code ? `<p>Your completion code: <strong class="code" data-test="completion-code">${escape(code)}</strong></p>` : ""}
    ${redirect ? `<p>In a few seconds you go back to the recruitment site, which records that you
      finished. <a class="button" href="${escape(url)}" data-test="redirect">Go there now</a></p>` : ""}
    ${url && preview ? `<p class="note" data-test="preview-redirect">Preview: a participant would
      now go to <code>${escape(url)}</code>.</p>` : ""}
    ${redirect ? "" : "<p>You may close this page.</p>"}`);
  if (redirect) setTimeout(() => window.location.assign(url), REDIRECT_SECONDS * 1000);
}

export function message(root, title, text) {
  show(root, `<h2>${escape(title)}</h2><p>${escape(text)}</p>`);
}

// The server no longer knows this participant's token: withdrawn (or another study database).
export function ended(root) {
  show(root, `<h2 data-test="ended">Your participation has ended</h2>
    <p>Your participation in this study was withdrawn, and nothing more is recorded. If you did
    not ask for this, please contact the researchers.</p>
    <p>You may close this page.</p>`);
}

// The server refused to enrol the participant, and says why (`detail`).
export function refused(root, title, detail) {
  show(root, `<h2 data-test="refused">${escape(title)}</h2><p>${escape(sentence(detail))}</p>
    <p>You may close this page.</p>`);
}

// No usable answer from the server, even after retrying: resolves when the participant asks to
// try again (the caller then sends the same request again).
export async function unanswered(root, text) {
  show(root, `<h2 data-test="unanswered">The study server did not answer</h2>
    <p>${escape(text)} What you have done so far is kept; please try again in a moment.</p>
    <form class="actions"><button type="submit" data-test="try-again">Try again</button></form>`);
  await submitted(root);
}
