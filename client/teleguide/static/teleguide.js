// The teleguide console page: frames and telemetry from /ws, controls and options to /api.
// Plain ES module, no framework; the controls and the options form come from the console.
// Every value shown carries data-field (its frames.jsonl key) and data-value (the number).

const token = document.querySelector('meta[name="teleguide-token"]').content;
const $ = (id) => document.getElementById(id);
const NO_RETURN_MM = 8183; // the LMS200's no-return codes are 8183..8191
const SILENT_MS = 1000; // no word from the console this long: the page says stale itself
const BANNER_MS = 4000; // a refusal of the page's own move stays this long
const COLOURS = { clear: '#3fb950', near: '#d29922', refused: '#ff4d4d', unknown: '#8b949e' };
const SVG = 'http://www.w3.org/2000/svg';

const page = {
  controls: [],
  byKey: new Map(),
  status: null,
  statusAt: 0,
  telemetry: null,
  options: [],
  optionsVersion: null,
  held: null, // {control, timer}
  moveInFlight: false,
  waitUntil: 0,
  shownSeq: 0,
  nextFrame: null, // {seq, bitmap, telemetry}: decoded, to be drawn at the next animation frame
  renderPending: false,
  statusDirty: false,
  footprintDrawn: null,
  pendingTelemetry: null,
  socket: null,
  reconnectDelay: 250,
  banner: null, // {text, kind, until}
  frameSize: null,
};

