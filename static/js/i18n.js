// The page's own words (buttons, labels, headings, the timer, what the live region says) in
// the study's language: the protocol's `language`, sent with the public study answer. The
// protocol's texts (consent, instructions, survey items, …) are the experimenter's, in that
// language already. Each catalogue is i18n/<language>.js; tests/test_i18n.py checks that every
// language has exactly the keys of English and the same {placeholders}.

import de from "./i18n/de.js";
import en from "./i18n/en.js";

export const CATALOGUES = { en, de };
let messages = en;

// Uses `language`'s words from now on (English when it is not shipped) and says so in
// <html lang>; the page's static words (data-i18n) are replaced.
export function setLanguage(language) {
  const chosen = Object.hasOwn(CATALOGUES, language) ? language : "en";
  messages = CATALOGUES[chosen];
  document.documentElement.lang = chosen;
  translate(document);
  return chosen;
}

const fill = (text, vars) => text.replace(/\{(\w+)\}/g, (m, name) =>
  (Object.hasOwn(vars, name) ? String(vars[name]) : m));

// The words for `key`, with {name} placeholders filled from `vars`.
export function t(key, vars = {}) {
  return fill(messages[key] ?? en[key] ?? key, vars);
}

// The same for a count: `key.one` for 1, `key.other` otherwise (English's and German's rule),
// with {n} the count.
export function tn(key, n, vars = {}) {
  return t(`${key}.${n === 1 ? "one" : "other"}`, { n, ...vars });
}

const escapeHtml = (text) => String(text).replace(/[&<>"']/g, (c) =>
  ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);

// As markup: the words escaped, the placeholders filled with `html` (markup the caller built,
// its own values escaped).
export function tHtml(key, html = {}) {
  return fill(escapeHtml(messages[key] ?? en[key] ?? key), html);
}

// Elements with data-i18n="key" get the words as their text; data-i18n-label="key" as their
// aria-label.
export function translate(root) {
  for (const el of root.querySelectorAll("[data-i18n]")) el.textContent = t(el.dataset.i18n);
  for (const el of root.querySelectorAll("[data-i18n-label]")) {
    el.setAttribute("aria-label", t(el.dataset.i18nLabel));
  }
}
