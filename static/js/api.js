// The only way the browser talks to the server: the JSON API under /api.

// `transient`: the request got no usable answer even after the retries (no answer, or one of the
// statuses retried); sent again later, it may well succeed.
export class ApiError extends Error {
  constructor(status, detail, transient = false) {
    super(detail);
    this.status = status;
    this.transient = transient;
  }
}

// Answers that mean "ask again in a moment": too many requests, a server error, or the server
// not there right now (a restart, a proxy without upstream). Status 0 stands for no answer.
const RETRIED = new Set([429, 500, 502, 503, 504]);
// An enrolment refused for too many enrolments from one address is not retried: it lasts.
const RETRIED_ENROLMENT = new Set([500, 502, 503, 504]);
const sleep = (ms) => new Promise((resolve) => { setTimeout(resolve, ms); });

// A fresh id for one consent click, sent unchanged with every retry of that enrolment so that
// the server enrols once. crypto.randomUUID exists only on HTTPS pages; getRandomValues always.
export function newRequestId() {
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

// Every request is safe to send again: the server treats a repeated move as the same move, a
// repeated enrolment (same request id) as the same enrolment, and a repeated page answer as a
// conflict the caller resolves by reloading state. So a request that gets no answer, or one of
// RETRIED, is sent again, unchanged, with backoff, for up to `retryMs`; `onWaiting(status)`
// tells the page why it waits (0: no answer), and `onWaiting(null)` that the server answered.
export class Api {
  constructor({
    base = "", token = null, fetchFn = (...a) => fetch(...a), retryMs = 120000,
    onWaiting = () => {},
  } = {}) {
    this.base = base;
    this.token = token;
    this.fetchFn = fetchFn;
    this.retryMs = retryMs;
    this.onWaiting = onWaiting;
    this.waiting = null;
  }

  setWaiting(status) {
    if (status !== this.waiting) {
      this.waiting = status;
      this.onWaiting(status);
    }
  }

  async request(method, path, body, { retried = RETRIED } = {}) {
    const headers = { Accept: "application/json" };
    if (body !== undefined) headers["Content-Type"] = "application/json";
    if (this.token) headers.Authorization = `Bearer ${this.token}`;
    const init = { method, headers, body: body === undefined ? undefined : JSON.stringify(body) };
    const giveUp = Date.now() + this.retryMs;
    let response = null;
    for (let attempt = 0; ; attempt += 1) {
      try {
        response = await this.fetchFn(this.base + path, init);
      } catch (error) {
        response = null;
      }
      const status = response === null ? 0 : response.status;
      if ((status !== 0 && !retried.has(status)) || Date.now() > giveUp) break;
      this.setWaiting(status);
      await sleep(Math.min(250 * 2 ** attempt, 2000));
    }
    this.setWaiting(null);
    if (response === null) throw new ApiError(0, "The connection to the server was lost.", true);
    const text = await response.text();
    let data = null;
    try {
      data = text ? JSON.parse(text) : null;
    } catch {
      data = { detail: response.statusText };
    }
    if (!response.ok) {
      const { status } = response;
      throw new ApiError(status, data?.detail ?? response.statusText, retried.has(status));
    }
    return data;
  }

  study(code) { return this.request("GET", `/api/studies/${encodeURIComponent(code)}`); }
  arrive(code, urlParams) {
    return this.request("POST", `/api/studies/${encodeURIComponent(code)}/arrivals`,
      { url_params: urlParams });
  }
  enroll(code, urlParams, requestId) {
    return this.request("POST", `/api/studies/${encodeURIComponent(code)}/participants`, {
      consent: true,
      url_params: urlParams,
      request_id: requestId,
    }, { retried: RETRIED_ENROLMENT });
  }
  state() { return this.request("GET", "/api/participant"); }
  demographics(age, gender) {
    return this.request("POST", "/api/participant/demographics", { age, gender });
  }
  instructions() { return this.request("POST", "/api/participant/instructions"); }
  survey(block, responses) {
    return this.request("POST", "/api/participant/survey", { block, responses });
  }
  debrief() { return this.request("POST", "/api/participant/debrief"); }
  game() { return this.request("GET", "/api/game"); }
  start() { return this.request("POST", "/api/game/start"); }
  leave() { return this.request("POST", "/api/game/leave"); }
  // Held by the server up to `seconds` while the participant waits in a human block's lobby.
  waitInLobby(seconds) { return this.request("GET", `/api/game/lobby?wait=${seconds}`); }
  resume() { return this.request("POST", "/api/game/resume"); }
  move(move) { return this.request("POST", "/api/game/moves", move); }
}
