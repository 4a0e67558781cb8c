// The live preview page of `beamslc serve`: plain JS, no libraries.  Edits go to the
// server over one websocket; images come back as binary frames (a 4-byte length, a JSON
// header, then PNG bytes), the preview first, then the full size.
"use strict";

const $ = (id) => document.getElementById(id);
const page = {            // read by the browser test as well
  images: 0, last: null,  // last image header shown
  diagnostics: [], paramSignature: "", lastEditAt: 0, measured: {},
};
window.beamslPage = page;
let ws = null;
let retry = 500;
let sourceTimer = null;
let pendingParams = {};
let paramFrame = 0;
let shaderFile = "";

function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v; else if (k in e && k !== "list") e[k] = v; else e.setAttribute(k, v);
  }
  if (text) e.textContent = text;
  return e;
}

function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(msg)); return true; }
  showMessage("not connected to the server: the edit is kept and sent when it is back");
  return false;
}

function showMessage(text) { $("message").textContent = text || ""; }

function setConnection(text, cls) {
  const c = $("connection");
  c.textContent = text;
  c.className = "pill " + (cls || "");
}

// -- parameters -----------------------------------------------------------------------

function queueParam(name, value) {
  pendingParams[name] = value;
  page.lastEditAt = performance.now();
  page.measured = {};
  if (!paramFrame) paramFrame = requestAnimationFrame(flushParams);  // one message a frame
}

function flushParams() {
  paramFrame = 0;
  if (!Object.keys(pendingParams).length) return;
  if (send({ type: "params", values: pendingParams })) pendingParams = {};
  markDirty(true);
}

function fmt(x) { return Number.isInteger(x) ? String(x) : String(+x.toPrecision(6)); }

function toHex(rgb) {
  return "#" + rgb.map((c) => Math.round(Math.min(1, Math.max(0, c)) * 255)
    .toString(16).padStart(2, "0")).join("");
}

function fromHex(hex) {
  return [1, 3, 5].map((i) => +(parseInt(hex.slice(i, i + 2), 16) / 255).toFixed(4));
}

function paramRow(p) {
  const row = el("div", { class: "param", id: "param-" + p.name });
  row.dataset.param = p.name;
  const label = el("label", { title: p.help || p.name }, p.label);
  label.append(el("span", {
    class: "badge" + (p.interactive ? "" : " baked"),
    title: p.interactive ? "a kernel argument: no recompile" : "baked into the kernel: a change recompiles",
  }, p.interactive ? "interactive" : "recompiles"));
  row.append(label);
  // interactive values stream while dragging; baked ones are sent on release
  const live = p.interactive ? "input" : "change";
  if (p.widget === "slider") {
    const range = el("input", { type: "range", min: p.min, max: p.max, step: p.step });
    range.value = p.value;
    range.dataset.param = p.name;
    const num = el("input", { type: "number", step: p.step });
    num.value = fmt(p.value);
    const isInt = p.type === "int";
    const value = (s) => (isInt ? Math.round(+s) : +s);
    range.addEventListener("input", () => { num.value = fmt(value(range.value)); });
    range.addEventListener(live, () => queueParam(p.name, value(range.value)));
    num.addEventListener("change", () => {
      if (num.value === "" || !isFinite(+num.value)) return;
      range.value = num.value;
      queueParam(p.name, value(num.value));
    });
    row.append(range, num);
  } else if (p.widget === "checkbox") {
    const box = el("input", { type: "checkbox" });
    box.checked = !!p.value;
    box.dataset.param = p.name;
    box.addEventListener("change", () =>
      queueParam(p.name, p.type === "bool" ? box.checked : box.checked ? 1 : 0));
    row.append(box, el("span"));
  } else if (p.widget === "color") {
    const pick = el("input", { type: "color" });
    pick.value = toHex(p.value);
    pick.dataset.param = p.name;
    const txt = el("input", { type: "text", title: "linear r g b (any values)" });
    txt.value = p.value.map(fmt).join(" ");
    pick.addEventListener("input", () => { txt.value = fromHex(pick.value).map(fmt).join(" "); });
    pick.addEventListener(live, () => queueParam(p.name, fromHex(pick.value)));
    txt.addEventListener("change", () => {
      const v = txt.value.trim().split(/[\s,]+/).map(Number);
      if (v.length !== 3 || v.some((x) => !isFinite(x))) { showMessage(`${p.name}: needs three numbers`); return; }
      pick.value = toHex(v);
      queueParam(p.name, v);
    });
    row.append(pick, txt);
  } else if (p.widget === "vector") {
    const box = el("div", { class: "triple" });
    const inputs = p.value.map((x) => {
      const i = el("input", { type: "number", step: "any" });
      i.value = fmt(x);
      i.addEventListener("change", () => queueParam(p.name, inputs.map((j) => +j.value)));
      box.append(i);
      return i;
    });
    row.append(box);
  } else {
    const t = el("input", { type: "text" });
    t.value = p.value;
    t.dataset.param = p.name;
    t.addEventListener("change", () => queueParam(p.name, t.value));
    row.append(t, el("span"));
  }
  if (p.help) row.append(el("div", { class: "help" }, p.help));
  return row;
}

