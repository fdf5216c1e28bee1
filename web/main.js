// The motionmanifold page: connects to the server, draws the most recent frame on every animation
// frame, and turns the controls into commands for the selected character.

import { Connection, Throttle, bvhUrl, messages, parseFrame, socketUrl } from "./protocol.js";
import { SpeedHistory, SpeedPlot } from "./plot.js";
import { View, colourOf } from "./scene.js";

const KEY_STEP = 0.05; // m/s per ArrowUp / ArrowDown
const KEY_TURN = 45; // degrees per ArrowLeft / ArrowRight
const BUTTON_TURN = 90; // degrees per turn button
const PROTOCOL_VERSION = 2;
const SPEED_INTERVAL_MS = 50; // at most 20 speed commands a second: the server allows about 30
const STATUS_MS = 4000; // how long a message stays in the status line
const RATE_WINDOW_MS = 2000; // the received frame rate is measured over this long

const $ = (id) => document.getElementById(id);
const ui = {
  status: $("status"),
  commanded: $("commanded"),
  measured: $("measured"),
  variance: $("variance"),
  following: $("following"),
  heading: $("heading"),
  headingGoal: $("heading-goal"),
  fps: $("fps"),
  bytes: $("bytes"),
  slider: $("speed-slider"),
  speedValue: $("speed-value"),
  trials: $("trials"),
  release: $("release"),
  steer: $("steer"),
  turnLeft: $("turn-left"),
  turnRight: $("turn-right"),
  stop: $("stop"),
  headingForm: $("heading-form"),
  headingInput: $("heading-input"),
  headingGo: $("heading-go"),
  steerHint: $("steer-hint"),
  pause: $("pause"),
  reset: $("reset"),
  add: $("add"),
  remove: $("remove"),
  save: $("save"),
  characters: $("characters"),
};

// What tests read: see README.md.
window.mm = {
  frames: 0,
  characters: 0,
  selected: null,
  last: { measured: null, commanded: null, variance: null, heading: null },
  connected: false,
};
const NO_RECORD = { measured: null, commanded: null, variance: null, heading: null };

const state = {
  hello: null,
  paused: false,
  selected: null,
  following: new Map(), // id -> what it follows, from the latest state message
  goals: new Map(), // id -> its commanded heading (degrees) or null, from the latest state message
  frame: null, // the most recent binary frame, parsed
  fresh: false, // a frame arrived since the last render
  histories: new Map(), // id -> SpeedHistory
  arrivals: [], // receipt times (ms) of the frames of the last RATE_WINDOW_MS
  firstArrival: Infinity, // receipt time of the connection's first frame
  listKey: "", // what the character list shows, to rebuild it only when that changes
};

// three.js needs WebGL 2; without it the panel and the controls still work, with no 3D view
// (tried on a spare canvas: a second getContext on the view's own would ignore three's options).
const view = document.createElement("canvas").getContext("webgl2") ? new View($("view")) : null;
const plot = new SpeedPlot($("plot"));
const connection = new Connection(socketUrl(), {
  onOpen() {
    window.mm.connected = true;
    showConnection();
  },
  onClose() {
    window.mm.connected = false;
    state.hello = null;
    showConnection();
    enableControls();
  },
  onText: handleMessage,
  onBinary: handleFrame,
});

// ---- status line -------------------------------------------------------------------------

let statusTimer = null;

function showConnection() {
  if (statusTimer !== null) return; // a message is showing; it falls back to this when it ends
  ui.status.className = window.mm.connected ? "connected" : "";
  ui.status.textContent = window.mm.connected ? "connected" : "disconnected, retrying…";
}

function showMessage(text, isError = false) {
  clearTimeout(statusTimer);
  ui.status.className = isError ? "error" : "";
  ui.status.textContent = text;
  statusTimer = setTimeout(() => {
    statusTimer = null;
    showConnection();
  }, STATUS_MS);
}

// ---- messages from the server ----------------------------------------------------------------