async function api(path, body) {
  const init = { headers: { 'X-Teleguide-Token': token } };
  if (body !== undefined) {
    init.method = 'POST';
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  const response = await fetch(path, init);
  const type = response.headers.get('Content-Type') || '';
  const data = type.includes('json') ? await response.json() : await response.text();
  return { status: response.status, data, retryAfter: response.headers.get('Retry-After') };
}

function field(name, value, text) {
  for (const element of document.querySelectorAll(`[data-field="${name}"]`)) {
    element.dataset.value = value === null || value === undefined ? '' : String(value);
    element.textContent = text;
  }
}

function whole(value) {
  return String(Math.round(value) || 0); // never "-0"
}

// ---- controls: keys, buttons, repeat ------------------------------------------------

function buildControls(controls) {
  page.controls = controls;
  page.byKey.clear();
  const pad = $('pad');
  const modes = $('modes');
  pad.replaceChildren();
  modes.replaceChildren();
  const legend = $('legend').tBodies[0];
  legend.replaceChildren();
  for (const control of controls) {
    for (const key of control.keys) page.byKey.set(key, control);
    const button = document.createElement('button');
    button.type = 'button';
    button.textContent = control.button;
    button.title = control.legend;
    button.dataset.control = control.name;
    button.tabIndex = -1; // a button never keeps the keys from driving
    button.className = `control control-${control.name}`;
    button.addEventListener('pointerdown', (event) => {
      event.preventDefault();
      button.setPointerCapture(event.pointerId);
      press(control, `button ${control.name}`);
    });
    for (const type of ['pointerup', 'pointercancel', 'lostpointercapture']) {
      button.addEventListener(type, () => release(control));
    }
    (control.action === 'move' || control.action === 'stop' ? pad : modes).append(button);
    const row = legend.insertRow();
    row.insertCell().textContent = control.keys
      .filter((key, i, all) => all.findIndex((k) => k.toLowerCase() === key.toLowerCase()) === i)
      .map((key) => (key === ' ' ? 'Space' : key.replace('Arrow', '')))
      .map((key) => (key.length === 1 ? key.toUpperCase() : key))
      .join(' / ');
    row.insertCell().textContent = control.legend;
  }
}

function press(control, cause) {
  if (control.action === 'stop') {
    stopRepeat();
    notice('stopped');
    send(control, cause);
    return;
  }
  if (control.action !== 'move') {
    send(control, cause);
    return;
  }
  stopRepeat();
  send(control, cause, true);
  const hz = (page.status && page.status.repeat_hz) || 5;
  const timer = setInterval(() => {
    if (!page.moveInFlight && Date.now() >= page.waitUntil) send(control, `${cause} (held)`);
  }, 1000 / hz);
  page.held = { control, timer };
}

function release(control) {
  if (page.held && page.held.control.name === control.name) stopRepeat();
}

function stopRepeat() {
  if (page.held) clearInterval(page.held.timer);
  page.held = null;
}

function showBanner(text, kind) {
  page.banner = { text, kind, until: performance.now() + BANNER_MS };
  renderBanner();
}

async function send(control, cause, pressed = false) {
  const isMove = control.action === 'move';
  if (isMove && !pressed && page.moveInFlight) return;
  if (isMove) page.moveInFlight = true;
  try {
    const result = await api('/api/control', { control: control.name, cause });
    const text = typeof result.data === 'string' ? result.data : result.data.text;
    if (result.status === 429) {
      const wait = Number(result.data.retry_after_s || result.retryAfter || 1);
      page.waitUntil = Date.now() + wait * 1000;
      showBanner(text || 'the robot asked to wait', 'wait');
    } else if (result.status === 403 && typeof result.data === 'string') {
      stopRepeat(); // the console refused the page itself
      showBanner('this page is no longer the console\'s: reload it', 'page');
    } else if (result.status !== 200) {
      stopRepeat();
      showBanner(text, result.status === 409 ? 'blind' : 'robot');
    } else if (isMove) {
      page.banner = null;
      notice(`${control.legend}: ${result.data.motion}`);
    } else {
      if (result.data.status) takeStatus(result.data.status);
      notice(result.data.text);
    }
  } catch (error) {
    showBanner('the console does not answer: is it still running?', 'page');
  } finally {
    if (isMove) page.moveInFlight = false;
  }
}

function isField(element) {
  return element instanceof HTMLInputElement || element instanceof HTMLSelectElement
    || element instanceof HTMLTextAreaElement;
}

function keysState() {
  const editing = isField(document.activeElement);
  const keys = $('keys');
  keys.dataset.state = editing ? 'edit' : 'drive';
  keys.textContent = editing ? 'keys type in a field (Esc: drive)' : 'keys drive';
}

function onKey(event) {
  if (isField(event.target)) {
    if (event.type === 'keydown' && event.key === 'Escape') event.target.blur();
    return;
  }
  const control = page.byKey.get(event.key);
  if (!control) return;
  event.preventDefault();
  if (event.type === 'keyup') {
    release(control);
    return;
  }
  if (event.repeat) return; // the console repeats at its own rate, not the keyboard's
  press(control, `key ${event.key === ' ' ? 'Space' : event.key}`);
}

function notice(text) {
  $('notice').textContent = text || '';
}

// ---- frames and telemetry --------------------------------------------------------------

function connect() {
  const socket = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
  socket.binaryType = 'blob';
  page.socket = socket;
  socket.addEventListener('open', () => {
    page.reconnectDelay = 250;
  });
  socket.addEventListener('message', (event) => {
    if (typeof event.data === 'string') {
      const message = JSON.parse(event.data);
      if (message.type === 'frame') page.pendingTelemetry = { seq: message.seq, ...message.telemetry };
      takeStatus(message.status);
      return;
    }
    decodeFrame(event.data, page.pendingTelemetry);
  });
  socket.addEventListener('close', () => {
    page.socket = null;
    showOffline('the console does not answer: reconnecting');
    setTimeout(reconnect, page.reconnectDelay);
    page.reconnectDelay = Math.min(4000, page.reconnectDelay * 2);
  });
}

async function reconnect() {
  try {
    const result = await api('/api/state');
    if (result.status === 403) {
      location.reload(); // the console restarted: this page's token is no longer known
      return;
    }
    if (result.status === 200) applyState(result.data);
  } catch (error) {
    setTimeout(reconnect, page.reconnectDelay);
    page.reconnectDelay = Math.min(4000, page.reconnectDelay * 2);
    return;
  }
  connect();
}

async function decodeFrame(blob, telemetry) {
  // decoded off the main thread; the newest decoded frame waits for the next animation
  // frame (a frame in decoding never holds back one that is ready)
  const seq = telemetry ? telemetry.seq : page.shownSeq + 1;
  let bitmap;
  try {
    bitmap = await createImageBitmap(blob);
  } catch (error) {
    return;
  }
  const waiting = page.nextFrame;
  if (seq <= page.shownSeq || (waiting && seq <= waiting.seq)) {
    bitmap.close();
    return;
  }
  if (waiting) waiting.bitmap.close();
  page.nextFrame = { seq, bitmap, telemetry };
  scheduleRender();
}

function takeStatus(status) {
  page.status = status;
  page.statusAt = performance.now();
  page.statusDirty = true;
  scheduleRender();
}

function scheduleRender() {
  if (!page.renderPending) {
    page.renderPending = true;
    requestAnimationFrame(render);
  }
}

function render() {
  // once per animation frame, whatever came meanwhile: the newest frame, then the state
  page.renderPending = false;
  const next = page.nextFrame;
  page.nextFrame = null;
  if (next) {
    page.shownSeq = next.seq;
    const view = $('view');
    if (view.width !== next.bitmap.width || view.height !== next.bitmap.height) {
      view.width = next.bitmap.width;
      view.height = next.bitmap.height;
    }
    view.getContext('2d').drawImage(next.bitmap, 0, 0);
    next.bitmap.close();
    if (next.telemetry) showTelemetry(next.telemetry);
  }
  if (page.statusDirty && page.status) showStatus(page.status);
  page.statusDirty = false;
  if (next || page.status) showSafety(page.status);
  if (next) window.dispatchEvent(new CustomEvent('teleguide:frame', { detail: next.telemetry }));
}

function showOffline(text) {
  const offline = $('offline');
  offline.textContent = text;
  offline.hidden = false;
  $('frame').dataset.state = 'offline';
  field('state', 'offline', 'offline');
}

function viewState() {
  const status = page.status;
  if (!page.socket || !status) return { state: 'offline', reason: 'the console does not answer' };
  const silent = performance.now() - page.statusAt;
  if (silent > SILENT_MS && status.state === 'live') {
    return { state: 'stale', reason: `no word from the console for ${(silent / 1000).toFixed(1)} s` };
  }
  return { state: status.state, reason: status.state_reason };
}

function frameAge() {
  const status = page.status;
  if (!status || status.frame_age_ms === null) return null;
  return status.frame_age_ms + (performance.now() - page.statusAt);
}

function renderState() {
  const { state, reason } = viewState();
  const pill = $('state');
  field('state', state, state);
  pill.title = reason;
  $('frame').dataset.state = state;
  const offline = $('offline');
  offline.hidden = state !== 'offline';
  if (state === 'offline') offline.textContent = `offline: ${reason}`;
  const age = frameAge();
  const badge = $('age');
  badge.hidden = state === 'live' || age === null;
  badge.textContent = age === null ? '' : `${state}: ${(age / 1000).toFixed(1)} s old`;
  field('frame_age_ms', age === null ? null : Math.round(age),
    age === null ? 'no frame yet' : `${state}, the frame is ${whole(age)} ms old`);
}

function renderBanner() {
  const banner = $('banner');
  const own = page.banner && performance.now() < page.banner.until ? page.banner : null;
  const text = own ? own.text : (page.status && page.status.banner);
  banner.hidden = !text;
  banner.textContent = text || '';
  banner.dataset.kind = own ? own.kind : 'verdict';
}

function showStatus(status) {
  if (!status) return;
  page.status = status;
  $('robot').textContent = status.robot || '';
  $('mode').textContent = `mode ${status.mode} · eye ${status.eye}`;
  const motion = status.last_move
    ? `${status.last_move.move}: ${status.last_move.motion} (${status.last_move.cause})` : '–';
  field('motion', status.last_move ? status.last_move.motion : null, motion);
  field('fused_fps', status.fused_fps, `${status.fused_fps.toFixed(1)} a second`);
  field('round_trip_ms', status.round_trip_ms,
    status.round_trip_ms === null ? '–' : `${status.round_trip_ms.toFixed(1)} ms`);
  const recording = $('recording');
  recording.hidden = !status.recording;
  recording.textContent = status.recording ? `recording to ${status.recording}` : '';
  if (status.problem && status.state !== 'offline') notice(status.problem);
  if (page.optionsVersion !== null && status.options_version !== page.optionsVersion) {
    refreshOptions();
  }
  renderState();
  renderBanner();
}

function showTelemetry(telemetry) {
  page.telemetry = telemetry;
  const frame = $('frame');
  frame.dataset.mode = telemetry.mode; // the mode and eye this frame was fused with
  frame.dataset.eye = telemetry.eye;
  frame.dataset.seq = String(telemetry.seq);
  const [width, height] = telemetry.size;
  if (!page.frameSize || page.frameSize[0] !== width || page.frameSize[1] !== height) {
    fitView(telemetry.size);
  }
  const odometry = telemetry.odometry;
  if (odometry) {
    field('x_mm', odometry.x_mm, odometry.x_mm === null ? '?' : `${whole(odometry.x_mm)} mm`);
    field('y_mm', odometry.y_mm, `${whole(odometry.y_mm)} mm`);
    field('theta_deg', odometry.theta_deg, `${odometry.theta_deg.toFixed(1)}° (left of the start)`);
    field('tick_count_ms', odometry.tick_count_ms, `${odometry.tick_count_ms} ms since its start`);
    field('min_laser_mm', odometry.min_laser_mm, `${odometry.min_laser_mm} mm from the laser`);
  }
  const age = telemetry.laser_age_ms;
  const ageText = age === null ? 'unknown' : `${age.toFixed(0)} ms`;
  field('laser_age_ms', age, telemetry.laser_stale ? `${ageText} (stale)` : ageText);
  document.querySelector('[data-field="laser_age_ms"]').className = telemetry.laser_stale ? 'bad' : '';
  const list = $('obstacles');
  list.replaceChildren();
  for (const row of telemetry.rows) {
    const item = document.createElement('li');
    item.textContent = `${row.text} · laser ${row.laser_mm} mm`;
    item.dataset.clearanceMm = String(row.clearance_mm);
    if (row.in_path) item.className = 'path';
    list.append(item);
  }
  if (!telemetry.rows.length) list.innerHTML = '<li class="none">none within line range</li>';
  drawBumpers(odometry ? odometry.collisions : 0);
}

// ---- the view's size: the image and the drive pad always in the window ------------------

const DRIVE_BESIDE_PX = 270; // the drive controls' width when they stand beside the image
const DRIVE_UNDER_PX = 140; // their height when they stand under it

function fitView(size) {
  // the image as large as the window allows, the drive pad beside it or under it, whichever
  // leaves the image larger: both always in the window
  if (size) page.frameSize = size;
  const [width, height] = page.frameSize || [640, 480];
  $('console').classList.toggle('wide', width / height > 2);
  const column = $('view-column');
  const room = window.innerHeight - $('top').offsetHeight - 24;
  const under = Math.min(column.clientWidth / width, (room - DRIVE_UNDER_PX) / height);
  const beside = Math.min((column.clientWidth - DRIVE_BESIDE_PX) / width, room / height);
  column.classList.toggle('beside', beside > under);
  const scale = Math.max(0.1, Math.max(under, beside));
  const stage = $('stage');
  stage.style.width = `${Math.floor(width * scale)}px`;
  stage.style.height = `${Math.floor(height * scale)}px`;
  $('overlay').setAttribute('viewBox', `0 0 ${width} ${height}`);
}

// ---- the verdict before the move: gauge, footprint in the image and on the map ---------

function showSafety(status) {
  if (!status) return;
  const safety = status.safety;
  const estimate = page.telemetry && page.telemetry.clearance;
  const gauge = $('gauge');
  gauge.dataset.verdict = safety.verdict;
  const clearance = safety.clearance_mm !== null ? safety.clearance_mm
    : (estimate ? estimate.clearance_mm : null);
  const scale = Math.max(2000, 2 * safety.near_mm);
  const fill = gauge.querySelector('.fill');
  fill.style.width = `${clearance === null ? 100 : Math.min(100, (100 * clearance) / scale)}%`;
  gauge.querySelector('.mark.stop').style.left = `${(100 * safety.stop_mm) / scale}%`;
  gauge.querySelector('.mark.near').style.left = `${(100 * safety.near_mm) / scale}%`;
  let text;
  if (safety.verdict !== 'unknown') {
    text = safety.text;
  } else if (estimate) {
    text = `clearance ${estimate.clearance_mm} mm along the path, ${estimate.direction} `
      + `(by the frame's laser; ${safety.text})`;
  } else {
    text = `nothing in the path (by the frame's laser; ${safety.text})`;
  }
  $('gauge-text').textContent = text;
  const laser = safety.laser_mm !== null ? safety.laser_mm : (estimate ? estimate.laser_mm : null);
  const where = safety.clearance_mm !== null ? safety.direction : (estimate && estimate.direction);
  field('clearance_mm', clearance, clearance === null ? 'nothing in the path'
    : `${clearance} mm from the hull${where ? `, ${where}` : ''}`
      + (laser === null ? '' : ` (laser ${laser} mm)`));
  const drawn = page.telemetry
    ? JSON.stringify([status.footprint, page.telemetry.eye, page.frameSize]) : null;
  if (drawn !== page.footprintDrawn) { // the SVG is rebuilt only when the footprint changes
    drawFootprint(status.footprint);
    page.footprintDrawn = drawn;
  }
  if (page.telemetry) drawMap(page.telemetry, status.footprint);
}

function polygon(points, width, height, x0, scaleX, attributes) {
  const shape = document.createElementNS(SVG, attributes.line ? 'polyline' : 'polygon');
  shape.setAttribute('points', points
    .map(([u, v]) => `${(x0 + u * scaleX) * width},${v * height}`).join(' '));
  for (const [name, value] of Object.entries(attributes)) {
    if (name !== 'line') shape.setAttribute(name, value);
  }
  return shape;
}

function eyesShown(eye, size) {
  // two eyes side by side (left | right) when the image is that wide, else the one shown
  if (size[0] / size[1] > 2) return [['left', 0, 0.5], ['right', 0.5, 0.5]];
  return [[eye === 'right' ? 'right' : 'left', 0, 1]];
}

function drawFootprint(footprint) {
  const overlay = $('overlay');
  overlay.replaceChildren();
  overlay.dataset.verdict = footprint.verdict;
  if (!footprint.eyes || !page.frameSize || !page.telemetry) return;
  const [width, height] = page.frameSize;
  const colour = COLOURS[footprint.verdict];
  overlay.dataset.colour = colour;
  for (const [side, x0, scaleX] of eyesShown(page.telemetry.eye, page.frameSize)) {
    const shapes = footprint.eyes[side] || {};
    if (shapes.path) {
      overlay.append(polygon(shapes.path, width, height, x0, scaleX, {
        fill: colour, 'fill-opacity': '0.22', stroke: colour, 'stroke-width': '3', class: 'path',
      }));
    }
    if (shapes.step) {
      overlay.append(polygon(shapes.step, width, height, x0, scaleX, {
        fill: colour, 'fill-opacity': '0.5', stroke: colour, 'stroke-width': '2', class: 'step',
      }));
    }
    if (shapes.edge) { // where the path comes into the view: the next steps are below it
      overlay.append(polygon(shapes.edge, width, height, x0, scaleX, {
        line: true, fill: 'none', stroke: colour, 'stroke-width': '10', class: 'edge',
      }));
    }
    if (shapes.stop) {
      overlay.append(polygon(shapes.stop, width, height, x0, scaleX, {
        line: true, fill: 'none', stroke: '#ffffff', 'stroke-width': '3', 'stroke-dasharray': '10 6', class: 'stop',
      }));
    }
  }
}

// ---- the top-view laser map and the bumper ring --------------------------------------

function rangeColour(mm, near, far) {
  const t = Math.min(1, Math.max(0, (mm - near) / (far - near)));
  return `rgb(${Math.round(255 * (1 - t))}, ${Math.round(80 + 175 * t)}, 40)`;
}

function optionValue(name, fallback) {
  const option = page.options.find((f) => f.name === name);
  return option ? Number(option.value) : fallback;
}

function drawMap(telemetry, footprint) {
  const canvas = $('map');
  const g = canvas.getContext('2d');
  const { width, height } = canvas;
  const cx = width / 2;
  const cy = height - 14;
  const far = optionValue('fusion.max_laser_dist_mm', 4000);
  const near = optionValue('fusion.min_laser_dist_mm', 200);
  const metres = Math.max(1, Math.min(6, Math.ceil(far / 1000)));
  const scale = (Math.min(cx, cy) - 6) / (metres * 1000);
  const at = (bearing, mm) => {
    const a = (bearing * Math.PI) / 180;
    return [cx + Math.cos(a) * mm * scale, cy - Math.sin(a) * mm * scale];
  };
  const floor = ([ahead, left]) => [cx - left * scale, cy - ahead * scale];
  g.clearRect(0, 0, width, height);
  g.fillStyle = '#0d1117';
  g.fillRect(0, 0, width, height);
  const [leftEdge, rightEdge] = telemetry.fov_bearings;
  g.fillStyle = 'rgba(90, 150, 255, 0.14)';
  g.beginPath();
  g.moveTo(cx, cy);
  g.arc(cx, cy, metres * 1000 * scale, -(leftEdge * Math.PI) / 180, -(rightEdge * Math.PI) / 180);
  g.closePath();
  g.fill();
  if (footprint) {
    const colour = COLOURS[footprint.verdict];
    for (const [name, alpha] of [['path', 0.22], ['step', 0.6]]) {
      const points = footprint.floor[name];
      g.globalAlpha = alpha;
      g.fillStyle = colour;
      g.beginPath();
      points.forEach((point, i) => (i ? g.lineTo(...floor(point)) : g.moveTo(...floor(point))));
      g.closePath();
      g.fill();
    }
    g.globalAlpha = 1;
    if (footprint.floor.stop) {
      g.strokeStyle = '#ffffff';
      g.setLineDash([4, 3]);
      g.beginPath();
      g.moveTo(...floor(footprint.floor.stop[0]));
      g.lineTo(...floor(footprint.floor.stop[1]));
      g.stroke();
      g.setLineDash([]);
    }
  }
  g.strokeStyle = '#30363d';
  g.fillStyle = '#8b949e';
  g.font = '10px sans-serif';
  g.textAlign = 'left';
  for (let m = 1; m <= metres; m += 1) {
    g.beginPath();
    g.arc(cx, cy, m * 1000 * scale, Math.PI, 2 * Math.PI);
    g.stroke();
    g.fillText(`${m} m`, cx + m * 1000 * scale - 18, cy + 11);
  }
  if (telemetry.laser) {
    telemetry.laser.forEach((mm, bearing) => {
      if (mm >= NO_RETURN_MM && mm <= 8191) return;
      if (mm > metres * 1000) return;
      const [x, y] = at(bearing, mm);
      g.fillStyle = rangeColour(mm, near, far);
      g.fillRect(x - 1.5, y - 1.5, 3, 3);
    });
  }
  const radius = footprint ? footprint.floor.path[0][0] : 0; // the path starts at the hull
  g.strokeStyle = '#e6edf3';
  g.beginPath();
  g.arc(cx, cy, Math.max(3, radius * scale), 0, 2 * Math.PI);
  g.stroke();
}

function drawBumpers(collisions) {
  const canvas = $('bumpers');
  const g = canvas.getContext('2d');
  const { width, height } = canvas;
  const cx = width / 2;
  const cy = height / 2;
  const radius = Math.min(cx, cy) - 10;
  g.clearRect(0, 0, width, height);
  g.strokeStyle = '#8b949e';
  g.beginPath();
  g.arc(cx, cy, radius - 9, 0, 2 * Math.PI);
  g.stroke();
  g.beginPath(); // the heading: bumper 0 is straight ahead (up)
  g.moveTo(cx, cy - radius + 12);
  g.lineTo(cx - 5, cy - radius + 20);
  g.lineTo(cx + 5, cy - radius + 20);
  g.closePath();
  g.stroke();
  for (let i = 0; i < 16; i += 1) {
    const a = Math.PI / 2 + (i * Math.PI) / 8; // counter-clockwise from ahead
    const pressed = (collisions >> i) & 1;
    g.fillStyle = pressed ? '#ff4d4d' : '#30363d';
    g.beginPath();
    g.arc(cx + Math.cos(a) * radius, cy - Math.sin(a) * radius, pressed ? 6 : 4, 0, 2 * Math.PI);
    g.fill();
  }
}

// ---- the options form ------------------------------------------------------------------

function buildOptions(fields) {
  page.options = fields;
  const holder = $('option-fields');
  holder.replaceChildren();
  const groups = new Map();
  for (const option of fields) {
    if (!groups.has(option.group)) {
      const fieldset = document.createElement('fieldset');
      const legend = document.createElement('legend');
      legend.textContent = option.group;
      fieldset.append(legend);
      holder.append(fieldset);
      groups.set(option.group, fieldset);
    }
    const label = document.createElement('label');
    label.title = option.description;
    const name = document.createElement('span');
    name.className = 'name';
    name.textContent = option.label;
    let input;
    if (option.kind === 'choice') {
      input = document.createElement('select');
      for (const choice of option.choices) input.add(new Option(choice, choice));
    } else {
      input = document.createElement('input');
      input.type = { number: 'number', secret: 'password' }[option.kind] || 'text';
      if (option.kind === 'number') {
        input.step = String(option.step);
        input.min = String(option.min);
        input.max = String(option.max);
      }
      if (option.kind === 'secret') input.placeholder = option.set ? '(set; type to change)' : '';
    }
    input.name = option.name;
    input.value = String(option.value);
    input.addEventListener('input', () => { input.dataset.dirty = '1'; });
    label.append(name, input);
    if (option.kind === 'number') {
      const range = document.createElement('span');
      range.className = 'range';
      range.textContent = `${option.min} to ${option.max}`;
      label.append(range);
    }
    const error = document.createElement('span');
    error.className = 'error';
    error.dataset.errorFor = option.name;
    label.append(error);
    groups.get(option.group).append(label);
  }
}

async function refreshOptions() {
  const result = await api('/api/state');
  if (result.status !== 200) return;
  page.optionsVersion = result.data.status.options_version;
  page.options = result.data.options;
  for (const option of page.options) { // the form follows the keys, not the field being edited
    const input = document.querySelector(`[name="${CSS.escape(option.name)}"]`);
    if (input && !input.dataset.dirty && option.kind !== 'secret') input.value = String(option.value);
  }
}

function changedOptions() {
  const changes = {};
  for (const option of page.options) {
    const input = document.querySelector(`[name="${CSS.escape(option.name)}"]`);
    if (!input) continue;
    if (option.kind === 'secret' && input.value === '') continue;
    if (input.value !== String(option.value)) changes[option.name] = input.value;
  }
  return changes;
}

async function applyOptions(event) {
  event.preventDefault();
  for (const error of document.querySelectorAll('.error')) error.textContent = '';
  const changes = changedOptions();
  if (!Object.keys(changes).length) {
    $('options-result').textContent = 'nothing changed';
    return;
  }
  const result = await api('/api/options', { changes });
  if (result.status === 422) {
    for (const [name, why] of Object.entries(result.data.errors)) {
      const slot = document.querySelector(`[data-error-for="${CSS.escape(name)}"]`);
      if (slot) slot.textContent = why;
    }
    $('options-result').textContent = 'refused: nothing changed';
  } else if (result.status === 200) {
    buildOptions(result.data.options);
    page.optionsVersion = result.data.status.options_version;
    takeStatus(result.data.status);
    $('options-result').textContent = `applied ${Object.keys(changes).join(', ')}`;
  } else {
    $('options-result').textContent = String(result.data);
  }
}

async function saveOptions() {
  const result = await api('/api/config.toml');
  const saved = $('saved');
  saved.value = result.data;
  saved.hidden = false;
  const link = document.createElement('a');
  link.href = URL.createObjectURL(new Blob([result.data], { type: 'application/toml' }));
  link.download = 'teleguide.toml';
  link.click();
  URL.revokeObjectURL(link.href);
  $('options-result').textContent = 'saved as teleguide.toml (read back with --config)';
}

function applyState(state) {
  buildControls(state.controls);
  buildOptions(state.options);
  page.optionsVersion = state.status.options_version;
  takeStatus(state.status);
}

async function start() {
  document.addEventListener('keydown', onKey);
  document.addEventListener('keyup', onKey);
  document.addEventListener('focusin', keysState);
  document.addEventListener('focusout', () => setTimeout(keysState, 0));
  window.addEventListener('blur', stopRepeat);
  window.addEventListener('resize', () => fitView());
  $('frame').addEventListener('pointerdown', () => {
    if (isField(document.activeElement)) document.activeElement.blur();
  });
  $('options').addEventListener('submit', applyOptions);
  $('save').addEventListener('click', saveOptions);
  setInterval(() => { renderState(); renderBanner(); }, 100);
  fitView();
  const result = await api('/api/state');
  if (result.status !== 200) {
    showOffline(String(result.data));
    return;
  }
  applyState(result.data);
  connect();
}

start();
