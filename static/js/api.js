// The only way the browser talks to the server: the JSON API under /api.

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
  }
}

// Answers that mean "the server is not there right now" (a restart, a proxy without upstream).
const UNAVAILABLE = new Set([502, 503, 504]);
const sleep = (ms) => new Promise((resolve) => { setTimeout(resolve, ms); });

// Every request but enrolment is safe to send again: the server treats a repeated move as the
// same move, and a repeated page answer as a conflict the caller resolves by reloading state.
// So a request that gets no answer is retried, unchanged, with backoff, for up to `retryMs`,
// and `onConnection(false)` / `onConnection(true)` tell the page it was lost and is back.
export class Api {
  constructor({
    base = "", token = null, fetchFn = (...a) => fetch(...a), retryMs = 120000,
    onConnection = () => {},
  } = {}) {
    this.base = base;
    this.token = token;
    this.fetchFn = fetchFn;
    this.retryMs = retryMs;
    this.onConnection = onConnection;
    this.lost = false;
  }

  setLost(lost) {
    if (lost !== this.lost) {
      this.lost = lost;
      this.onConnection(!lost);
    }
  }

  async request(method, path, body, { retry = true } = {}) {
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
      const unanswered = response === null || UNAVAILABLE.has(response.status);
      if (!unanswered || !retry || Date.now() > giveUp) break;
      this.setLost(true);
      await sleep(Math.min(250 * 2 ** attempt, 2000));
    }
    if (response === null) throw new ApiError(0, "The connection to the server was lost.");
    this.setLost(false);
    const text = await response.text();
    let data = null;
    try {
      data = text ? JSON.parse(text) : null;
    } catch {
      data = { detail: response.statusText };
    }
    if (!response.ok) throw new ApiError(response.status, data?.detail ?? response.statusText);
    return data;
  }

  study(code) { return this.request("GET", `/api/studies/${encodeURIComponent(code)}`); }
  enroll(code, urlParams) {
    // Not retried: a repeat would enrol the participant twice.
    return this.request("POST", `/api/studies/${encodeURIComponent(code)}/participants`, {
      consent: true,
      url_params: urlParams,
    }, { retry: false });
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
  resume() { return this.request("POST", "/api/game/resume"); }
  move(move) { return this.request("POST", "/api/game/moves", move); }
}
