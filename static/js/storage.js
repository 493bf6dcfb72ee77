// Where the participant's token lives, so a refresh or a new tab resumes the same session.

export class TokenStore {
  constructor(storage, study) {
    this.storage = storage;
    this.key = `corridor:token:${study}`;
  }
  get() {
    try { return this.storage.getItem(this.key); } catch { return null; }
  }
  set(token) {
    try { this.storage.setItem(this.key, token); } catch { /* private mode: no resume */ }
  }
  clear() {
    try { this.storage.removeItem(this.key); } catch { /* nothing stored */ }
  }
}
