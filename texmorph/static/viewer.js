// texmorph view: the Gaussians (and the mesh) of a morph at its recorded times, in WebGL 2.
// No network, no server: the scene arrives as a base64 string (texmorph/viewer.py writes it).
// TexmorphViewer.mount(element, base64) builds the canvas and the controls inside `element`.
(function () {
  "use strict";

  function decode(b64) {
    const bin = atob(b64);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out.buffer;
  }

  function parse(buf) {
    const magic = new TextDecoder().decode(new Uint8Array(buf, 0, 7));
    if (magic !== "TMVIEW1") throw new Error("not a texmorph viewer scene");
    const n = new DataView(buf).getUint32(8, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 12, n)));
    header.body = 12 + n;
    return header;
  }

  // ------------------------------------------------------------------ maths (column-major 4x4)
  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
  }
  function lookAt(eye, target, up) {
    let zx = eye[0] - target[0], zy = eye[1] - target[1], zz = eye[2] - target[2];
    let l = Math.hypot(zx, zy, zz); zx /= l; zy /= l; zz /= l;
    let xx = up[1] * zz - up[2] * zy, xy = up[2] * zx - up[0] * zz, xz = up[0] * zy - up[1] * zx;
    l = Math.hypot(xx, xy, xz) || 1; xx /= l; xy /= l; xz /= l;
    const yx = zy * xz - zz * xy, yy = zz * xx - zx * xz, yz = zx * xy - zy * xx;
    return new Float32Array([xx, yx, zx, 0, xy, yy, zy, 0, xz, yz, zz, 0,
      -(xx * eye[0] + xy * eye[1] + xz * eye[2]), -(yx * eye[0] + yy * eye[1] + yz * eye[2]),
      -(zx * eye[0] + zy * eye[1] + zz * eye[2]), 1]);
  }

  // ------------------------------------------------------------------ shaders
  const SPLAT_VS = `#version 300 es
precision highp float; precision highp int;
uniform highp sampler2D u_data;
uniform mat4 u_view, u_proj;
uniform vec2 u_focal, u_viewport;
in vec2 a_corner;
in uint a_index;
out vec4 v_color;
out vec2 v_pos;
vec4 fetch(int i, int w) { return texelFetch(u_data, ivec2(i % w, i / w), 0); }
void main() {
  int w = textureSize(u_data, 0).x;
  int i = int(a_index) * 4;
  vec4 t0 = fetch(i, w), t1 = fetch(i + 1, w), t2 = fetch(i + 2, w), t3 = fetch(i + 3, w);
  vec4 cam = u_view * vec4(t0.xyz, 1.0);
  vec4 clip = u_proj * cam;
  float z = -cam.z;
  if (z < 0.01 || abs(clip.x) > 1.3 * clip.w || abs(clip.y) > 1.3 * clip.w) { gl_Position = vec4(0.0, 0.0, 2.0, 1.0); return; }
  mat3 S = mat3(t0.w, t1.x, t1.y, t1.x, t1.z, t1.w, t1.y, t1.w, t2.x);
  mat3 J = mat3(u_focal.x / z, 0.0, 0.0, 0.0, u_focal.y / z, 0.0,
                u_focal.x * cam.x / (z * z), u_focal.y * cam.y / (z * z), 0.0);
  mat3 T = J * mat3(u_view);
  mat3 C = T * S * transpose(T);
  float a = C[0][0] + 0.3, b = C[0][1], c = C[1][1] + 0.3;
  float mid = 0.5 * (a + c), rad = length(vec2(0.5 * (a - c), b));
  float l1 = mid + rad, l2 = max(mid - rad, 0.1);
  vec2 dir = abs(b) > 1e-9 ? normalize(vec2(b, l1 - a)) : (a >= c ? vec2(1.0, 0.0) : vec2(0.0, 1.0));
  vec2 major = min(sqrt(2.0 * l1), 1024.0) * dir;
  vec2 minor = min(sqrt(2.0 * l2), 1024.0) * vec2(dir.y, -dir.x);
  vec2 ndc = clip.xy / clip.w;
  vec2 off = (a_corner.x * major + a_corner.y * minor) * 2.0 / u_viewport;
  gl_Position = vec4(ndc + off, clip.z / clip.w, 1.0);
  v_color = vec4(t2.yzw, t3.x);
  v_pos = a_corner;
}`;
  const SPLAT_FS = `#version 300 es
precision highp float;
in vec4 v_color; in vec2 v_pos;
out vec4 color;
void main() {
  float A = -dot(v_pos, v_pos);
  if (A < -4.0) discard;
  float B = exp(A) * v_color.a;
  if (B < 1.0 / 255.0) discard;
  color = vec4(B * v_color.rgb, B);
}`;
  const MESH_VS = `#version 300 es
uniform mat4 u_view, u_proj;
in vec3 a_pos; in vec3 a_rgb;
out vec3 v_rgb;
void main() { gl_Position = u_proj * u_view * vec4(a_pos, 1.0); gl_PointSize = 3.0; v_rgb = a_rgb; }`;
  const MESH_FS = `#version 300 es
precision highp float;
in vec3 v_rgb; out vec4 color;
void main() { color = vec4(v_rgb, 1.0); }`;

  function program(gl, vs, fs) {
    const p = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(p, s);
    }
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }

  // ------------------------------------------------------------------ data of one recorded time
  function gaussiansOf(buf, h, g) {
    const at = e => h.body + e.offset;
    const pos = new Uint16Array(buf, at(g.position), g.n * 3);
    const rgba = new Uint8Array(buf, at(g.rgba), g.n * 4);
    const sc = new Uint8Array(buf, at(g.scale), g.n * 3);
    const rot = new Uint8Array(buf, at(g.rotation), g.n * 4);
    const [lo, hi] = h.box, [slo, shi] = h.log_scale;
    const W = 4096, rows = Math.ceil(g.n * 4 / W);
    const tex = new Float32Array(W * rows * 4);
    const centers = new Float32Array(g.n * 3);
    for (let i = 0; i < g.n; i++) {
      const p = [0, 1, 2].map(d => lo[d] + pos[3 * i + d] / 65535 * (hi[d] - lo[d]));
      const s = [0, 1, 2].map(d => Math.exp(slo + sc[3 * i + d] / 255 * (shi - slo)));
      let w = rot[4 * i] / 127.5 - 1, x = rot[4 * i + 1] / 127.5 - 1, y = rot[4 * i + 2] / 127.5 - 1,
        z = rot[4 * i + 3] / 127.5 - 1;
      const l = Math.hypot(w, x, y, z) || 1; w /= l; x /= l; y /= l; z /= l;
      const R = [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];  // row-major
      const M = R.map((r, k) => r * s[k % 3]);  // R diag(s)
      const cov = (r, c) => M[3 * r] * M[3 * c] + M[3 * r + 1] * M[3 * c + 1] + M[3 * r + 2] * M[3 * c + 2];
      const o = 16 * i;
      tex.set([p[0], p[1], p[2], cov(0, 0), cov(0, 1), cov(0, 2), cov(1, 1), cov(1, 2), cov(2, 2),
        rgba[4 * i] / 255, rgba[4 * i + 1] / 255, rgba[4 * i + 2] / 255, rgba[4 * i + 3] / 255, 0, 0, 0], o);
      centers.set(p, 3 * i);
    }
    return {n: g.n, tex, rows, width: W, centers};
  }

  function meshOf(buf, h, m) {
    const at = e => h.body + e.offset;
    const q = new Uint16Array(buf, at(m.position), m.vertices * 3);
    const rgb = new Uint8Array(buf, at(m.rgb), m.vertices * 3);
    const [lo, hi] = h.box;
    const pos = new Float32Array(m.vertices * 3);
    for (let i = 0; i < pos.length; i++) pos[i] = lo[i % 3] + q[i] / 65535 * (hi[i % 3] - lo[i % 3]);
    const index = m.index ? new Uint32Array(buf, at(m.index), m.faces * 3) : null;
    return {pos, rgb, index, vertices: m.vertices, faces: m.faces};
  }

  // ------------------------------------------------------------------ the viewer
  function mount(host, b64) {
    const buf = decode(b64);
    const h = parse(buf);
    const K = h.frames.length;
    host.classList.add("tmv");
    host.innerHTML = "";
    const canvas = document.createElement("canvas");
    canvas.width = 640; canvas.height = 480;
    canvas.setAttribute("aria-label", "3D view of the morph; drag to turn, wheel to zoom");
    const bar = document.createElement("div");
    bar.className = "tmv-controls";
    const hasG = h.frames.some(f => f.gaussians), hasM = h.frames.some(f => f.mesh);
    bar.innerHTML = `<button type="button" class="tmv-play">Play</button>
<input type="range" class="tmv-t" min="0" max="${K - 1}" step="1" value="0" aria-label="time index">
<span class="tmv-tlabel"></span>
<label><input type="checkbox" class="tmv-gs"${hasG ? " checked" : " disabled"}> Gaussians</label>
<label><input type="checkbox" class="tmv-mesh"${hasM ? (hasG ? "" : " checked") : " disabled"}> mesh</label>
<span class="tmv-info"></span>`;
    host.appendChild(canvas);
    host.appendChild(bar);
    const $ = sel => bar.querySelector(sel);
    const gl = canvas.getContext("webgl2", {antialias: true, premultipliedAlpha: true, preserveDrawingBuffer: true});
    if (!gl) {
      $(".tmv-info").textContent = "This viewer needs WebGL 2, which this browser does not offer.";
      host.dataset.ready = "no-webgl";
      return null;
    }
    const splat = program(gl, SPLAT_VS, SPLAT_FS), flat = program(gl, MESH_VS, MESH_FS);
    const quad = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-2, -2, 2, -2, 2, 2, -2, 2]), gl.STATIC_DRAW);
    const order = gl.createBuffer();
    const splatVao = gl.createVertexArray();
    gl.bindVertexArray(splatVao);
    let loc = gl.getAttribLocation(splat, "a_corner");
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
    loc = gl.getAttribLocation(splat, "a_index");
    gl.bindBuffer(gl.ARRAY_BUFFER, order);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribIPointer(loc, 1, gl.UNSIGNED_INT, 0, 0);
    gl.vertexAttribDivisor(loc, 1);
    gl.bindVertexArray(null);
    const tex = gl.createTexture();

    const cache = new Map();
    function frame(k) {
      if (cache.has(k)) return cache.get(k);
      const f = h.frames[k], out = {};
      if (f.gaussians) out.g = gaussiansOf(buf, h, f.gaussians);
      if (f.mesh) {
        const m = meshOf(buf, h, f.mesh);
        const vao = gl.createVertexArray();
        gl.bindVertexArray(vao);
        const pb = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, pb);
        gl.bufferData(gl.ARRAY_BUFFER, m.pos, gl.STATIC_DRAW);
        let l = gl.getAttribLocation(flat, "a_pos"); gl.enableVertexAttribArray(l);
        gl.vertexAttribPointer(l, 3, gl.FLOAT, false, 0, 0);
        const cb = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, cb);
        gl.bufferData(gl.ARRAY_BUFFER, m.rgb, gl.STATIC_DRAW);
        l = gl.getAttribLocation(flat, "a_rgb"); gl.enableVertexAttribArray(l);
        gl.vertexAttribPointer(l, 3, gl.UNSIGNED_BYTE, true, 0, 0);
        if (m.index) {
          const ib = gl.createBuffer(); gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
          gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, m.index, gl.STATIC_DRAW);
        }
        gl.bindVertexArray(null);
        out.m = {vao, count: m.index ? m.faces * 3 : m.vertices, points: !m.index, faces: m.faces,
          vertices: m.vertices};
      }
      if (cache.size > 24) cache.delete(cache.keys().next().value);
      cache.set(k, out);
      return out;
    }

    // camera: orbit about the centre of the box, +Z up
    const lo = h.box[0], hi = h.box[1];
    const target = [0, 1, 2].map(d => 0.5 * (lo[d] + hi[d]));
    const radius0 = 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
    const fovy = 40 * Math.PI / 180;
    const cam = {az: -Math.PI / 2 + 0.6, el: 0.35, dist: 0.9 * radius0 / Math.sin(fovy / 2)};
    const state = {k: 0, playing: false, dir: 1, uploaded: -1, sortedFor: "", showG: hasG, showM: hasM && !hasG};
    const bg = h.background || [1, 1, 1];

    function matrices() {
      const w = canvas.width, hgt = canvas.height;
      const ce = Math.cos(cam.el);
      const eye = [target[0] + cam.dist * ce * Math.cos(cam.az), target[1] + cam.dist * ce * Math.sin(cam.az),
        target[2] + cam.dist * Math.sin(cam.el)];
      const view = lookAt(eye, target, [0, 0, 1]);
      const proj = perspective(fovy, w / hgt, Math.max(1e-3, cam.dist - 4 * radius0), cam.dist + 4 * radius0);
      return {view, proj, focal: [proj[0] * w / 2, proj[5] * hgt / 2]};
    }

    function sortSplats(g, view) {
      const n = g.n, depth = new Float32Array(n);
      let mn = Infinity, mx = -Infinity;
      for (let i = 0; i < n; i++) {
        const z = view[2] * g.centers[3 * i] + view[6] * g.centers[3 * i + 1] + view[10] * g.centers[3 * i + 2];
        depth[i] = z; if (z < mn) mn = z; if (z > mx) mx = z;
      }
      const B = 65536, counts = new Uint32Array(B), keys = new Uint32Array(n), scale = (B - 1) / ((mx - mn) || 1);
      for (let i = 0; i < n; i++) { keys[i] = ((depth[i] - mn) * scale) | 0; counts[keys[i]]++; }
      for (let b = 1; b < B; b++) counts[b] += counts[b - 1];
      const idx = new Uint32Array(n);
      for (let i = n - 1; i >= 0; i--) idx[--counts[keys[i]]] = i;  // ascending view z: farthest first
      return idx;
    }

    function draw() {
      const rect = canvas.getBoundingClientRect();
      const dpr = Math.min(window.devicePixelRatio || 1, 2);
      const W = Math.max(64, Math.round((rect.width || 640) * dpr)), H = Math.max(48, Math.round((rect.height || 480) * dpr));
      if (canvas.width !== W || canvas.height !== H) { canvas.width = W; canvas.height = H; state.sortedFor = ""; }
      gl.viewport(0, 0, W, H);
      gl.clearColor(bg[0], bg[1], bg[2], 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      const {view, proj, focal} = matrices();
      const f = frame(state.k);
      gl.enable(gl.DEPTH_TEST);
      if (state.showM && f.m) {
        gl.disable(gl.BLEND); gl.depthMask(true);
        gl.useProgram(flat);
        gl.uniformMatrix4fv(gl.getUniformLocation(flat, "u_view"), false, view);
        gl.uniformMatrix4fv(gl.getUniformLocation(flat, "u_proj"), false, proj);
        gl.bindVertexArray(f.m.vao);
        if (f.m.points) gl.drawArrays(gl.POINTS, 0, f.m.count);
        else gl.drawElements(gl.TRIANGLES, f.m.count, gl.UNSIGNED_INT, 0);
      }
      if (state.showG && f.g) {
        const g = f.g;
        gl.bindTexture(gl.TEXTURE_2D, tex);
        if (state.uploaded !== state.k) {
          gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, g.width, g.rows, 0, gl.RGBA, gl.FLOAT, g.tex);
          gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
          gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
          state.uploaded = state.k; state.sortedFor = "";
        }
        const key = `${cam.az},${cam.el},${cam.dist},${state.k}`;
        if (state.sortedFor !== key) {
          gl.bindBuffer(gl.ARRAY_BUFFER, order);
          gl.bufferData(gl.ARRAY_BUFFER, sortSplats(g, view), gl.DYNAMIC_DRAW);
          state.sortedFor = key;
        }
        gl.enable(gl.BLEND); gl.blendFunc(gl.ONE, gl.ONE_MINUS_SRC_ALPHA); gl.depthMask(false);
        gl.useProgram(splat);
        gl.uniformMatrix4fv(gl.getUniformLocation(splat, "u_view"), false, view);
        gl.uniformMatrix4fv(gl.getUniformLocation(splat, "u_proj"), false, proj);
        gl.uniform2f(gl.getUniformLocation(splat, "u_focal"), focal[0], focal[1]);
        gl.uniform2f(gl.getUniformLocation(splat, "u_viewport"), W, H);
        gl.uniform1i(gl.getUniformLocation(splat, "u_data"), 0);
        gl.bindVertexArray(splatVao);
        gl.drawArraysInstanced(gl.TRIANGLE_FAN, 0, 4, g.n);
        gl.depthMask(true);
      }
      gl.bindVertexArray(null);
      const fr = h.frames[state.k];
      $(".tmv-tlabel").textContent = `t = ${fr.t.toFixed(2)} (${state.k + 1} of ${K})`;
      const parts = [];
      if (fr.gaussians) parts.push(`${fr.gaussians.n.toLocaleString("en")} Gaussians`);
      if (fr.mesh) parts.push(fr.mesh.faces ? `mesh of ${fr.mesh.faces.toLocaleString("en")} triangles`
        : `${fr.mesh.vertices.toLocaleString("en")} points`);
      $(".tmv-info").textContent = parts.join(" · ") + (h.notes && h.notes.length ? ` (${h.notes.join("; ")})` : "");
      host.dataset.k = String(state.k);
      host.dataset.ready = "true";
    }

    let pending = false;
    function redraw() {
      if (pending) return;
      pending = true;
      requestAnimationFrame(() => { pending = false; draw(); });
    }
    function setK(k) {
      state.k = Math.max(0, Math.min(K - 1, k));
      $(".tmv-t").value = String(state.k);
      redraw();
    }
    $(".tmv-t").addEventListener("input", e => setK(Number(e.target.value)));
    $(".tmv-gs").addEventListener("change", e => { state.showG = e.target.checked; redraw(); });
    $(".tmv-mesh").addEventListener("change", e => { state.showM = e.target.checked; redraw(); });
    let timer = null;
    function play(on) {
      state.playing = on;
      $(".tmv-play").textContent = on ? "Pause" : "Play";
      if (timer) { clearInterval(timer); timer = null; }
      if (on) timer = setInterval(() => {
        if (state.k + state.dir > K - 1 || state.k + state.dir < 0) state.dir = -state.dir;
        setK(state.k + state.dir);
      }, 350);
    }
    $(".tmv-play").addEventListener("click", () => play(!state.playing));
    let drag = null;
    canvas.addEventListener("pointerdown", e => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointermove", e => {
      if (!drag) return;
      cam.az -= (e.clientX - drag[0]) * 0.01;
      cam.el = Math.max(-1.5, Math.min(1.5, cam.el + (e.clientY - drag[1]) * 0.01));
      drag = [e.clientX, e.clientY];
      redraw();
    });
    canvas.addEventListener("pointerup", () => { drag = null; });
    canvas.addEventListener("wheel", e => {
      e.preventDefault();
      cam.dist = Math.max(0.2 * radius0, Math.min(20 * radius0, cam.dist * Math.exp(e.deltaY * 0.001)));
      redraw();
    }, {passive: false});
    host.tabIndex = 0;
    host.addEventListener("keydown", e => {
      if (e.key === " ") { e.preventDefault(); play(!state.playing); }
      else if (e.key === "ArrowRight") setK(state.k + 1);
      else if (e.key === "ArrowLeft") setK(state.k - 1);
    });
    window.addEventListener("resize", redraw);
    const m = /[#&]k=(\d+)/.exec(window.location.hash);
    setK(m ? Number(m[1]) : 0);
    const api = {setK, play, draw, get k() { return state.k; }, frames: K, camera: cam};
    host.texmorphViewer = api;
    return api;
  }

  // a host element with data-src (a .js file registering TEXMORPH_SCENES[data-key]) loads on demand
  function lazy(host) {
    const btn = host.querySelector(".tmv-load");
    if (!btn) return;
    btn.addEventListener("click", () => {
      btn.disabled = true;
      btn.textContent = "Loading...";
      const s = document.createElement("script");
      s.src = host.dataset.src;
      s.onload = () => mount(host, window.TEXMORPH_SCENES[host.dataset.key]);
      s.onerror = () => { btn.textContent = "The viewer's data file is missing"; };
      document.head.appendChild(s);
    });
  }
  window.TexmorphViewer = {mount, lazy};
  document.addEventListener("DOMContentLoaded", () => document.querySelectorAll(".tmv-host[data-src]").forEach(lazy));
})();
