// The WebSocket to the server, reconnecting when it closes; one request at a time.

import { $, zp } from "./page.js";

export const socket = {
  ws: null, nextId: 1, handlers: new Map(), pending: null, retry: 250,
  onOpen: () => {},  // set by the page: reload what the server serves
  beforeRequest: (message) => {},  // set by the play view: an engine move under way is given up
  connect() {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`;
    const ws = new WebSocket(url);
    this.ws = ws;
    setConnection("connecting");
    ws.onopen = () => {
      this.retry = 250;
      zp.connects += 1;
      this.onOpen();
    };
    ws.onmessage = (event) => {
      const message = JSON.parse(event.data);
      const handler = this.handlers.get(message.id);
      if (!handler) return;
      // the server's one line while the request waits for a search slot, until its next message
      showQueued(message.type === "queued" ? message.message : null);
      if (message.type !== "queued") handler(message);
    };
    ws.onclose = () => {
      if (this.ws !== ws) return;
      setConnection("closed");
      setTimeout(() => this.connect(), this.retry);
      this.retry = Math.min(this.retry * 2, 2000);
    };
  },
  // One request at a time per page (the server runs one search per connection).
  request(message, handler) {
    const id = this.nextId++;
    showQueued(null);
    this.beforeRequest(message);
    this.handlers.clear();
    this.handlers.set(id, handler);
    this.pending = { ...message, id };
    this.sendPending();
    return id;
  },
  sendPending() {
    if (this.pending && this.ws && this.ws.readyState === WebSocket.OPEN) {
      this.ws.send(JSON.stringify(this.pending));
    }
  },
  done(id) {
    if (this.pending && this.pending.id === id) this.pending = null;
  },
  stop() {
    this.pending = null;
    this.handlers.clear();
    showQueued(null);
    if (this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify({ type: "stop" }));
  },
};

function showQueued(text) {
  const el = $("queued");
  el.hidden = text === null;
  el.textContent = text ?? "";
}

export function setConnection(state) {
  const el = $("connection");
  el.dataset.state = state;
  el.textContent = { open: "connected", closed: "reconnecting…", connecting: "connecting…" }[state];
}