function handleMessage(message) {
  switch (message.type) {
    case "hello":
      handleHello(message);
      break;
    case "state":
      state.paused = Boolean(message.paused);
      ui.pause.textContent = state.paused ? "Resume" : "Pause";
      state.following = new Map((message.characters ?? []).map((c) => [c.id, c.following ?? "—"]));
      state.goals = new Map((message.characters ?? []).map((c) => [c.id, c.heading ?? null]));
      updateGoal();
      refreshCharacterList(state.following.keys());
      enableControls();
      break;
    case "error":
      console.warn("motionmanifold server:", message.message);
      showMessage(message.message ?? "error", true);
      break;
    default:
      console.warn("motionmanifold: unknown message from the server:", message);
  }
}

function handleHello(hello) {
  if (hello.version !== PROTOCOL_VERSION) {
    console.warn(`motionmanifold: protocol version ${hello.version}, this page speaks ${PROTOCOL_VERSION}`);
  }
  state.hello = hello;
  state.frame = null;
  state.firstArrival = Infinity;
  state.histories.clear();
  state.following.clear();
  state.goals.clear();
  updateGoal();
  // Turning and stopping are offered only where the run's trials turn / stop.
  const turns = hello.turns === true;
  const stops = hello.stops === true;
  ui.steer.hidden = !(turns || stops);
  for (const element of [ui.turnLeft, ui.turnRight, ui.headingForm, ui.steerHint]) element.hidden = !turns;
  ui.stop.hidden = !stops;
  view?.setSkeleton(hello.joint_names, hello.parents);

  const [lo, hi] = hello.speed_range;
  ui.slider.min = lo;
  ui.slider.max = hi;
  ui.slider.step = 0.01;
  setSlider((lo + hi) / 2);
  plot.setRange(lo, hi);

  ui.trials.replaceChildren(
    ...hello.trials.map((trial) => {
      const button = document.createElement("button");
      button.dataset.trial = trial.name;
      button.textContent = `${trial.name} · ${trial.speed.toFixed(2)} m/s`;
      button.title = `Walk like trial ${trial.name}`;
      return button;
    }),
  );
  enableControls();
}

function handleFrame(buffer) {
  if (!state.hello) return; // a frame is meaningless without the hello's skeleton
  const frame = parseFrame(buffer);
  if (frame === null) {
    console.warn(`motionmanifold: dropped a truncated frame of ${buffer.byteLength} bytes`);
    return;
  }
  const now = performance.now();
  state.frame = frame;
  state.fresh = true;
  if (state.firstArrival === Infinity) state.firstArrival = now;
  state.arrivals.push(now); // render() drops the old ones

  const ids = new Set();
  for (const c of frame.characters) {
    ids.add(c.id);
    if (!state.histories.has(c.id)) state.histories.set(c.id, new SpeedHistory());
    state.histories.get(c.id).push(now / 1000, c.measured, c.commanded);
  }
  for (const id of state.histories.keys()) if (!ids.has(id)) state.histories.delete(id);
  view?.update(frame, state.hello.fps);
  refreshCharacterList(ids);

  const mm = window.mm;
  mm.frames++;
  mm.characters = frame.characters.length;
  const selected = frame.characters.find((c) => c.id === state.selected);
  if (selected) {
    mm.last = {
      measured: selected.measured,
      commanded: selected.commanded,
      variance: selected.variance,
      heading: selected.heading,
    };
  }
}

// ---- the character list and the selection ----------------------------------------------------

// Frames say which characters exist; state messages say what they follow. Either may come first
// after a change, so the list is rebuilt from whichever arrived, and only when it would differ.
function refreshCharacterList(idsIterable) {
  const ids = [...idsIterable].sort((a, b) => a - b);
  if (!ids.includes(state.selected)) select(ids.length > 0 ? ids[0] : null);
  const key = JSON.stringify([ids, state.selected, ids.map((id) => state.following.get(id))]);
  if (key === state.listKey) return;
  state.listKey = key;
  ui.characters.replaceChildren(
    ...ids.map((id) => {
      const button = document.createElement("button");
      button.dataset.id = id;
      button.classList.toggle("selected", id === state.selected);
      button.setAttribute("aria-pressed", String(id === state.selected));
      const swatch = document.createElement("span");
      swatch.className = "swatch";
      swatch.style.background = colourOf(id);
      const following = state.following.get(id);
      button.append(swatch, following ? `#${id} · ${following}` : `#${id}`);
      return button;
    }),
  );
  ui.following.textContent = state.following.get(state.selected) ?? "—";
  const atCap = state.hello && ids.length >= state.hello.characters_max;
  ui.add.title = atCap ? `At most ${state.hello.characters_max} characters` : "Add a character";
}

