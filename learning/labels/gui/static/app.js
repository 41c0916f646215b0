// legnav label gui: one request per keypress, serialised, each answered only once saved.
"use strict";

const KEYS = {
  w: "forward", arrowup: "forward",
  s: "backward", arrowdown: "backward",
  a: "left", arrowleft: "left",
  d: "right", arrowright: "right",
  x: "stay", " ": "stay",
};
let state = null;       // from /api/state
let pos = 0;            // position of the step shown
let chain = Promise.resolve();
let saves = 0;

const $ = (id) => document.getElementById(id);

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  const r = await fetch(path, opts);
  if (!r.ok) throw new Error(`${path}: ${r.status} ${await r.text()}`);
  return r.json();
}

function labelable(p) { return p >= 0 && p < state.steps.length - 1; }

function firstUnlabelled(from) {
  const n = state.steps.length;
  for (let k = 0; k < n; k++) {
    const p = (from + k) % n;
    if (labelable(p) && !state.steps[p].gui) return p;
  }
  return null;
}

function frames(el, p) {
  el.innerHTML = "";
  el.style.setProperty("--cams", Math.max(1, state.cameras.length));
  if (p >= state.steps.length) { el.innerHTML = '<div class="missing">last step: no next</div>'; return; }
  for (const cam of state.cameras) {
    const fig = document.createElement("figure");
    if (state.steps[p].cameras.includes(cam)) {
      const img = document.createElement("img");
      img.src = `/api/frame/${p}/${cam}?v=${state.token}`;
      img.alt = `${cam} at step ${state.steps[p].index}`;
      fig.appendChild(img);
    } else {
      fig.innerHTML = '<div class="missing">no frame</div>';
    }
    const cap = document.createElement("figcaption");
    cap.textContent = cam;
    fig.appendChild(cap);
    el.appendChild(fig);
  }
}

function renderProgress() {
  const g = state.progress;
  $("counts").textContent =
    `${g.labelled} / ${g.labelable} labelled · ${g.prefilled} pre-filled · ${g.disagreements} disagreement(s)`;
  $("fill").style.width = `${g.labelable ? (100 * g.labelled) / g.labelable : 100}%`;
}

function cellClass(s) {
  let c = "cell";
  if (s.disagree) c += " disagree";
  else if (s.gui) c += " labelled";
  else if (s.prefill) c += " prefilled";
  if (s.last) c += " last";
  return c;
}

function renderTimeline() {
  const tl = $("timeline");
  if (tl.children.length !== state.steps.length) {
    tl.innerHTML = "";
    state.steps.forEach((s, p) => {
      const c = document.createElement("div");
      c.dataset.pos = p;
      c.onclick = () => go(p);
      tl.appendChild(c);
    });
  }
  state.steps.forEach((s, p) => {
    const c = tl.children[p];
    c.className = cellClass(s) + (p === pos ? " current" : "");
    c.dataset.gui = s.gui || "";
    c.title = `step ${s.index}: ${s.gui || (s.prefill ? s.prefill + " (pre-fill)" : "unlabelled")}`;
  });
}

function render() {
  const s = state.steps[pos];
  document.body.dataset.pos = pos;
  $("now-title").textContent = `step ${s.index}  (${pos + 1} of ${state.steps.length})`;
  $("next-title").textContent = pos + 1 < state.steps.length ? `next: step ${state.steps[pos + 1].index}` : "next";
  frames($("now"), pos);
  frames($("next"), pos + 1);
  const parts = [];
  parts.push(`label: <b id="gui-label">${s.gui ? s.gui.toUpperCase() : "—"}</b>`);
  for (const [src, a] of Object.entries(s.auto)) {
    parts.push(`<span class="badge src">${src.toUpperCase()} ${a.action} ${a.confidence.toFixed(2)}</span>`);
  }
  if (s.own) parts.push(`<span class="badge src">log (${s.own.source}) ${s.own.action}</span>`);
  if (s.disagree) parts.push('<span class="badge disagree" id="disagree">disagreement</span>');
  if (s.last) parts.push('<span class="badge src">last step: nothing follows, no label needed</span>');
  $("current").innerHTML = parts.join(" ");
  const bt = $("buttons");
  bt.innerHTML = "";
  for (const a of state.actions) {
    const b = document.createElement("button");
    b.textContent = a;
    b.dataset.action = a;
    if (s.gui === a) b.className = "gui";
    else if (!s.gui && s.prefill === a) b.className = "prefill";
    b.onclick = () => label(a);
    bt.appendChild(b);
  }
  renderProgress();
  renderTimeline();
  // Warm the cache for the step after next.
  if (pos + 2 < state.steps.length) for (const cam of state.steps[pos + 2].cameras) new Image().src = `/api/frame/${pos + 2}/${cam}?v=${state.token}`;
}

function go(p) {
  if (p < 0 || p >= state.steps.length) return;
  pos = p;
  render();
}

function status(text, cls) {
  const el = $("saved");
  el.textContent = text;
  el.className = cls || "";
  el.dataset.saved = saves;
}

function enqueue(job) {
  chain = chain.then(job).catch((e) => status(`NOT saved: ${e.message}`, "err"));
  return chain;
}

function label(action) {
  if (!labelable(pos)) { status("the last step needs no label", "err"); return; }
  const p = pos;
  state.steps[p].gui = action;  // optimistic; replaced by the server's answer
  if (labelable(p + 1)) pos = p + 1;
  render();
  status("saving…");
  enqueue(async () => {
    const r = await api("/api/label", { pos: p, action });
    state.steps[p] = r.step;
    state.progress = r.progress;
    saves += 1;
    status(`saved: step ${r.step.index} = ${action}`, "ok");
    render();
  });
}

function undo() {
  status("undoing…");
  enqueue(async () => {
    const r = await api("/api/undo", {});
    state.progress = r.progress;
    if (r.pos === null) { status("nothing to undo"); return; }
    state.steps[r.pos] = r.step;
    saves += 1;
    pos = r.pos;
    status(`undone: step ${r.step.index}`, "ok");
    render();
  });
}

document.addEventListener("keydown", (ev) => {
  if (!state || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  const k = ev.key.toLowerCase();
  if (k in KEYS) { ev.preventDefault(); label(KEYS[k]); return; }
  switch (k) {
    case "enter": {
      ev.preventDefault();
      const s = state.steps[pos];
      if (s.prefill) label(s.prefill); else status("no pre-fill for this step", "err");
      break;
    }
    case "z": case "backspace": ev.preventDefault(); undo(); break;
    case "n": { const p = firstUnlabelled(pos + 1); if (p === null) status("every step is labelled", "ok"); else go(p); break; }
    case "j": case "pagedown": case "]": ev.preventDefault(); go(pos + 1); break;
    case "k": case "pageup": case "[": ev.preventDefault(); go(pos - 1); break;
    case "home": go(0); break;
    case "end": go(state.steps.length - 1); break;
  }
});

(async () => {
  try {
    state = await api("/api/state");
  } catch (e) { status(`cannot load: ${e.message}`, "err"); return; }
  $("log").textContent = `${state.log} → ${state.sidecar}`;
  const p = firstUnlabelled(0);
  pos = p === null ? 0 : p;
  document.body.dataset.ready = "1";
  status("ready");
  render();
})();
