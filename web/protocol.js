// The wire protocol of the motionmanifold server (see README.md): JSON text messages both ways,
// binary little-endian frames from the server. Nothing here touches the DOM or three.js.

export const HEADER_BYTES = 8;
// [id, commanded speed, measured speed, GP variance, heading] precede the joints of a character.
export const CHARACTER_FIELDS = 5;

export function recordFloats(jointCount) {
  return CHARACTER_FIELDS + 3 * jointCount;
}

// Parses one binary frame. Float32Array reads in the platform's byte order, which is little-endian
// on every platform a browser runs on, matching the wire format; the records start at byte 8, so the
// view is aligned. Returns null for a buffer too short for its own header (a truncated frame).
export function parseFrame(buffer) {
  if (buffer.byteLength < HEADER_BYTES) return null;
  const header = new DataView(buffer, 0, HEADER_BYTES);
  const frame = header.getUint32(0, true);
  const count = header.getUint16(4, true);
  const jointCount = header.getUint16(6, true);
  const stride = recordFloats(jointCount);
  if (buffer.byteLength < HEADER_BYTES + 4 * stride * count) return null;
  const floats = new Float32Array(buffer, HEADER_BYTES, stride * count);
  const characters = [];
  for (let c = 0; c < count; c++) {
    const base = c * stride;
    characters.push({
      id: floats[base],
      commanded: finiteOrNull(floats[base + 1]),
      measured: finiteOrNull(floats[base + 2]),
      variance: finiteOrNull(floats[base + 3]),
      heading: floats[base + 4],
      // x, y, z of joint j at 3j: a view, not a copy, so it lives as long as this frame
      positions: floats.subarray(base + CHARACTER_FIELDS, base + stride),
    });
  }
  return { frame, jointCount, characters, bytes: buffer.byteLength };
}

function finiteOrNull(x) {
  return Number.isFinite(x) ? x : null;
}

// Client -> server messages. Turn and heading take degrees (a turn relative to the heading now,
// an absolute heading from the start direction; + is to the left, counter-clockwise from above)
// and an optional speed in m/s (left out: the speed commanded now); the hello's `turns` and `stops`
// say whether the run can follow them.
export const messages = {
  speed: (character, value) => ({ type: "speed", character, value }),
  target: (character, trial) => ({ type: "target", character, trial }),
  turn: (character, degrees, speed = null) => withSpeed({ type: "turn", character, degrees }, speed),
  heading: (character, degrees, speed = null) => withSpeed({ type: "heading", character, degrees }, speed),
  stop: (character) => ({ type: "stop", character }),
  pause: () => ({ type: "pause" }),
  resume: () => ({ type: "resume" }),
  reset: () => ({ type: "reset" }),
  add: () => ({ type: "add" }),
  remove: (character) => ({ type: "remove", character }),
};

function withSpeed(message, speed) {
  return speed === null || speed === undefined ? message : { ...message, speed };
}

export function socketUrl(loc = window.location) {
  return `${loc.protocol === "https:" ? "wss:" : "ws:"}//${loc.host}/ws`;
}

export function bvhUrl(session, character) {
  return `/api/sessions/${encodeURIComponent(session)}/characters/${character}.bvh`;
}

// A WebSocket that reconnects every `retryMs` after it closes, for as long as the page lives.
// Handlers: onOpen(), onClose(), onText(object), onBinary(ArrayBuffer).
export class Connection {
  constructor(url, handlers, retryMs = 2000) {
    this.url = url;
    this.handlers = handlers;
    this.retryMs = retryMs;
    this.ws = null;
    this.open();
  }

  open() {
    const ws = new WebSocket(this.url);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => this.handlers.onOpen();
    ws.onclose = () => {
      this.ws = null;
      this.handlers.onClose();
      setTimeout(() => this.open(), this.retryMs);
    };
    // A failed connection also fires close, which does the reporting and the retry.
    ws.onerror = () => {};
    ws.onmessage = (event) => {
      if (typeof event.data === "string") {
        let message;
        try {
          message = JSON.parse(event.data);
        } catch {
          console.warn("motionmanifold: server sent text that is not JSON:", event.data.slice(0, 200));
          return;
        }
        this.handlers.onText(message);
      } else {
        this.handlers.onBinary(event.data);
      }
    };
    this.ws = ws;
  }

  get connected() {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN;
  }

  // Returns false (and sends nothing) while disconnected.
  send(message) {
    if (!this.connected) return false;
    this.ws.send(JSON.stringify(message));
    return true;
  }
}

// Calls `send(value)` at most once every `intervalMs`; a value that arrives too soon is sent when
// the interval is over, and only the latest such value, so the final one always goes out.
export class Throttle {
  constructor(send, intervalMs) {
    this.sendNow = send;
    this.intervalMs = intervalMs;
    this.lastSent = -Infinity;
    this.timer = null;
    this.pending = undefined;
  }

  push(value) {
    this.pending = value;
    if (this.timer !== null) return;
    const wait = this.lastSent + this.intervalMs - performance.now();
    if (wait <= 0) {
      this.flush();
    } else {
      this.timer = setTimeout(() => this.flush(), wait);
    }
  }

  flush() {
    this.timer = null;
    this.lastSent = performance.now();
    const value = this.pending;
    this.pending = undefined;
    this.sendNow(value);
  }
}