function select(id) {
  state.selected = id;
  window.mm.selected = id;
  window.mm.last = { ...NO_RECORD };
  const colour = id === null ? null : colourOf(id);
  plot.colour = colour ?? "#e0e0e0";
  document.documentElement.style.setProperty("--plot-colour", colour ?? "#e0e0e0");
  // Show the new character's own speed on the slider, so that a nudge starts from there.
  const record = state.frame?.characters.find((c) => c.id === id);
  const speed = record?.commanded ?? record?.measured;
  if (speed != null && state.hello) setSlider(speed);
  state.listKey = ""; // the highlight moved
  updateGoal();
  enableControls();
}

ui.characters.addEventListener("click", (event) => {
  const button = event.target.closest("button[data-id]");
  if (!button) return;
  select(Number(button.dataset.id));
  refreshCharacterList(state.frame ? state.frame.characters.map((c) => c.id) : state.following.keys());
});

// ---- controls --------------------------------------------------------------------------------

function enableControls() {
  const live = window.mm.connected && state.hello !== null;
  const hasTarget = live && state.selected !== null;
  ui.slider.disabled = !hasTarget;
  const steering = [ui.turnLeft, ui.turnRight, ui.stop, ui.headingInput, ui.headingGo];
  for (const button of [ui.release, ui.save, ui.remove, ...steering, ...ui.trials.children]) {
    button.disabled = !hasTarget;
  }
  for (const button of [ui.pause, ui.reset, ui.add]) button.disabled = !live;
}

function send(message) {
  const sent = connection.send(message);
  if (!sent) showMessage("not connected", true);
  return sent;
}

function clampSpeed(v) {
  const [lo, hi] = state.hello.speed_range;
  return Math.min(hi, Math.max(lo, v));
}

function setSlider(v) {
  // Round to the slider's step so that the label, the slider and the command agree.
  ui.slider.value = Math.round(clampSpeed(v) * 100) / 100;
  ui.speedValue.textContent = Number(ui.slider.value).toFixed(2);
}

const speedCommands = new Throttle(({ character, value }) => send(messages.speed(character, value)), SPEED_INTERVAL_MS);

function commandSpeed() {
  if (state.selected === null) return;
  speedCommands.push({ character: state.selected, value: Number(ui.slider.value) });
}

ui.slider.addEventListener("input", () => {
  ui.speedValue.textContent = Number(ui.slider.value).toFixed(2);
  commandSpeed();
});

// A turn or heading keeps the speed commanded now; a character that stopped has none (0 m/s), so
// it walks on at the slider's speed.
function steerSpeed() {
  const record = state.frame?.characters.find((c) => c.id === state.selected);
  return record?.commanded === 0 ? Number(ui.slider.value) : null;
}

function turn(degrees) {
  if (state.selected !== null && state.hello?.turns) send(messages.turn(state.selected, degrees, steerSpeed()));
}

window.addEventListener("keydown", (event) => {
  const speedKey = event.key === "ArrowUp" || event.key === "ArrowDown";
  const turnKey = event.key === "ArrowLeft" || event.key === "ArrowRight";
  if (!speedKey && !turnKey) return;
  const target = event.target;
  const typing =
    target.isContentEditable ||
    target.tagName === "TEXTAREA" ||
    target.tagName === "SELECT" ||
    (target.tagName === "INPUT" && target.type !== "range" && target.type !== "button");
  if (typing || !state.hello || ui.slider.disabled) return;
  if (turnKey) {
    if (!state.hello.turns) return; // the slider's own left / right steps stay where the run cannot turn
    // Also on the focused slider, whose own left / right step this replaces; a held key turns once.
    event.preventDefault();
    if (!event.repeat) turn(event.key === "ArrowLeft" ? KEY_TURN : -KEY_TURN);
    return;
  }
  // Also on the focused slider, whose own arrow step (0.01) this replaces.
  event.preventDefault();
  setSlider(Number(ui.slider.value) + (event.key === "ArrowUp" ? KEY_STEP : -KEY_STEP));
  commandSpeed();
});

ui.turnLeft.addEventListener("click", () => turn(BUTTON_TURN));
ui.turnRight.addEventListener("click", () => turn(-BUTTON_TURN));

