// The explorer page: one WebSocket to the server's renderer. Control messages go out as JSON (see
// fieldscope/app/protocol.py); frames come back as binary (header length, JSON header, JPEG or PNG).
import { TransferEditor } from "./tf_editor.js";
import * as session from "./session.js";

const $ = (id) => document.getElementById(id);
const canvas = $("view");
const ctx = canvas.getContext("2d");

// Everything the page knows; exposed as window.fieldscope for the console and the browser tests.
const state = {
  info: null, // the last info message (field, fields, renderers, resolved scene, histograms, colormaps)
  scene: null, // the resolved scene as the page last heard of it, with the page's own edits applied
  tfTarget: null, // null: the field's transfer function; k: phase k's
  header: null, // the last frame's header
  png: null, // the last converged frame (PNG with the session embedded)
  framesShown: 0,
  wantScreenshot: false,
  sessionPurpose: null,
  errors: [],
};
window.fieldscope = state;

// The token the server printed with its address (?token=...): every request carries it (the cookie set
// with the page carries it too, but a page opened with the token should not depend on cookies).
const token = new URLSearchParams(location.search).get("token");
const withToken = (path) => (token ? `${path}?token=${encodeURIComponent(token)}` : path);
const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${withToken("/ws")}`);
ws.binaryType = "arraybuffer";

function send(message) {
  if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
}

function setStatus(text, kind = "") {
  $("status").textContent = text;
  $("status").className = kind;
}

ws.onopen = () => {
  fitView(true);
  const shared = session.sessionFromUrl();
  if (shared) loadSession(shared);
};
ws.onclose = (e) =>
  setStatus(
    e.code === 1013 && state.errors.length
      ? `error: ${state.errors.at(-1)}` // the server is full: it said so before closing
      : "disconnected from the server (a page must be opened from the address fieldscope printed, with its token)",
    "error",
  );
ws.onmessage = (event) => (typeof event.data === "string" ? onText(JSON.parse(event.data)) : onFrame(event.data));

function onText(message) {
  if (message.type === "error") {
    state.errors.push(message.message);
    $("progress").value = 0;
    setStatus(`error: ${message.message}`, "error");
  } else if (message.type === "status") {
    // A stage that counts its steps shows them; otherwise indeterminate while a file loads or prepares.
    if (message.total) $("progress").value = message.done / message.total;
    else $("progress").removeAttribute("value");
    setStatus(message.message);
  } else if (message.type === "info") {
    state.info = message;
    state.scene = message.scene;
    if (state.tfTarget !== null && state.tfTarget >= state.scene.phases.length) state.tfTarget = null;
    const { width, height } = state.scene.render;
    if (message.cause === "scene") {
      // A loaded session brings its image size.
      canvas.width = width;
      canvas.height = height;
      lastSize = `${width}x${height}`;
    }
    populate();
    showKeyframes(state.scene.path);
  } else if (message.type === "path") {
    if (state.scene) state.scene.path = message.path;
    showKeyframes(message.path);
  } else if (message.type === "movie") {
    setStatus(`movie: ${message.frames} frames in ${message.seconds.toFixed(1)} s`);
    if (message.preview) {
      const video = $("movie-preview");
      video.src = message.url;
      video.hidden = false;
      video.play().catch(() => {});
    } else {
      const link = document.createElement("a");
      link.href = `${message.url}?download=1`;
      link.download = "fieldscope.mp4";
      document.body.appendChild(link);
      link.click();
      link.remove();
    }
  } else if (message.type === "session") {
    if (state.sessionPurpose === "share") {
      const url = session.sessionUrl(message.scene);
      history.replaceState(null, "", url);
      navigator.clipboard?.writeText(url).catch(() => {});
      setStatus("link to this view copied (and in the address bar)");
    } else {
      session.saveSession(message.scene);
    }
    state.sessionPurpose = null;
  }
}

async function onFrame(data) {
  const view = new DataView(data);
  const length = view.getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(data, 4, length)));
  const blob = new Blob([new Uint8Array(data, 4 + length)], { type: `image/${header.format}` });
  const image = await createImageBitmap(blob);
  ctx.drawImage(image, 0, 0, canvas.width, canvas.height);
  state.header = header;
  state.framesShown += 1;
  state.png = header.converged ? blob : null;
  if (header.converged && state.wantScreenshot) {
    state.wantScreenshot = false;
    session.download(blob, "fieldscope.png");
  }
  if (header.camera) showCamera(header.camera);
  $("progress").value = header.converged ? 1 : header.frames / (header.target || 1);
  setStatus(
    `${header.frames}/${header.target} frames${header.converged ? " · converged" : ""} · ${header.ms.toFixed(0)} ms · ` +
      `${header.renderer} on ${header.device} · ${header.width}×${header.height}`,
  );
}

// ------------------------------------------------------------------ the controls follow the scene
function options(select, values, selected, labels = values) {
  select.replaceChildren(...values.map((v, i) => new Option(labels[i], v, false, v === selected)));
  select.value = selected;
}

function currentTf() {
  return state.tfTarget === null ? state.scene.transfer : state.scene.phases[state.tfTarget];
}

function currentHistogram() {
  return state.tfTarget === null ? state.info.histogram : state.info.phase_histograms[state.tfTarget];
}

function tfColors(tf) {
  if (tf.colors.length) {
    return tf.colors.map(([, r, g, b]) => `rgb(${255 * r},${255 * g},${255 * b})`);
  }
  return state.info.colormaps[tf.colormap] || ["#000", "#fff"];
}

function populate() {
  const { info, scene } = state;
  const f = info.field;
  $("source").textContent = `${info.source} · ${f.kind}${f.count ? ` · ${f.count.toLocaleString()} particles` : ""}` +
    `${f.dims ? ` · ${f.dims.join("×")}` : ""}` +
    // A compressed field (fieldscope compress): its codec and ratio against float32.
    `${f.codec ? ` · ${f.codec}, ratio ${f.ratio_float32.toFixed(1)}` : ""}`;
  options($("field"), info.fields, info.selected);
  $("part-row").hidden = info.parts.length === 0;
  if (info.parts.length) options($("part"), info.parts, scene.data.part || info.field.part || info.parts[0]);
  options($("renderer"), ["auto", ...info.renderers], scene.render.renderer?.name || "auto");
  rendererControls(info, scene.render.renderer);
  $("mode").value = scene.render.mode;
  $("preset").value = scene.render.preset;
  // A multi-phase image is coloured by its phases' transfer functions only: the editor edits one of them.
  const phases = scene.phases.map((_, k) => `phase ${(info.field.phases || [])[k] ?? k}`);
  if (phases.length && state.tfTarget === null) state.tfTarget = 0;
  $("tf-target-row").hidden = phases.length === 0;
  if (phases.length) options($("tf-target"), phases.map((_, k) => String(k)), String(state.tfTarget), phases);
  const tf = currentTf();
  const maps = Object.keys(info.colormaps);
  options($("colormap"), maps.includes(tf.colormap) ? maps : [tf.colormap, ...maps], tf.colormap);
  $("scale").value = tf.scale;
  $("vmin").value = fmt(tf.vmin);
  $("vmax").value = fmt(tf.vmax);
  const units = f.fields?.[info.selected]?.units ?? f.units ?? "";
  $("units").textContent = units ? `(${units})` : "";
  editor.logCounts = $("hist-log").checked;
  editor.load(tf, currentHistogram(), tfColors(tf));
  gaussianRows();
  showCamera(scene.camera, true);
}

function fmt(v) {
  return v === null || v === undefined ? "" : Number(v.toPrecision(6));
}

function showCamera(cam, force = false) {
  const set = (id, v) => {
    if (force || document.activeElement !== $(id)) $(id).value = fmt(v);
  };
  set("cam-azimuth", cam.azimuth);
  set("cam-elevation", cam.elevation);
  set("cam-zoom", cam.zoom);
  if (cam.target) ["cam-tx", "cam-ty", "cam-tz"].forEach((id, i) => set(id, cam.target[i]));
  if (cam.projection) $("cam-projection").value = cam.projection;
  $("cam-stereo").value = cam.stereo || "";
  if (state.scene) state.scene.camera = cam;
}

// ------------------------------------------------------------------ transfer function
function sendTransfer(changes) {
  Object.assign(currentTf(), changes);
  const message = { type: "transfer", transfer: changes };
  if (state.tfTarget !== null) message.phase = state.tfTarget;
  send(message);
}

const editor = new TransferEditor($("tf"), (curve) => {
  sendTransfer({ opacity: curve.opacity, gaussians: curve.gaussians });
  gaussianRows();
});

function gaussianRows() {
  const box = $("gaussians");
  const rows = editor.gaussians.map((g, i) => {
    const row = document.createElement("div");
    row.className = "row";
    ["centre", "width", "height"].forEach((name, j) => {
      const input = document.createElement("input");
      input.type = "number";
      input.step = j === 2 ? "0.05" : "0.01";
      input.title = name;
      input.value = fmt(g[j]);
      input.onchange = () => {
        const next = [...editor.gaussians[i]];
        next[j] = Number(input.value);
        editor.setGaussian(i, next);
      };
      row.append(name[0], input);
    });
    const remove = document.createElement("button");
    remove.textContent = "✕";
    remove.onclick = () => {
      editor.gaussians.splice(i, 1);
      editor.changed();
    };
    row.append(remove);
    return row;
  });
  if (!box.contains(document.activeElement)) box.replaceChildren(...rows);
}

$("add-gaussian").onclick = () => editor.addGaussian();
$("hist-log").onchange = () => {
  editor.logCounts = $("hist-log").checked;
  editor.draw();
};
$("tf-target").onchange = (e) => {
  state.tfTarget = Number(e.target.value);
  populate();
};
$("colormap").onchange = (e) => {
  sendTransfer({ colormap: e.target.value, colors: [] });
  editor.colors = tfColors(currentTf());
  editor.draw();
};
$("scale").onchange = (e) => sendTransfer({ scale: e.target.value });
for (const id of ["vmin", "vmax"]) {
  $(id).onchange = () => sendTransfer({ vmin: Number($("vmin").value), vmax: Number($("vmax").value) });
}
for (const to of ["data", "visible"]) {
  $(`range-${to}`).onclick = () => {
    const message = { type: "range", to, clip: Number($("clip").value) || 0 };
    if (state.tfTarget !== null) message.phase = state.tfTarget;
    send(message);
  };
}

// ------------------------------------------------------------------ data and render settings
$("field").onchange = (e) => send({ type: "data", field: e.target.value });
$("part").onchange = (e) => send({ type: "data", part: e.target.value });
$("open").onclick = () => $("open-path").value && send({ type: "open", path: $("open-path").value });
fetch(withToken("/api/files"))
  .then((r) => r.json())
  .then((files) => $("files").replaceChildren(...files.map((f) => new Option(f))))
  .catch(() => {});
$("mode").onchange = (e) => send({ type: "render", render: { mode: e.target.value } });
$("preset").onchange = (e) => send({ type: "render", render: { preset: e.target.value } });
$("renderer").onchange = (e) =>
  send({ type: "render", render: { renderer: e.target.value === "auto" ? null : { name: e.target.value } } });

// The chosen renderer's own options, one control each, built from the registry's description of them
// (info.renderer_options: type, default, bounds, choices); a change sends the renderer with every option.
function rendererControls(info, chosen) {
  const box = $("renderer-options");
  // Auto: the options of the renderer drawing now, at their defaults (a change names that renderer).
  const name = chosen?.name ?? info.default_renderer;
  const controls = info.renderer_options[name] || [];
  if (!chosen) chosen = Object.fromEntries([["name", name], ...controls.map((c) => [c.option, c.default])]);
  box.replaceChildren(
    ...controls.map((c) => {
      const label = document.createElement("label");
      label.title = c.description;
      label.append(`${c.option.replaceAll("_", " ")} `);
      let input;
      const value = chosen[c.option];
      if (c.type === "choice" || c.type === "bool") {
        input = document.createElement("select");
        const choices = c.type === "bool" ? ["on", "off"] : c.choices;
        options(input, choices, c.type === "bool" ? (value ? "on" : "off") : value);
      } else {
        input = document.createElement("input");
        input.type = "number";
        input.step = c.type === "int" ? "1" : "any";
        if (c.min !== undefined) input.min = c.min;
        if (c.max !== undefined) input.max = c.max;
        input.value = value ?? "";
        input.placeholder = c.optional ? "preset" : "";
      }
      input.id = `renderer-option-${c.option}`;
      input.onchange = () => {
        let v = input.value;
        if (c.type === "bool") v = v === "on";
        else if (c.type === "int" || c.type === "float") v = v === "" ? null : Number(v);
        send({ type: "render", render: { renderer: { ...chosen, [c.option]: v } } });
      };
      label.append(input);
      return label;
    }),
  );
}
$("size").onchange = () => fitView(true);

let lastSize = "";
function fitView(force = false) {
  const choice = $("size").value;
  let w;
  let h;
  if (choice === "fit") {
    const stage = $("stage");
    const scale = Math.min(1, 800 / Math.max(stage.clientWidth, stage.clientHeight));
    w = Math.max(16, Math.floor(stage.clientWidth * scale) - 8);
    h = Math.max(16, Math.floor(stage.clientHeight * scale) - 8);
  } else {
    w = h = Number(choice);
  }
  const size = `${w}x${h}`;
  if (size === lastSize && !force) return;
  lastSize = size;
  canvas.width = w;
  canvas.height = h;
  send({ type: "resize", width: w, height: h });
}
let resizeTimer = null;
window.addEventListener("resize", () => {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => fitView(), 200);
});

// ------------------------------------------------------------------ camera: numeric fields and pointer
const camInput = (id, key) => ($(id).onchange = () => send({ type: "camera", camera: { [key]: Number($(id).value) } }));
camInput("cam-azimuth", "azimuth");
camInput("cam-elevation", "elevation");
camInput("cam-zoom", "zoom");
for (const id of ["cam-tx", "cam-ty", "cam-tz"]) {
  $(id).onchange = () => send({ type: "camera", camera: { target: ["cam-tx", "cam-ty", "cam-tz"].map((k) => Number($(k).value)) } });
}
// A new projection takes its own defaults (a fisheye's 180° fov and the eye at the data's centre).
$("cam-projection").onchange = (e) =>
  send({ type: "camera", camera: { projection: e.target.value, fov: null, eye: null, distance: null, ortho_height: null } });
$("cam-stereo").onchange = (e) => send({ type: "camera", camera: { stereo: e.target.value || null, eye_separation: null } });
$("reset-camera").onclick = () =>
  send({ type: "camera", camera: { azimuth: null, elevation: null, zoom: 1, target: null, distance: null, ortho_height: null } });

const pointers = new Map();
let pinch = null;
let moveQueued = null;
const BUTTONS = ["Left", "Middle", "Right"];

function interaction(type, e, extra = {}) {
  const r = canvas.getBoundingClientRect();
  send({ type: "interaction", event: { type, x: (e.clientX - r.left) / r.width, y: (e.clientY - r.top) / r.height, ...extra } });
}

canvas.addEventListener("contextmenu", (e) => e.preventDefault());
canvas.addEventListener("pointerdown", (e) => {
  canvas.setPointerCapture(e.pointerId);
  pointers.set(e.pointerId, e);
  if (pointers.size === 2) {
    // A second finger: stop orbiting and pinch-zoom instead.
    interaction("LeftButtonRelease", e);
    const [a, b] = [...pointers.values()];
    pinch = { distance: Math.hypot(a.clientX - b.clientX, a.clientY - b.clientY), zoom: state.header?.camera?.zoom || 1 };
    return;
  }
  interaction(`${BUTTONS[e.button] || "Left"}ButtonPress`, e, { shiftKey: e.shiftKey });
});
canvas.addEventListener("pointermove", (e) => {
  if (!pointers.has(e.pointerId)) return;
  pointers.set(e.pointerId, e);
  if (pinch && pointers.size === 2) {
    const [a, b] = [...pointers.values()];
    const zoom = (pinch.zoom * Math.hypot(a.clientX - b.clientX, a.clientY - b.clientY)) / pinch.distance;
    send({ type: "camera", camera: { zoom } });
    return;
  }
  if (moveQueued === null) {
    requestAnimationFrame(() => {
      interaction("MouseMove", moveQueued);
      moveQueued = null;
    });
  }
  moveQueued = e;
});
for (const kind of ["pointerup", "pointercancel"]) {
  canvas.addEventListener(kind, (e) => {
    if (!pointers.delete(e.pointerId)) return;
    if (pinch) {
      if (pointers.size === 0) pinch = null;
      return;
    }
    interaction(`${BUTTONS[e.button] || "Left"}ButtonRelease`, e);
  });
}
canvas.addEventListener(
  "wheel",
  (e) => {
    e.preventDefault();
    send({ type: "interaction", event: { type: "MouseWheel", delta: e.deltaY } });
  },
  { passive: false },
);

// ------------------------------------------------------------------ camera path and movies
function showKeyframes(path) {
  const list = $("keyframes");
  list.replaceChildren();
  const keys = path && path.kind === "keyframes" ? path.keyframes : [];
  keys.forEach((key, i) => {
    const item = document.createElement("li");
    item.textContent = `eye ${key.eye.map((x) => fmt(x)).join(", ")}`;
    const remove = document.createElement("button");
    remove.textContent = "×";
    remove.title = "delete this keyframe";
    remove.onclick = () => send({ type: "keyframe", action: "delete", index: i });
    item.appendChild(remove);
    list.appendChild(item);
  });
  $("preview-movie").disabled = $("render-movie").disabled = keys.length < 2;
}
$("add-keyframe").onclick = () => send({ type: "keyframe", action: "add" });
$("clear-keyframes").onclick = () => send({ type: "keyframe", action: "clear" });
const movie = (preview) => {
  setStatus(preview ? "rendering a preview…" : "rendering the movie…");
  send({ type: "movie", preview, frames: Number($("movie-frames").value), fps: Number($("movie-fps").value) });
};
$("preview-movie").onclick = () => movie(true);
$("render-movie").onclick = () => movie(false);

// ------------------------------------------------------------------ sessions and screenshots
$("save-session").onclick = () => {
  state.sessionPurpose = "save";
  send({ type: "session" });
};
$("share").onclick = () => {
  state.sessionPurpose = "share";
  send({ type: "session" });
};
$("load-session").onchange = async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  try {
    loadSession(await session.readSessionFile(file));
  } catch (err) {
    setStatus(`error: ${file.name} is not a session (${err.message})`, "error");
  }
  e.target.value = "";
};
function loadSession(scene) {
  send({ type: "scene", scene });
}
$("screenshot").onclick = () => {
  if (state.png) session.download(state.png, "fieldscope.png");
  else {
    state.wantScreenshot = true; // the converged frame downloads when it arrives
    setStatus("screenshot: converging…");
  }
};