function showParams(params) {
  // rebuilt only when the list itself changes, so that a slider being dragged stays
  const sig = JSON.stringify(params.map((p) => [p.name, p.type, p.widget, p.min, p.max, p.step, p.interactive, p.help]));
  if (sig === page.paramSignature) return;
  page.paramSignature = sig;
  const box = $("params");
  box.replaceChildren(...params.map(paramRow));
  if (!params.length) box.append(el("p", { class: "none" }, "this shader has no parameters"));
}

// -- the editor -----------------------------------------------------------------------

function lines() { return $("source").value.split("\n"); }

function drawEditor() {
  const text = lines();
  const byLine = new Map();
  for (const d of page.diagnostics) {
    if (!d.line || !sameFile(d.file)) continue;
    const prev = byLine.get(d.line);
    if (!prev || (prev.severity !== "error" && d.severity === "error")) byLine.set(d.line, d);
  }
  const gutter = text.map((_, i) => {
    const d = byLine.get(i + 1);
    const g = el("div", d ? { class: d.severity, title: d.message } : {}, String(i + 1));
    g.dataset.line = i + 1;
    return g;
  });
  $("gutter").replaceChildren(...gutter, el("div"));
  const back = text.map((t, i) => {
    const d = byLine.get(i + 1);
    const row = el("div", d ? { class: d.severity } : {});
    if (!d) { row.textContent = t || " "; return row; }
    const start = Math.max(0, d.col - 1);
    const end = d.end_line === d.line && d.end_col > d.col ? d.end_col - 1 : start + 1;
    row.append(t.slice(0, start), el("span", { class: "mark" }, t.slice(start, end) || " "), t.slice(end) || "");
    return row;
  });
  $("backdrop").replaceChildren(...back, el("div"));
  syncScroll();
}

function sameFile(file) {
  return file && (file === shaderFile || file.endsWith("/" + shaderFile));
}

function syncScroll() {
  const src = $("source");
  $("gutter").scrollTop = src.scrollTop;
  $("backdrop").scrollTop = src.scrollTop;
  $("backdrop").scrollLeft = src.scrollLeft;
}

function showDiagnostics(diags, message) {
  page.diagnostics = diags || [];
  const box = $("diagnostics");
  const items = page.diagnostics.map((d) => {
    const pre = el("pre", { class: "diag " + d.severity }, d.text);
    pre.dataset.line = d.line;
    pre.dataset.col = d.col;
    pre.addEventListener("click", () => goTo(d.line, d.col));
    return pre;
  });
  if (message) items.unshift(el("pre", { class: "diag error" }, message));
  box.replaceChildren(...items);
  if (!items.length) box.append(el("p", { class: "none" }, "none"));
  drawEditor();
}

function goTo(line, col) {
  if (!line) return;
  const src = $("source");
  const text = lines();
  let pos = 0;
  for (let i = 0; i < line - 1 && i < text.length; i++) pos += text[i].length + 1;
  pos += Math.max(0, col - 1);
  src.focus();
  src.setSelectionRange(pos, pos);
  src.scrollTop = Math.max(0, (line - 5) * 18);
  syncScroll();
}