ui.stop.addEventListener("click", () => {
  if (state.selected !== null) send(messages.stop(state.selected));
});

function commandHeading() {
  if (state.selected === null || !state.hello?.turns) return;
  const degrees = Number(ui.headingInput.value);
  if (ui.headingInput.value.trim() === "" || !Number.isFinite(degrees)) {
    showMessage("heading: give an angle in degrees", true);
    return;
  }
  send(messages.heading(state.selected, degrees, steerSpeed()));
}

ui.headingGo.addEventListener("click", commandHeading);
ui.headingInput.addEventListener("keydown", (event) => {
  if (event.key === "Enter") commandHeading();
});

ui.trials.addEventListener("click", (event) => {
  const button = event.target.closest("button[data-trial]");
  if (button && state.selected !== null) send(messages.target(state.selected, button.dataset.trial));
});

ui.release.addEventListener("click", () => {
  if (state.selected !== null) send(messages.target(state.selected, null));
});

ui.pause.addEventListener("click", () => {
  if (!send(state.paused ? messages.resume() : messages.pause())) return;
  // Flip at once; the server's state message confirms (or corrects) it.
  state.paused = !state.paused;
  ui.pause.textContent = state.paused ? "Resume" : "Pause";
});

ui.reset.addEventListener("click", () => {
  // The new characters may reuse the old ids: their plots start afresh (the view notices the
  // jump itself and clears the footprints).
  if (send(messages.reset())) state.histories.clear();
});

ui.add.addEventListener("click", () => send(messages.add()));

ui.remove.addEventListener("click", () => {
  if (state.selected !== null) send(messages.remove(state.selected));
});

ui.save.addEventListener("click", () => {
  if (!state.hello || state.selected === null) return;
  const link = document.createElement("a");
  link.href = bvhUrl(state.hello.session, state.selected);
  link.download = `motionmanifold-${state.selected}.bvh`;
  document.body.append(link);
  link.click();
  link.remove();
});

// ---- rendering -------------------------------------------------------------------------------

function formatSpeed(v) {
  return v === null ? "—" : v.toFixed(2);
}

// Degrees in [-180, 180), rounded: 0 is the start direction, + is to the left.
function formatDegrees(degrees) {
  const wrapped = ((((degrees + 180) % 360) + 360) % 360) - 180;
  return String(Math.round(wrapped));
}

function updateReadout() {
  const record = state.frame?.characters.find((c) => c.id === state.selected);
  ui.commanded.textContent = formatSpeed(record?.commanded ?? null);
  ui.measured.textContent = formatSpeed(record?.measured ?? null);
  ui.variance.textContent = record?.variance == null ? "—" : record.variance.toPrecision(3);
  ui.heading.textContent = Number.isFinite(record?.heading) ? formatDegrees((record.heading * 180) / Math.PI) : "—";
  ui.bytes.textContent = state.frame ? String(state.frame.bytes) : "0";
}

// The commanded heading changes only with a command, so it comes from the state messages.
function updateGoal() {
  const goal = state.goals.get(state.selected) ?? null;
  ui.headingGoal.textContent = goal === null ? "—" : `${formatDegrees(goal)}°`;
}

let lastRender = performance.now();
function render(now) {
  const dt = Math.min(0.1, (now - lastRender) / 1000);
  lastRender = now;
  if (state.fresh) {
    state.fresh = false;
    updateReadout();
  }
  // Frames that stop arriving must show as a falling rate, so this is counted on every render:
  // the frames of the last two seconds, or of the time since the first frame when that is shorter.
  const clock = performance.now();
  while (state.arrivals.length > 0 && state.arrivals[0] < clock - RATE_WINDOW_MS) state.arrivals.shift();
  const span = Math.min(RATE_WINDOW_MS, clock - state.firstArrival) / 1000;
  ui.fps.textContent = span > 0 ? String(Math.round(state.arrivals.length / span)) : "0";
  plot.draw(state.histories.get(state.selected), clock / 1000);
  view?.render(state.selected, dt);
  requestAnimationFrame(render);
}

showConnection();
if (!view) {
  console.warn("motionmanifold: this browser has no WebGL 2, so there is no 3D view");
  showMessage("no WebGL 2: no 3D view", true);
}
enableControls();
requestAnimationFrame(render);
