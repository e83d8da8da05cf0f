// camreg's 3D viewer: draws every <div class="camreg-view"> on the page from the scene JSON it
// holds (see src/view/page.rs for the format). Plain WebGL (2, else 1 with 32-bit indices), no
// library, nothing fetched. Drag to orbit, right- or shift-drag to pan, wheel to zoom, click a
// point to read its position and value.
//
// window.camregViews lists the views; each has orbit(dAzDeg, dElDeg), zoom(f), setView({...}),
// project([x,y,z]) -> [cssX, cssY], pick(cssX, cssY) -> info, setLines(name, segments),
// setMarkers(name, points), layers(), and ready / frames for tests.
(function () {
  'use strict';
  var views = [];
  window.camregViews = views;

  function decode(s, Type) {
    var bin = atob(s || '');
    var u8 = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) u8[i] = bin.charCodeAt(i);
    return Type === Uint8Array ? u8 : new Type(u8.buffer);
  }

  // column-major 4x4 helpers
  function mul(a, b) {
    var o = new Float32Array(16);
    for (var c = 0; c < 4; c++)
      for (var r = 0; r < 4; r++) {
        var s = 0;
        for (var k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), o = new Float32Array(16);
    o[0] = f / aspect; o[5] = f; o[10] = (far + near) / (near - far); o[11] = -1;
    o[14] = 2 * far * near / (near - far);
    return o;
  }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { var n = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / n, a[1] / n, a[2] / n]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function lookAt(eye, c, up) {
    var z = norm(sub(eye, c)), x = norm(cross(up, z)), y = cross(z, x), o = new Float32Array(16);
    o[0] = x[0]; o[4] = x[1]; o[8] = x[2]; o[12] = -dot(x, eye);
    o[1] = y[0]; o[5] = y[1]; o[9] = y[2]; o[13] = -dot(y, eye);
    o[2] = z[0]; o[6] = z[1]; o[10] = z[2]; o[14] = -dot(z, eye);
    o[15] = 1;
    return o;
  }

  function signedColour(v, range, out, i) {
    var t = Math.max(-1, Math.min(1, v / range));
    var f = Math.round(255 * (1 - Math.abs(t)));
    if (t >= 0) { out[i] = 255; out[i + 1] = f; out[i + 2] = f; }
    else { out[i] = f; out[i + 1] = f; out[i + 2] = 255; }
  }

  var FLAT_VS = 'attribute vec3 p; attribute vec3 c; uniform mat4 m; uniform float s; varying vec3 vc;' +
    'void main(){ gl_Position = m * vec4(p, 1.0); gl_PointSize = s; vc = c; }';
  var FLAT_FS = 'precision mediump float; varying vec3 vc; uniform float round;' +
    'void main(){ if (round > 0.5) { vec2 d = gl_PointCoord - vec2(0.5); if (dot(d, d) > 0.25) discard; }' +
    ' gl_FragColor = vec4(vc, 1.0); }';
  var MESH_VS = 'attribute vec3 p; attribute vec3 n; uniform mat4 m; uniform mat4 v; varying float l;' +
    'void main(){ gl_Position = m * vec4(p, 1.0); vec3 vn = mat3(v) * n; l = abs(normalize(vn).z); }';
  var MESH_FS = 'precision mediump float; varying float l; uniform vec3 c;' +
    'void main(){ gl_FragColor = vec4(c * (0.3 + 0.7 * l), 1.0); }';

  function program(gl, vs, fs) {
    function shader(type, src) {
      var s = gl.createShader(type);
      gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error('shader: ' + gl.getShaderInfoLog(s));
      return s;
    }
    var p = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error('program: ' + gl.getProgramInfoLog(p));
    return p;
  }

  function vertexNormals(pos, idx) {
    var n = new Float32Array(pos.length);
    for (var t = 0; t < idx.length; t += 3) {
      var a = idx[t] * 3, b = idx[t + 1] * 3, c = idx[t + 2] * 3;
      var e1 = [pos[b] - pos[a], pos[b + 1] - pos[a + 1], pos[b + 2] - pos[a + 2]];
      var e2 = [pos[c] - pos[a], pos[c + 1] - pos[a + 1], pos[c + 2] - pos[a + 2]];
      var f = cross(e1, e2);
      for (var k = 0; k < 3; k++) { n[a + k] += f[k]; n[b + k] += f[k]; n[c + k] += f[k]; }
    }
    for (var i = 0; i < n.length; i += 3) {
      var l = Math.hypot(n[i], n[i + 1], n[i + 2]) || 1;
      n[i] /= l; n[i + 1] /= l; n[i + 2] /= l;
    }
    return n;
  }

  function View(el, scene) {
    var self = this;
    this.el = el; this.scene = scene; this.ready = false; this.frames = 0;
    this.origin = scene.origin;
    var canvas = document.createElement('canvas');
    el.appendChild(canvas);
    var gl = canvas.getContext('webgl2', { preserveDrawingBuffer: true, antialias: true });
    var uint = true;
    if (!gl) {
      gl = canvas.getContext('webgl', { preserveDrawingBuffer: true, antialias: true });
      uint = !!(gl && gl.getExtension('OES_element_index_uint'));
    }
    if (!gl) {
      var msg = document.createElement('div');
      msg.className = 'cv-error';
      msg.textContent = 'This browser cannot draw WebGL: the 3D view is unavailable (the pictures below still are).';
      el.replaceChild(msg, canvas);
      this.failed = true;
      return;
    }
    this.gl = gl; this.canvas = canvas; this.uint = uint;
    this.flat = program(gl, FLAT_VS, FLAT_FS);
    this.shade = program(gl, MESH_VS, MESH_FS);
    this.layers = scene.layers.map(function (l) { return self.upload(l); });
    var ext = scene.focusExtent || scene.extent || 100;
    this.cam = { az: -90, el: 15, dist: ext * 1.5, target: (scene.focus || [0, 0, 0]).slice(), fov: 40 * Math.PI / 180 };
    this.home = JSON.parse(JSON.stringify(this.cam));
    this.panel(); this.legend();
    this.pickBox = document.createElement('div');
    this.pickBox.className = 'cv-pick';
    this.pickBox.textContent = 'click a point to read it';
    el.appendChild(this.pickBox);
    this.controls();
    window.addEventListener('resize', function () { self.draw(); });
    this.draw();
    this.ready = true;
  }

  View.prototype.upload = function (l) {
    var gl = this.gl, o = { name: l.name, kind: l.kind, visible: l.visible !== false, src: l };
    o.pos = decode(l.positions, Float32Array);
    o.n = o.pos.length / 3;
    o.pbuf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, o.pbuf);
    gl.bufferData(gl.ARRAY_BUFFER, o.pos, gl.DYNAMIC_DRAW);
    if (l.kind === 'mesh') {
      var idx = decode(l.indices, Uint32Array);
      if (!this.uint && o.n > 65535) throw new Error('mesh too large for this WebGL (no 32-bit indices)');
      o.count = idx.length;
      o.ibuf = gl.createBuffer();
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, o.ibuf);
      gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, this.uint ? idx : new Uint16Array(idx), gl.STATIC_DRAW);
      o.nbuf = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, o.nbuf);
      gl.bufferData(gl.ARRAY_BUFFER, vertexNormals(o.pos, idx), gl.STATIC_DRAW);
      o.rgb = (l.rgb || [190, 190, 190]).map(function (v) { return v / 255; });
      return o;
    }
    if (l.values) {
      o.values = decode(l.values, Float32Array);
    }
    o.cbuf = gl.createBuffer();
    this.colour(o);
    return o;
  };

  View.prototype.colour = function (o) {
    var l = o.src, col = new Uint8Array(o.n * 3);
    if (l.colors) col = decode(l.colors, Uint8Array);
    else if (o.values) for (var i = 0; i < o.n; i++) signedColour(o.values[i], l.range, col, 3 * i);
    else {
      var c = l.rgb || [0, 0, 0];
      for (var j = 0; j < o.n; j++) col.set(c, 3 * j);
    }
    this.gl.bindBuffer(this.gl.ARRAY_BUFFER, o.cbuf);
    this.gl.bufferData(this.gl.ARRAY_BUFFER, col, this.gl.DYNAMIC_DRAW);
  };

  View.prototype.panel = function () {
    var self = this, p = document.createElement('div');
    p.className = 'cv-panel';
    var head = document.createElement('div');
    head.textContent = 'frame: ' + this.scene.frame;
    p.appendChild(head);
    this.layers.forEach(function (o) {
      var row = document.createElement('label');
      row.style.display = 'block';
      var box = document.createElement('input');
      box.type = 'checkbox'; box.checked = o.visible;
      box.addEventListener('change', function () { o.visible = box.checked; self.draw(); });
      row.appendChild(box);
      var l = o.src, what = l.kind === 'mesh' ? l.triangles + ' triangles' + (l.totalTriangles > l.triangles ? ' (of ' + l.totalTriangles + ')' : '')
        : l.kind === 'points' ? l.count + (l.total > l.count ? ' of ' + l.total : '') + ' points'
        : l.kind === 'lines' ? (l.count / 2) + ' segments' : l.count + ' points';
      row.appendChild(document.createTextNode(' ' + o.name + ' (' + what + ')'));
      if (l.full && l.total > l.count) {
        var a = document.createElement('a');
        a.href = l.full; a.textContent = ' full cloud';
        row.appendChild(a);
      }
      o.toggle = box;
      p.appendChild(row);
    });
    var reset = document.createElement('button');
    reset.textContent = 'reset view';
    reset.addEventListener('click', function () { self.setView(self.home); });
    p.appendChild(reset);
    this.el.appendChild(p);
    this.labels = [];
  };

  View.prototype.legend = function () {
    var s = this.layers.filter(function (o) { return o.values; })[0];
    if (!s) return;
    var g = document.createElement('div');
    g.className = 'cv-legend';
    var r = s.src.range;
    g.innerHTML = '';
    var t = document.createElement('div');
    t.textContent = s.src.valueName + ' (' + s.src.unit + ')';
    var bar = document.createElement('div');
    bar.className = 'cv-bar';
    var ticks = document.createElement('div');
    ticks.style.display = 'flex'; ticks.style.justifyContent = 'space-between';
    [-r, 0, r].forEach(function (v) {
      var sp = document.createElement('span');
      sp.textContent = (v > 0 ? '+' : '') + v.toFixed(2);
      ticks.appendChild(sp);
    });
    g.appendChild(t); g.appendChild(bar); g.appendChild(ticks);
    this.el.appendChild(g);
  };

  View.prototype.matrices = function () {
    var c = this.cam, w = this.canvas.clientWidth || 1, h = this.canvas.clientHeight || 1;
    var az = c.az * Math.PI / 180, el = c.el * Math.PI / 180;
    var eye = [c.target[0] + c.dist * Math.cos(el) * Math.cos(az),
      c.target[1] + c.dist * Math.cos(el) * Math.sin(az),
      c.target[2] + c.dist * Math.sin(el)];
    var v = lookAt(eye, c.target, [0, 0, 1]);
    var ext = this.scene.extent || 100;
    var p = perspective(c.fov, w / h, Math.max(c.dist * 0.01, 0.01), c.dist + 4 * ext);
    return { v: v, m: mul(p, v), w: w, h: h, eye: eye };
  };

  View.prototype.draw = function () {
    var self = this;
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(function () { self.pending = false; self.render(); });
  };

  View.prototype.render = function () {
    var gl = this.gl, cv = this.canvas, dpr = window.devicePixelRatio || 1;
    var W = Math.max(1, Math.round(cv.clientWidth * dpr)), H = Math.max(1, Math.round(cv.clientHeight * dpr));
    if (cv.width !== W || cv.height !== H) { cv.width = W; cv.height = H; }
    gl.viewport(0, 0, W, H);
    gl.clearColor(0.957, 0.957, 0.957, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    var mx = this.matrices();
    this.last = mx;
    var self = this;
    // markers last and through the surfaces: targets inside the head stay visible
    var order = this.layers.filter(function (o) { return o.kind !== 'markers'; })
      .concat(this.layers.filter(function (o) { return o.kind === 'markers'; }));
    order.forEach(function (o) {
      if (!o.visible || !o.n) return;
      if (o.kind === 'markers') gl.disable(gl.DEPTH_TEST);
      if (o.kind === 'mesh') {
        gl.useProgram(self.shade);
        // meshes a little behind: points on a surface (a stereo cloud on its true head, within
        // a tenth of a millimetre) are drawn over it, not half hidden in it
        gl.enable(gl.POLYGON_OFFSET_FILL);
        gl.polygonOffset(2, 4);
        self.attr(self.shade, 'p', o.pbuf);
        self.attr(self.shade, 'n', o.nbuf);
        gl.uniformMatrix4fv(gl.getUniformLocation(self.shade, 'm'), false, mx.m);
        gl.uniformMatrix4fv(gl.getUniformLocation(self.shade, 'v'), false, mx.v);
        gl.uniform3fv(gl.getUniformLocation(self.shade, 'c'), o.rgb);
        gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, o.ibuf);
        gl.drawElements(gl.TRIANGLES, o.count, self.uint ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT, 0);
        gl.disable(gl.POLYGON_OFFSET_FILL);
        self.off(self.shade, 'n');
        return;
      }
      gl.useProgram(self.flat);
      self.attr(self.flat, 'p', o.pbuf);
      self.attr(self.flat, 'c', o.cbuf, gl.UNSIGNED_BYTE);
      gl.uniformMatrix4fv(gl.getUniformLocation(self.flat, 'm'), false, mx.m);
      var size = o.kind === 'markers' ? 9 : (o.src.size || 2);
      gl.uniform1f(gl.getUniformLocation(self.flat, 's'), size * dpr);
      gl.uniform1f(gl.getUniformLocation(self.flat, 'round'), o.kind === 'markers' ? 1 : 0);
      gl.drawArrays(o.kind === 'lines' ? gl.LINES : gl.POINTS, 0, o.n);
      self.off(self.flat, 'c');
    });
    if (this.marked) {
      gl.disable(gl.DEPTH_TEST);
      gl.useProgram(this.flat);
      this.attr(this.flat, 'p', this.marked.pbuf);
      this.attr(this.flat, 'c', this.marked.cbuf, gl.UNSIGNED_BYTE);
      gl.uniformMatrix4fv(gl.getUniformLocation(this.flat, 'm'), false, mx.m);
      gl.uniform1f(gl.getUniformLocation(this.flat, 's'), 12 * dpr);
      gl.uniform1f(gl.getUniformLocation(this.flat, 'round'), 1);
      gl.drawArrays(gl.POINTS, 0, 1);
      this.off(this.flat, 'c');
    }
    this.placeLabels(mx);
    this.frames++;
  };

  View.prototype.attr = function (prog, name, buf, type) {
    var gl = this.gl, loc = gl.getAttribLocation(prog, name);
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 3, type || gl.FLOAT, type === gl.UNSIGNED_BYTE, 0, 0);
  };
  View.prototype.off = function (prog, name) {
    this.gl.disableVertexAttribArray(this.gl.getAttribLocation(prog, name));
  };

  // CSS pixel of a position relative to the origin, and its depth; null behind the camera
  View.prototype.screen = function (mx, x, y, z) {
    var m = mx.m, cw = m[3] * x + m[7] * y + m[11] * z + m[15];
    if (cw <= 0) return null;
    var cx = (m[0] * x + m[4] * y + m[8] * z + m[12]) / cw;
    var cy = (m[1] * x + m[5] * y + m[9] * z + m[13]) / cw;
    var cz = (m[2] * x + m[6] * y + m[10] * z + m[14]) / cw;
    if (cz < -1 || cz > 1) return null;
    return [(cx + 1) / 2 * mx.w, (1 - cy) / 2 * mx.h, cz];
  };

  View.prototype.placeLabels = function (mx) {
    var self = this;
    this.labels.forEach(function (d) { d.remove(); });
    this.labels = [];
    this.layers.forEach(function (o) {
      if (o.kind !== 'markers' || !o.visible || !o.src.labels) return;
      for (var i = 0; i < o.n; i++) {
        var s = self.screen(mx, o.pos[3 * i], o.pos[3 * i + 1], o.pos[3 * i + 2]);
        if (!s) continue;
        var d = document.createElement('div');
        d.className = 'cv-label';
        d.textContent = o.src.labels[i];
        d.style.left = (s[0] + 7) + 'px'; d.style.top = (s[1] - 7) + 'px';
        self.el.appendChild(d);
        self.labels.push(d);
      }
    });
  };

  // camera controls
  View.prototype.orbit = function (daz, del) {
    this.cam.az += daz;
    this.cam.el = Math.max(-89.9, Math.min(89.9, this.cam.el + del));
    this.draw();
  };
  View.prototype.zoom = function (f) {
    this.cam.dist = Math.max(1e-3, this.cam.dist * f);
    this.draw();
  };
  View.prototype.pan = function (dx, dy) {
    var mx = this.last || this.matrices(), v = mx.v;
    var k = 2 * this.cam.dist * Math.tan(this.cam.fov / 2) / mx.h;
    for (var i = 0; i < 3; i++) this.cam.target[i] += k * (-dx * v[i * 4] + dy * v[i * 4 + 1]);
    this.draw();
  };
  View.prototype.setView = function (c) {
    var self = this;
    Object.keys(c).forEach(function (k) {
      self.cam[k] = Array.isArray(c[k]) ? c[k].slice() : c[k];
    });
    this.draw();
  };
  View.prototype.controls = function () {
    var self = this, cv = this.canvas, drag = null;
    cv.addEventListener('contextmenu', function (e) { e.preventDefault(); });
    cv.addEventListener('mousedown', function (e) {
      drag = { x: e.clientX, y: e.clientY, x0: e.clientX, y0: e.clientY, pan: e.button === 2 || e.shiftKey };
    });
    window.addEventListener('mousemove', function (e) {
      if (!drag) return;
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) self.pan(dx, dy); else self.orbit(-dx * 0.4, dy * 0.4);
    });
    window.addEventListener('mouseup', function (e) {
      if (drag && Math.hypot(e.clientX - drag.x0, e.clientY - drag.y0) < 3) {
        var r = cv.getBoundingClientRect();
        self.pick(e.clientX - r.left, e.clientY - r.top);
      }
      drag = null;
    });
    cv.addEventListener('wheel', function (e) {
      e.preventDefault();
      self.zoom(Math.exp(e.deltaY * 0.001));
    }, { passive: false });
  };

  // world position (frame coordinates) -> CSS pixel in the canvas, as drawn now
  View.prototype.project = function (p) {
    var mx = this.matrices(), o = this.origin;
    var s = this.screen(mx, p[0] - o[0], p[1] - o[1], p[2] - o[2]);
    return s && [s[0], s[1]];
  };

  // the nearest drawn point (cloud, marker, else mesh vertex) within 6 px of a CSS pixel
  View.prototype.pick = function (x, y) {
    var mx = this.matrices(), best = null, self = this;
    ['points', 'markers', 'mesh'].forEach(function (kind) {
      if (best) return;
      self.layers.forEach(function (o) {
        if (o.kind !== kind || !o.visible) return;
        for (var i = 0; i < o.n; i++) {
          var s = self.screen(mx, o.pos[3 * i], o.pos[3 * i + 1], o.pos[3 * i + 2]);
          if (!s) continue;
          var d = Math.hypot(s[0] - x, s[1] - y);
          if (d > 6) continue;
          // nearest to the eye among those under the cursor, then nearest to the cursor
          var key = s[2] + d * 1e-4;
          if (!best || key < best.key) best = { key: key, layer: o, index: i };
        }
      });
    });
    if (!best) {
      this.pickBox.textContent = 'nothing within 6 px';
      this.marked = null; this.draw();
      return null;
    }
    var o = best.layer, i = best.index, org = this.origin;
    var pos = [0, 1, 2].map(function (k) { return o.pos[3 * i + k] + org[k]; });
    var info = { layer: o.name, index: i, position: pos };
    var text = o.name + (o.src.labels ? ' ' + o.src.labels[i] : ' #' + i) + ': (' +
      pos.map(function (v) { return v.toFixed(2); }).join(', ') + ') mm';
    if (o.values) {
      info.value = o.values[i]; info.valueName = o.src.valueName; info.unit = o.src.unit;
      text += '; ' + o.src.valueName + ' ' + (o.values[i] >= 0 ? '+' : '') + o.values[i].toFixed(3) + ' ' + o.src.unit;
    }
    this.pickBox.textContent = text;
    info.text = text;
    var gl = this.gl;
    this.marked = this.marked || { pbuf: gl.createBuffer(), cbuf: gl.createBuffer() };
    gl.bindBuffer(gl.ARRAY_BUFFER, this.marked.pbuf);
    gl.bufferData(gl.ARRAY_BUFFER, o.pos.slice(3 * i, 3 * i + 3), gl.DYNAMIC_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.marked.cbuf);
    gl.bufferData(gl.ARRAY_BUFFER, new Uint8Array([255, 200, 0]), gl.DYNAMIC_DRAW);
    this.draw();
    return info;
  };

  View.prototype.layer = function (name) {
    return this.layers.filter(function (o) { return o.name === name; })[0];
  };
  View.prototype.layerInfo = function () {
    return this.layers.map(function (o) {
      return { name: o.name, kind: o.kind, visible: o.visible, count: o.n, total: o.src.total };
    });
  };
  // live layers (camreg guide): new positions in frame coordinates, flat [x,y,z, ...]
  View.prototype.setPositions = function (name, flat) {
    var o = this.layer(name), org = this.origin;
    if (!o || o.kind === 'mesh') throw new Error('no line or point layer ' + name);
    var pos = new Float32Array(flat.length);
    for (var i = 0; i < flat.length; i++) pos[i] = flat[i] - org[i % 3];
    o.pos = pos; o.n = pos.length / 3;
    this.gl.bindBuffer(this.gl.ARRAY_BUFFER, o.pbuf);
    this.gl.bufferData(this.gl.ARRAY_BUFFER, pos, this.gl.DYNAMIC_DRAW);
    this.colour(o);
    this.draw();
  };
  View.prototype.setColour = function (name, rgb) {
    var o = this.layer(name);
    if (!o) throw new Error('no layer ' + name);
    o.src.rgb = rgb;
    if (o.kind === 'mesh') o.rgb = rgb.map(function (v) { return v / 255; });
    else this.colour(o);
    this.draw();
  };

  function start() {
    var blocks = document.querySelectorAll('.camreg-view');
    for (var i = 0; i < blocks.length; i++) {
      var el = blocks[i], data = el.querySelector('script.camreg-scene');
      try {
        views.push(new View(el, JSON.parse(data.textContent)));
      } catch (e) {
        var msg = document.createElement('div');
        msg.className = 'cv-error';
        msg.textContent = '3D view failed: ' + e.message;
        el.appendChild(msg);
        throw e;
      }
    }
    document.documentElement.setAttribute('data-camreg-views', String(views.length));
  }
  if (document.readyState === 'loading') document.addEventListener('DOMContentLoaded', start);
  else start();
})();
