// texmorph study: a two-alternative forced-choice study that runs from plain files (no server).
// The trials come from study-data.js (window.TEXMORPH_STUDY); the participant's id seeds the order
// of the trials and the sides; the answers download as JSON at the end.
(function () {
  "use strict";
  const S = window.TEXMORPH_STUDY;

  function hash(str) {  // FNV-1a, 32 bits
    let h = 0x811c9dc5;
    for (let i = 0; i < str.length; i++) { h ^= str.charCodeAt(i); h = Math.imul(h, 0x01000193) >>> 0; }
    return h >>> 0;
  }
  function rng(seed) {  // mulberry32
    let a = seed >>> 0;
    return function () {
      a = (a + 0x6D2B79F5) >>> 0;
      let t = a;
      t = Math.imul(t ^ (t >>> 15), t | 1);
      t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
      return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
    };
  }
  function shuffle(list, r) {
    for (let i = list.length - 1; i > 0; i--) { const j = Math.floor(r() * (i + 1)); [list[i], list[j]] = [list[j], list[i]]; }
    return list;
  }

  // The sequence a participant sees: every trial once (random order, random sides), the repeated
  // trials again in the second half with the sides swapped, attention checks at random places.
  function sequence(pid) {
    const r = rng(hash(S.id + "\u0000" + pid));
    const first = shuffle(S.trials.map(t => {
      const swap = r() < 0.5;
      return {kind: "trial", trial: t.id, left: swap ? t.b : t.a, right: swap ? t.a : t.b,
        media: {[t.a]: t.media[t.a], [t.b]: t.media[t.b]}};
    }), r);
    const seq = first.slice();
    const half = Math.ceil(seq.length / 2);
    for (const id of S.repeats) {
      const orig = first.find(x => x.trial === id);
      const at = Math.max(seq.indexOf(orig) + 2, half + Math.floor(r() * (seq.length - half + 1)));
      seq.splice(Math.min(at, seq.length), 0, {kind: "repeat", trial: id, left: orig.right, right: orig.left,
        media: orig.media});
    }
    for (const c of S.checks) {
      const swap = r() < 0.5;
      const item = {kind: "check", trial: c.id, left: swap ? "frozen" : c.system, right: swap ? c.system : "frozen",
        media: {[c.system]: c.morph, frozen: c.frozen}};
      seq.splice(1 + Math.floor(r() * seq.length), 0, item);
    }
    return seq;
  }

  const root = () => document.getElementById("study");
  const esc = s => String(s).replace(/[&<>"']/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
  const state = {pid: "", seq: [], i: 0, answers: [], started: "", shownAt: 0};

  function welcome() {
    const m = /[?&]pid=([^&#]+)/.exec(window.location.search);
    root().innerHTML = `<h1>${esc(S.title)}</h1>
<p>You will see pairs of <b>morphs</b>: animations in which one object turns into another while the camera circles it.
For each pair, answer every question by choosing the left or the right animation. There are no right answers except
one: a picture that does not change from one object to the other is not a morph, and loses on every question.</p>
<dl class="criteria">${S.criteria.map(c => `<dt>${esc(c.question)}</dt><dd>${esc(c.hint)}</dd>`).join("")}</dl>
<p class="note">${S.trials.length + S.repeats.length + S.checks.length} comparisons, a few seconds each. Nothing is
sent anywhere: at the end your answers download as a file, which you send back.</p>
<p><label>Your participant id: <input type="text" id="pid" autocomplete="off" value="${m ? esc(decodeURIComponent(m[1])) : ""}"></label></p>
<div class="actions"><button type="button" id="start">Start</button></div>`;
    const input = document.getElementById("pid"), start = document.getElementById("start");
    const check = () => { start.disabled = !input.value.trim(); };
    input.addEventListener("input", check); check();
    start.addEventListener("click", () => {
      state.pid = input.value.trim();
      state.seq = sequence(state.pid);
      state.started = new Date().toISOString();
      state.i = 0;
      show();
    });
  }

  function show() {
    const t = state.seq[state.i];
    const n = state.seq.length;
    root().innerHTML = `<div class="progress"><span>Comparison ${state.i + 1} of ${n}</span><div class="bar"><span style="width:${100 * state.i / n}%"></span></div></div>
<div class="pair"><div class="side"><img src="${esc(t.media[t.left])}" alt="left morph" id="img-left"><div class="name">Left</div></div>
<div class="side"><img src="${esc(t.media[t.right])}" alt="right morph" id="img-right"><div class="name">Right</div></div></div>
<form id="answers">${S.criteria.map(c => `<div class="question" data-criterion="${esc(c.id)}"><span>${esc(c.question)}</span>
<label><input type="radio" name="${esc(c.id)}" value="left">Left</label><label><input type="radio" name="${esc(c.id)}" value="right">Right</label>
<span class="hint">${esc(c.hint)}</span></div>`).join("")}</form>
<div class="actions"><button type="button" id="next" disabled>${state.i + 1 < n ? "Next" : "Finish"}</button>
<span class="note">Answer every question to go on.</span></div>`;
    state.shownAt = performance.now();
    const form = document.getElementById("answers"), next = document.getElementById("next");
    const choices = () => Object.fromEntries(S.criteria.map(c => [c.id, (form.querySelector(`input[name="${c.id}"]:checked`) || {}).value]));
    form.addEventListener("change", () => { next.disabled = Object.values(choices()).some(v => !v); });
    next.addEventListener("click", () => {
      state.answers.push({kind: t.kind, trial: t.trial, left: t.left, right: t.right, choices: choices(),
        ms: Math.round(performance.now() - state.shownAt), position: state.i});
      state.i += 1;
      if (state.i < n) show(); else finish();
    });
    document.body.dataset.trial = String(state.i);
    document.body.dataset.kind = t.kind;
  }

  function finish() {
    const doc = {format: "texmorph-study-answers", format_version: 1, study: S.id, study_sha256: S.sha256,
      participant: state.pid, started: state.started, finished: new Date().toISOString(),
      user_agent: navigator.userAgent, answers: state.answers};
    const text = JSON.stringify(doc, null, 1);
    const name = "answers-" + state.pid.replace(/[^A-Za-z0-9_-]+/g, "_").slice(0, 60) + ".json";
    const url = URL.createObjectURL(new Blob([text], {type: "application/json"}));
    root().innerHTML = `<h1>Thank you</h1>
<p>Your answers are ready. Download them and send the file <code>${esc(name)}</code> to the person who sent you the study.</p>
<div class="actions"><a id="download" download="${esc(name)}" href="${url}"><button type="button">Download answers</button></a></div>
<p class="note">If the download does not start, copy the text below into a file named ${esc(name)}.</p>
<textarea readonly id="answers-text">${esc(text)}</textarea>`;
    document.getElementById("download").click();
    document.body.dataset.done = "true";
  }

  document.addEventListener("DOMContentLoaded", () => {
    if (!S) { root().textContent = "study-data.js is missing: this folder is not a complete texmorph study."; return; }
    welcome();
  });
})();
