// adaptive_rb HTML replay: loads the meshcat scene and draws the run's signals on <canvas>
// axes with a cursor at meshcat's animation time (viewer.animator.time, the value of the
// "Animations" time slider). No network, no library besides meshcat's bundled viewer.
// Clicking or dragging on an axis seeks the animation there.
(function () {
  "use strict";
  var AXIS_HEIGHT = 96;           // CSS px per axis, whatever the number of joints
  var MARGIN = {left: 62, right: 8, top: 16, bottom: 16};
  var COLORS = {e: "#1f77b4", s: "#1f77b4", F: "#000000", u: "#1f77b4", tau: "#ff7f0e"};

  function b64bytes(text) {
    var bin = atob(text), out = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) { out[i] = bin.charCodeAt(i); }
    return out;
  }
  function f32(text) { var b = b64bytes(text); return new Float32Array(b.buffer, b.byteOffset, b.byteLength / 4); }

  function inflate(bytes) {  // gzip -> Uint8Array (the browser's own DecompressionStream)
    if (!bytes.length) { return Promise.resolve(bytes); }
    if (typeof DecompressionStream === "undefined") {
      return Promise.reject(new Error("this browser has no DecompressionStream (gzip); use a current Chrome, Firefox or Safari"));
    }
    var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    return new Response(stream).arrayBuffer().then(function (buf) { return new Uint8Array(buf); });
  }

  function frames(bytes) {  // uint32 little-endian length + msgpack, repeated
    var out = [], off = 0, view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
    while (off + 4 <= bytes.length) {
      var n = view.getUint32(off, true); off += 4;
      out.push(bytes.subarray(off, off + n)); off += n;
    }
    return out;
  }

  function block(id) {
    var el = document.getElementById(id);
    var text = el ? el.textContent.trim() : "";
    return inflate(text ? b64bytes(text) : new Uint8Array(0));
  }

  function split(path) { return path.split("/").filter(function (p) { return p.length; }); }

  function shareGhost(viewer, shared) {
    // the reference ghost reuses the robot's geometry (sent once) with its own translucent material
    var THREE = MeshCat.THREE;
    shared.pairs.forEach(function (pair) {
      var src = viewer.scene_tree.find(split(pair[1]).concat(["<object>"])).object;
      if (!src || !src.isMesh) { return; }
      var c = shared.color;
      var material = new THREE.MeshPhongMaterial({
        color: new THREE.Color(c[0], c[1], c[2]), transparent: true, opacity: c[3], depthWrite: false});
      var copy = new THREE.Mesh(src.geometry, material);
      copy.matrix.copy(src.matrix);
      copy.matrix.decompose(copy.position, copy.quaternion, copy.scale);
      copy.name = "<object>";
      viewer.scene_tree.find(split(pair[0]).concat(["<object>"])).set_object(copy);
    });
  }

  // ------------------------------------------------------------------ plots
  function niceTicks(lo, hi, count) {
    var span = hi - lo;
    if (!(span > 0)) { return [lo]; }
    var step = Math.pow(10, Math.floor(Math.log10(span / count)));
    var err = span / count / step;
    step *= err >= 7.5 ? 10 : err >= 3.5 ? 5 : err >= 1.5 ? 2 : 1;
    var ticks = [];
    for (var v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) { ticks.push(Math.abs(v) < 1e-12 * span ? 0 : v); }
    return ticks;
  }
  function fmt(v) {
    var a = Math.abs(v);
    if (a === 0) { return "0"; }
    if (a >= 1e4 || a < 1e-3) { return v.toExponential(0); }
    return String(+v.toPrecision(3));
  }

  function Axis(container, spec, data) {
    this.spec = spec; this.data = data;
    var wrap = document.createElement("div");
    wrap.className = "axis";
    this.canvas = document.createElement("canvas");
    this.canvas.className = "replay-axis";
    this.canvas.dataset.joint = spec.joint; this.canvas.dataset.signal = spec.signal;
    this.canvas.style.height = AXIS_HEIGHT + "px";
    wrap.appendChild(this.canvas);
    container.appendChild(wrap);
    this.wrap = wrap;
    this.base = null;
    var self = this;
    function seek(ev) {
      if (ev.type === "mousemove" && !(ev.buttons & 1)) { return; }
      var r = self.canvas.getBoundingClientRect();
      var t = self.x2t(ev.clientX - r.left);
      if (window.replay && window.replay.seek) { window.replay.seek(t); }
    }
    this.canvas.addEventListener("mousedown", seek);
    this.canvas.addEventListener("mousemove", seek);
  }
  Axis.prototype.layout = function () {
    var dpr = window.devicePixelRatio || 1;
    var w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    if (w < 10) { return; }
    this.w = w; this.h = h; this.dpr = dpr;
    this.canvas.width = Math.round(w * dpr); this.canvas.height = Math.round(h * dpr);
    this.draw();
  };
  Axis.prototype.t2x = function (t) { return MARGIN.left + (t - this.data.t0) / (this.data.t1 - this.data.t0) * (this.w - MARGIN.left - MARGIN.right); };
  Axis.prototype.x2t = function (x) { return this.data.t0 + (x - MARGIN.left) / (this.w - MARGIN.left - MARGIN.right) * (this.data.t1 - this.data.t0); };
  Axis.prototype.y = function (v) {
    var s = this.spec, lo = s.lo, hi = s.hi;
    if (s.log) { v = Math.log10(Math.max(v, s.floor)); lo = Math.log10(lo); hi = Math.log10(hi); }
    return MARGIN.top + (1 - (v - lo) / (hi - lo)) * (this.h - MARGIN.top - MARGIN.bottom);
  };
  Axis.prototype.draw = function () {
    var ctx = this.canvas.getContext("2d"), s = this.spec, d = this.data, self = this;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.clearRect(0, 0, this.w, this.h);
    ctx.font = "10px sans-serif"; ctx.fillStyle = "#333"; ctx.strokeStyle = "#ddd"; ctx.lineWidth = 1;
    var x0 = MARGIN.left, x1 = this.w - MARGIN.right, y0 = MARGIN.top, y1 = this.h - MARGIN.bottom;
    if (d.transient > d.t0) { ctx.fillStyle = "#eee"; ctx.fillRect(x0, y0, this.t2x(Math.min(d.transient, d.t1)) - x0, y1 - y0); }
    ctx.fillStyle = "#333";
    // y ticks
    var ticks;
    if (s.log) {
      ticks = [];
      for (var p = Math.ceil(Math.log10(s.lo)); p <= Math.floor(Math.log10(s.hi)); p++) { ticks.push(Math.pow(10, p)); }
      if (ticks.length > 4) { var k = Math.ceil(ticks.length / 4); ticks = ticks.filter(function (_, i) { return i % k === 0; }); }
    } else { ticks = niceTicks(s.lo, s.hi, 3); }
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    ticks.forEach(function (v) {
      var y = self.y(v);
      ctx.beginPath(); ctx.moveTo(x0, y); ctx.lineTo(x1, y); ctx.stroke();
      ctx.fillText(fmt(v), x0 - 3, y);
    });
    // x ticks
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    niceTicks(d.t0, d.t1, 6).forEach(function (t) {
      var x = self.t2x(t);
      ctx.beginPath(); ctx.moveTo(x, y0); ctx.lineTo(x, y1); ctx.stroke();
      ctx.fillText(fmt(t), x, y1 + 2);
    });
    ctx.strokeStyle = "#888"; ctx.strokeRect(x0, y0, x1 - x0, y1 - y0);
    // label
    ctx.textAlign = "left"; ctx.textBaseline = "top"; ctx.fillStyle = "#000"; ctx.font = "11px sans-serif";
    ctx.fillText(s.label, x0 + 2, 2);
    ctx.save();
    ctx.beginPath(); ctx.rect(x0, y0, x1 - x0, y1 - y0); ctx.clip();
    s.series.forEach(function (ser) {
      var lo = ser.lo, hi = ser.hi, t = d.t, n = t.length;
      ctx.strokeStyle = ser.color; ctx.fillStyle = ser.color; ctx.lineWidth = ser.dash ? 1.4 : 1;
      ctx.setLineDash(ser.dash ? [5, 3] : []);
      ctx.beginPath();
      for (var i = 0; i < n; i++) { var x = self.t2x(t[i]); if (i) { ctx.lineTo(x, self.y(hi[i])); } else { ctx.moveTo(x, self.y(hi[i])); } }
      for (var j = n - 1; j >= 0; j--) { ctx.lineTo(self.t2x(t[j]), self.y(lo[j])); }
      ctx.closePath();
      ctx.globalAlpha = 0.85; ctx.stroke(); ctx.globalAlpha = 0.35; ctx.fill(); ctx.globalAlpha = 1;
    });
    ctx.setLineDash([]);
    ctx.restore();
    // legend
    ctx.textAlign = "right"; ctx.font = "10px sans-serif";
    var xl = x1 - 2;
    s.series.slice().reverse().forEach(function (ser) {
      ctx.fillStyle = ser.color; ctx.fillText(ser.name, xl, 2); xl -= ctx.measureText(ser.name).width + 10;
    });
    this.base = ctx.getImageData(0, 0, this.canvas.width, this.canvas.height);
    this.cursorAt = null;
  };
  Axis.prototype.cursor = function (t, k) {
    if (!this.base) { return; }
    var ctx = this.canvas.getContext("2d");
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.putImageData(this.base, 0, 0);
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    var x = this.t2x(Math.max(this.data.t0, Math.min(this.data.t1, t)));
    ctx.strokeStyle = "#e6194b"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(x, MARGIN.top); ctx.lineTo(x, this.h - MARGIN.bottom); ctx.stroke();
    var v = this.spec.frame[k];
    if (v !== undefined && isFinite(v)) {
      var y = this.y(v);
      ctx.fillStyle = "#e6194b"; ctx.beginPath(); ctx.arc(x, y, 3, 0, 2 * Math.PI); ctx.fill();
      ctx.font = "10px sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "top";
      ctx.fillText(fmt(v) + " " + this.spec.unit + " at t = " + t.toFixed(2) + " s", MARGIN.left + 2, this.h - MARGIN.bottom - 12);
    }
    this.cursorAt = x;
  };

  function buildPlots(data) {
    var root = document.getElementById("plots");
    var d = {t: f32(data.t), t0: data.t0, t1: data.t1, transient: data.transient};
    axes = [];  // the module-level list: report() and tick() read it
    data.joints.forEach(function (joint, j) {
      var box = document.createElement("div");
      box.className = "joint"; box.dataset.joint = j;
      var h = document.createElement("div"); h.className = "joint-name"; h.textContent = joint.name;
      box.appendChild(h);
      root.appendChild(box);
      joint.axes.forEach(function (a) {
        var spec = {joint: j, signal: a.signal, label: a.label, unit: a.unit, log: a.log, lo: a.lo, hi: a.hi,
                    floor: a.lo, frame: f32(a.frame), series: a.series.map(function (s) {
                      return {name: s.name, color: s.color, dash: s.dash, lo: f32(s.lo), hi: f32(s.hi)}; })};
        axes.push(new Axis(box, spec, d));
      });
    });
    // joint and signal selectors
    var controls = document.getElementById("plot-controls");
    function toggle(kind, key, label) {
      var l = document.createElement("label"), c = document.createElement("input");
      c.type = "checkbox"; c.checked = true; c.dataset[kind] = key;
      c.addEventListener("change", function () { apply(); });
      l.appendChild(c); l.appendChild(document.createTextNode(" " + label + " "));
      controls.appendChild(l);
    }
    controls.appendChild(document.createTextNode("show: "));
    data.signals.forEach(function (s) { toggle("signal", s[0], s[1]); });
    controls.appendChild(document.createElement("br"));
    controls.appendChild(document.createTextNode("joints: "));
    data.joints.forEach(function (joint, j) { toggle("joint", String(j), joint.name); });
    function apply() {
      var on = {};
      controls.querySelectorAll("input").forEach(function (c) { on[(c.dataset.signal !== undefined ? "s:" + c.dataset.signal : "j:" + c.dataset.joint)] = c.checked; });
      root.querySelectorAll(".joint").forEach(function (b) { b.style.display = on["j:" + b.dataset.joint] ? "" : "none"; });
      axes.forEach(function (a) { a.wrap.style.display = on["s:" + a.spec.signal] ? "" : "none"; });
      relayout();
    }
    function relayout() { axes.forEach(function (a) { a.layout(); }); last = null; report(); }
    window.addEventListener("resize", relayout);
    relayout();
    return axes;
  }

  var last = null, axes = [], viewer = null, fps = 30, nframes = 1;
  function now() { return viewer && viewer.animator ? viewer.animator.time : 0; }
  function report() {
    var rects = axes.filter(function (a) { return a.wrap.style.display !== "none"; }).map(function (a) {
      var r = a.canvas.getBoundingClientRect();
      return {joint: a.spec.joint, signal: a.spec.signal, x: r.left, y: r.top, width: r.width, height: r.height};
    });
    document.body.setAttribute("data-replay-layout", JSON.stringify(rects));
  }
  function tick() {
    var t = now();
    if (t !== last) {
      var k = Math.max(0, Math.min(nframes - 1, Math.round(t * fps)));
      axes.forEach(function (a) { if (a.wrap.style.display !== "none") { a.cursor(t, k); } });
      document.body.setAttribute("data-replay-time", String(t));
      last = t;
    }
    window.requestAnimationFrame(tick);
  }

  function start() {
    var pane = document.getElementById("meshcat-pane");
    var status = document.getElementById("replay-status");
    var data = JSON.parse(document.getElementById("replay-data").textContent);
    fps = data.fps; nframes = data.nframes;
    axes = buildPlots(data);
    window.replay = {
      time: now, axes: axes, layout: report,
      seek: function (t) {
        if (!viewer) { return; }
        viewer.animator.seek(t); viewer.animator.display_progress(Math.max(0, Math.min(viewer.animator.duration, t)));
      }
    };
    window.requestAnimationFrame(tick);
    viewer = new MeshCat.Viewer(pane);
    window.replay.viewer = viewer;
    var shared = JSON.parse(document.getElementById("meshcat-shared").textContent);
    Promise.all([block("meshcat-commands"), block("meshcat-animation")]).then(function (parts) {
      frames(parts[0]).forEach(function (c) { viewer.handle_command_bytearray(c); });
      shareGhost(viewer, shared);
      frames(parts[1]).forEach(function (c) { viewer.handle_command_bytearray(c); });
      viewer.set_dirty();
      status.textContent = "";
      var at = /[#&]t=([0-9.eE+-]+)/.exec(window.location.hash);  // replay.html#t=2.5: paused at t = 2.5 s
      if (at) {
        if (viewer.animator.pause) { viewer.animator.pause(); }
        window.replay.seek(parseFloat(at[1]));
      }
      document.body.setAttribute("data-replay-loaded", "1");
    }).catch(function (err) {
      status.textContent = "The 3-D scene could not be loaded: " + err.message;
      document.body.setAttribute("data-replay-loaded", "error");
    });
  }
  if (document.readyState === "loading") { document.addEventListener("DOMContentLoaded", start); } else { start(); }
})();
