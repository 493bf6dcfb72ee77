// The only way the browser talks to the server: the JSON API under /api.

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
  }
}

export class Api {
  constructor({ base = "", token = null, fetchFn = (...a) => fetch(...a) } = {}) {
    this.base = base;
    this.token = token;
    this.fetchFn = fetchFn;
  }

  async request(method, path, body) {
    const headers = { Accept: "application/json" };
    if (body !== undefined) headers["Content-Type"] = "application/json";
    if (this.token) headers.Authorization = `Bearer ${this.token}`;
    let response;
    try {
      response = await this.fetchFn(this.base + path, {
        method,
        headers,
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (error) {
      throw new ApiError(0, "The connection to the server was lost.");
    }
    const text = await response.text();
    const data = text ? JSON.parse(text) : null;
    if (!response.ok) throw new ApiError(response.status, data?.detail ?? response.statusText);
    return data;
  }

  study(code) { return this.request("GET", `/api/studies/${encodeURIComponent(code)}`); }
  enroll(code, urlParams) {
    return this.request("POST", `/api/studies/${encodeURIComponent(code)}/participants`, {
      consent: true,
      url_params: urlParams,
    });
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
