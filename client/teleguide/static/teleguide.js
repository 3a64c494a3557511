// The teleguide console page: frames and telemetry from /ws, controls and options to /api.
// Plain ES module, no framework; the controls and the options form come from the client.

const token = document.querySelector('meta[name="teleguide-token"]').content;
const $ = (id) => document.getElementById(id);
const NO_RETURN_MM = 8183; // the LMS200's no-return codes are 8183..8191

const page = {
  controls: [],
  byKey: new Map(),
  status: null,
  telemetry: null,
  options: [],
  held: null, // {control, cause, timer}
  moveInFlight: false,
  waitUntil: 0,
  frameUrl: null,
  pendingTelemetry: null,
  socket: null,
  reconnectDelay: 250,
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

async function send(control, cause, pressed = false) {
  const isMove = control.action === 'move';
  if (isMove && !pressed && page.moveInFlight) return;
  if (isMove) page.moveInFlight = true;
  try {
    const result = await api('/api/control', { control: control.name, cause });
    if (result.status === 429) {
      const wait = Number(result.data.retry_after_s || result.retryAfter || 1);
      page.waitUntil = Date.now() + wait * 1000;
      notice(`waiting ${wait.toFixed(1)} s: ${result.data.text || 'the robot asked to wait'}`);
    } else if (result.status !== 200) {
      notice(typeof result.data === 'string' ? result.data : result.data.text);
    } else if (isMove) {
      notice(`${control.legend}: ${result.data.motion}`);
    } else {
      if (result.data.status) showStatus(result.data.status);
      notice(result.data.text);
    }
  } catch (error) {
    notice(`the console does not answer (${error.message})`);
  } finally {
    if (isMove) page.moveInFlight = false;
  }
}

function onKey(event) {
  const target = event.target;
  if (target instanceof HTMLInputElement || target instanceof HTMLSelectElement
      || target instanceof HTMLTextAreaElement) return;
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
      showStatus(message.status);
      if (message.type === 'frame') page.pendingTelemetry = message.telemetry;
      return;
    }
    showFrame(event.data, page.pendingTelemetry);
  });
  socket.addEventListener('close', () => {
    page.socket = null;
    showOffline('the console is not answering: reconnecting');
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

function showFrame(blob, telemetry) {
  const url = URL.createObjectURL(blob);
  const view = $('view');
  const previous = page.frameUrl;
  view.onload = () => {
    if (previous) URL.revokeObjectURL(previous);
  };
  view.src = url;
  page.frameUrl = url;
  if (telemetry) showTelemetry(telemetry);
}

function showOffline(text) {
  const offline = $('offline');
  offline.textContent = text;
  offline.hidden = false;
  $('frame').classList.add('stale');
  $('link').textContent = 'offline';
  $('link').className = 'pill bad';
}

function showStatus(status) {
  if (!status) return;
  page.status = status;
  $('robot').textContent = status.robot || '';
  if (status.reachable === false || (status.problem && page.socket)) {
    showOffline(status.problem || 'robot unreachable');
  } else if (page.socket) {
    $('offline').hidden = true;
    $('frame').classList.remove('stale');
    $('link').textContent = status.reachable ? 'live' : 'connecting…';
    $('link').className = status.reachable ? 'pill good' : 'pill';
  }
  $('mode').textContent = `mode ${status.mode} · eye ${status.eye}`;
  const banner = $('banner');
  banner.hidden = !status.banner;
  banner.textContent = status.banner || '';
  const motion = status.last_move
    ? `${status.last_move.move}: ${status.last_move.motion} (${status.last_move.cause})` : '–';
  $('t-motion').textContent = motion;
  $('t-fps').textContent = `${status.fused_fps.toFixed(1)} frames/s`;
  const recording = $('recording');
  recording.hidden = !status.recording;
  recording.textContent = status.recording ? `recording to ${status.recording}` : '';
}

function whole(value) {
  return String(Math.round(value) || 0); // never "-0"
}

function showTelemetry(telemetry) {
  page.telemetry = telemetry;
  $('frame').dataset.mode = telemetry.mode; // the mode and eye this frame was fused with
  $('frame').dataset.eye = telemetry.eye;
  const odometry = telemetry.odometry;
  if (odometry) {
    const x = odometry.x_mm === null ? '?' : whole(odometry.x_mm);
    $('t-pose').textContent = `${x}, ${whole(odometry.y_mm)} mm`;
    $('t-theta').textContent = `${odometry.theta_deg.toFixed(1)}°`;
    $('t-tick').textContent = String(odometry.tick_count_ms);
    $('t-minlas').textContent = `${odometry.min_laser_mm} mm`;
  }
  const age = telemetry.laser_age_ms === null ? '?' : `${telemetry.laser_age_ms.toFixed(0)} ms`;
  $('t-laser').textContent = telemetry.laser_stale ? `${age} (stale)` : age;
  $('t-laser').className = telemetry.laser_stale ? 'bad' : '';
  const fetchMs = telemetry.timings && telemetry.timings.fetch_ms;
  $('t-rtt').textContent = fetchMs === undefined ? '–' : `${fetchMs.toFixed(1)} ms`;
  const list = $('obstacles');
  list.replaceChildren();
  for (const group of telemetry.obstacles) {
    const item = document.createElement('li');
    const [left, right] = group.bearings_deg;
    item.textContent = `${group.label} at ${left}°–${right}° (laser ${group.laser_min_mm} mm)`;
    list.append(item);
  }
  if (!telemetry.obstacles.length) list.innerHTML = '<li class="none">none within line range</li>';
  drawMap(telemetry);
  drawBumpers(odometry ? odometry.collisions : 0);
}

// ---- the top-view laser map and the bumper ring --------------------------------------

function rangeColour(mm, near, far) {
  const t = Math.min(1, Math.max(0, (mm - near) / (far - near)));
  return `rgb(${Math.round(255 * (1 - t))}, ${Math.round(80 + 175 * t)}, 40)`;
}

function optionValue(name, fallback) {
  const field = page.options.find((f) => f.name === name);
  return field ? Number(field.value) : fallback;
}

function drawMap(telemetry) {
  const canvas = $('map');
  const g = canvas.getContext('2d');
  const { width, height } = canvas;
  const cx = width / 2;
  const cy = height - 14;
  const far = optionValue('fusion.max_laser_dist_mm', 4000);
  const near = optionValue('fusion.min_laser_dist_mm', 200);
  const metres = Math.max(1, Math.min(8, Math.ceil(far / 1000)));
  const scale = (Math.min(cx, cy) - 6) / (metres * 1000);
  const at = (bearing, mm) => {
    const a = (bearing * Math.PI) / 180;
    return [cx + Math.cos(a) * mm * scale, cy - Math.sin(a) * mm * scale];
  };
  g.clearRect(0, 0, width, height);
  g.fillStyle = '#0d1117';
  g.fillRect(0, 0, width, height);
  const [leftEdge, rightEdge] = telemetry.fov_bearings;
  g.fillStyle = 'rgba(90, 150, 255, 0.16)';
  g.beginPath();
  g.moveTo(cx, cy);
  g.arc(cx, cy, metres * 1000 * scale, -(leftEdge * Math.PI) / 180, -(rightEdge * Math.PI) / 180);
  g.closePath();
  g.fill();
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
  g.strokeStyle = 'rgba(90, 150, 255, 0.7)';
  for (const edge of [leftEdge, rightEdge]) {
    const [x, y] = at(edge, metres * 1000);
    g.beginPath();
    g.moveTo(cx, cy);
    g.lineTo(x, y);
    g.stroke();
  }
  if (telemetry.laser) {
    telemetry.laser.forEach((mm, bearing) => {
      if (mm >= NO_RETURN_MM || mm > metres * 1000) return;
      const [x, y] = at(bearing, mm);
      g.fillStyle = rangeColour(mm, near, far);
      g.fillRect(x - 1.5, y - 1.5, 3, 3);
    });
  }
  g.fillStyle = '#e6edf3';
  g.beginPath();
  g.arc(cx, cy, 4, 0, 2 * Math.PI);
  g.fill();
}

function drawBumpers(collisions) {
  const canvas = $('bumpers');
  const g = canvas.getContext('2d');
  const { width, height } = canvas;
  const cx = width / 2;
  const cy = height / 2;
  const radius = Math.min(cx, cy) - 12;
  g.clearRect(0, 0, width, height);
  g.strokeStyle = '#8b949e';
  g.beginPath();
  g.arc(cx, cy, radius - 10, 0, 2 * Math.PI);
  g.stroke();
  g.beginPath(); // the heading: bumper 0 is straight ahead (up)
  g.moveTo(cx, cy - radius + 14);
  g.lineTo(cx - 5, cy - radius + 22);
  g.lineTo(cx + 5, cy - radius + 22);
  g.closePath();
  g.stroke();
  for (let i = 0; i < 16; i += 1) {
    const a = Math.PI / 2 + (i * Math.PI) / 8; // counter-clockwise from ahead
    const pressed = (collisions >> i) & 1;
    g.fillStyle = pressed ? '#ff4d4d' : '#30363d';
    g.beginPath();
    g.arc(cx + Math.cos(a) * radius, cy - Math.sin(a) * radius, pressed ? 7 : 5, 0, 2 * Math.PI);
    g.fill();
  }
}

// ---- the options form ------------------------------------------------------------------

function buildOptions(fields) {
  page.options = fields;
  const holder = $('option-fields');
  holder.replaceChildren();
  const groups = new Map();
  for (const field of fields) {
    if (!groups.has(field.group)) {
      const fieldset = document.createElement('fieldset');
      const legend = document.createElement('legend');
      legend.textContent = field.group;
      fieldset.append(legend);
      holder.append(fieldset);
      groups.set(field.group, fieldset);
    }
    const label = document.createElement('label');
    label.title = field.description;
    const name = document.createElement('span');
    name.textContent = field.label;
    let input;
    if (field.kind === 'choice') {
      input = document.createElement('select');
      for (const choice of field.choices) input.add(new Option(choice, choice));
    } else {
      input = document.createElement('input');
      input.type = { number: 'number', secret: 'password' }[field.kind] || 'text';
      if (field.kind === 'number') {
        input.step = String(field.step);
        if (field.min !== undefined) input.min = String(field.min);
        if (field.max !== undefined) input.max = String(field.max);
      }
      if (field.kind === 'secret') input.placeholder = field.set ? '(set; type to change)' : '';
    }
    input.name = field.name;
    input.value = String(field.value);
    const error = document.createElement('span');
    error.className = 'error';
    error.dataset.errorFor = field.name;
    label.append(name, input, error);
    groups.get(field.group).append(label);
  }
}

function changedOptions() {
  const changes = {};
  for (const field of page.options) {
    const input = document.querySelector(`[name="${CSS.escape(field.name)}"]`);
    if (!input) continue;
    if (field.kind === 'secret' && input.value === '') continue;
    if (input.value !== String(field.value)) changes[field.name] = input.value;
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
    showStatus(result.data.status);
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
  showStatus(state.status);
}

async function start() {
  document.addEventListener('keydown', onKey);
  document.addEventListener('keyup', onKey);
  window.addEventListener('blur', stopRepeat);
  $('options').addEventListener('submit', applyOptions);
  $('save').addEventListener('click', saveOptions);
  const result = await api('/api/state');
  if (result.status !== 200) {
    showOffline(String(result.data));
    return;
  }
  applyState(result.data);
  connect();
}

start();