function sourceEdited() {
  drawEditor();
  markDirty(true);
  clearTimeout(sourceTimer);
  sourceTimer = setTimeout(() => {
    page.lastEditAt = performance.now();
    page.measured = {};
    send({ type: "source", text: $("source").value });
  }, 350);
}

function markDirty(on) { $("dirty").hidden = !on; }

// -- messages from the server ---------------------------------------------------------

function onImage(buf) {
  const view = new DataView(buf);
  const n = view.getUint32(0);
  const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const url = URL.createObjectURL(new Blob([new Uint8Array(buf, 4 + n)], { type: "image/png" }));
  const img = $("render");
  const old = img.src;
  img.onload = () => { if (old.startsWith("blob:")) URL.revokeObjectURL(old); };
  img.src = url;
  img.dataset.level = head.level;
  img.dataset.seq = head.seq;
  page.images += 1;
  page.last = head;
  let latency = "";
  if (page.lastEditAt && !(head.level in page.measured)) {
    page.measured[head.level] = performance.now() - page.lastEditAt;
  }
  if (head.level in page.measured) latency = `, edit→image ${page.measured[head.level].toFixed(0)} ms`;
  $("image-info").textContent = `${head.level} ${head.width}×${head.height}: render ${head.render_ms} ms${latency}` +
    ` · compiles ${head.compiles}, kernels built ${head.builds}`;
  showMessage("");
}

function onMessage(ev) {
  if (ev.data instanceof ArrayBuffer) { onImage(ev.data); return; }
  const msg = JSON.parse(ev.data);
  if (msg.type === "compiled") {
    showDiagnostics(msg.diagnostics, msg.message);
    if (msg.ok) showParams(msg.params);
    const notes = msg.notes || [];
    if (!msg.ok) notes.unshift("the shader has errors: the image is from the last version that compiled");
    showMessage(notes.join("\n"));
  } else if (msg.type === "saved") {
    markDirty(false);
    $("save-status").textContent = msg.files.length ? "saved " + msg.files.join(", ") : "nothing to save: the files match";
  } else if (msg.type === "error") {
    if (msg.request === "save") $("save-status").textContent = "not saved";
    showMessage(msg.message);
  }
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${proto}//${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => {
    retry = 500;
    setConnection("connected", "ok");
    if (Object.keys(pendingParams).length) flushParams();
    send({ type: "render" });
  };
  ws.onmessage = onMessage;
  ws.onclose = () => {
    setConnection("disconnected: retrying", "bad");
    setTimeout(connect, retry);
    retry = Math.min(8000, retry * 2);
  };
}

async function init() {
  const src = $("source");
  src.addEventListener("input", sourceEdited);
  src.addEventListener("scroll", syncScroll);
  src.addEventListener("keydown", (e) => {
    if (e.key === "Tab" && !e.shiftKey && !e.ctrlKey && !e.metaKey) {
      e.preventDefault();
      document.execCommand("insertText", false, "    ");
    }
  });
  document.addEventListener("keydown", (e) => {
    if ((e.ctrlKey || e.metaKey) && e.key === "s") { e.preventDefault(); save(); }
  });
  $("save").addEventListener("click", save);
  let st;
  try {
    const r = await fetch("/api/state");
    st = await r.json();
    if (!r.ok) throw new Error(st.error || r.statusText);
  } catch (err) {
    showMessage("cannot read the session: " + err.message);
    return;
  }
  shaderFile = st.shader_file;
  $("scene-name").textContent = st.scene;
  $("shader-file").textContent = st.shader_file;
  document.title = `beamsl: ${st.scene}`;
  src.value = st.source;
  showParams(st.params);
  showDiagnostics(st.diagnostics, st.message);
  connect();
}

function save() {
  clearTimeout(sourceTimer);
  flushParams();
  $("save-status").textContent = "saving…";
  // the latest text goes first, so that what is saved is what is on screen
  if (send({ type: "source", text: $("source").value })) send({ type: "save" });
}

init();
