/* psk_verify report page: draws the charts and 3D views from the JSON data block.
   Nothing here fetches anything; the page is one file. */
function pskReport() {
  "use strict";
  var D = JSON.parse(document.getElementById("report-data").textContent);
  var N = D.steps_total;
  var INDEX = D.steps.index;  // null: every step stored; else the stored step numbers (sorted)
  /** Position of step i in the stored per-step arrays (the nearest stored step). */
  function slot(i) {
    if (!INDEX) return i;
    var lo = 0, hi = INDEX.length - 1;
    while (lo < hi) { var mid = (lo + hi) >> 1; if (INDEX[mid] < i) lo = mid + 1; else hi = mid; }
    if (lo > 0 && i - INDEX[lo - 1] <= INDEX[lo] - i) lo -= 1;  // ties: the earlier step
    return lo;
  }
  function stored(i) { return INDEX ? INDEX[slot(i)] : i; }
  var COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
  var CONFIG = {displaylogo: false, responsive: true, showLink: false, showSendToCloud: false, showEditInChartStudio: false};
  // ColorBrewer RdBu (11 classes), reversed: blue below the design, white at 0, red above; symmetric
  var DIVERGING = [[0, "#053061"], [0.1, "#2166ac"], [0.2, "#4393c3"], [0.3, "#92c5de"], [0.4, "#d1e5f0"], [0.5, "#f7f7f7"],
                   [0.6, "#fddbc7"], [0.7, "#f4a582"], [0.8, "#d6604d"], [0.9, "#b2182b"], [1, "#67001f"]];
  var charts = [];

  // ---------------------------------------------------------------- rotations (package conventions)
  // M = R(t, twist) M_min(t): the minimal rotation taking t0 = +z to t, then a turn about t.
  function rotation(t, twistDeg) {
    var x = t[0], y = t[1], z = t[2], c = z, k = 1 / (1 + c);
    // v = e_z x t = (-y, x, 0); R = I + [v]x + [v]x^2 / (1 + c)
    var R = [[1 - k * x * x, -k * x * y, x], [-k * x * y, 1 - k * y * y, y], [-x, -y, c]];
    var a = (twistDeg || 0) * Math.PI / 180;
    if (a === 0) return R;
    var ca = Math.cos(a), sa = Math.sin(a), C = 1 - ca;
    var T = [[ca + x * x * C, x * y * C - z * sa, x * z * C + y * sa],
             [y * x * C + z * sa, ca + y * y * C, y * z * C - x * sa],
             [z * x * C - y * sa, z * y * C + x * sa, ca + z * z * C]];
    return mul(T, R);
  }
  function mul(A, B) {
    var C = [[0, 0, 0], [0, 0, 0], [0, 0, 0]];
    for (var i = 0; i < 3; i++) for (var j = 0; j < 3; j++) for (var k = 0; k < 3; k++) C[i][j] += A[i][k] * B[k][j];
    return C;
  }
  function apply(R, v) { return [R[0][0] * v[0] + R[0][1] * v[1] + R[0][2] * v[2], R[1][0] * v[0] + R[1][1] * v[1] + R[1][2] * v[2], R[2][0] * v[0] + R[2][1] * v[1] + R[2][2] * v[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function transpose(R) { return [[R[0][0], R[1][0], R[2][0]], [R[0][1], R[1][1], R[2][1]], [R[0][2], R[1][2], R[2][2]]]; }

  /** The pose at step i: R, platform origin p = CL + ell t, platform joints A_j in H0. */
  function pose(i) {
    var V = D.view, q = slot(i), cl = D.steps.cl[q], t = D.steps.axis[q];
    if (1 + t[2] < 1e-9) return null;  // t = -t0: no pose (the step is 'unreachable')
    var R = rotation(t, D.steps.twist_deg ? D.steps.twist_deg[q] : V.twist_deg);
    var p = add(cl, scale(t, V.ell));
    var A = V.platform_joints.map(function (a) { return add(p, apply(R, a)); });
    return {R: R, p: p, cl: cl, t: t, A: A, offset: D.steps.offset[q]};
  }
  window.pskPose = pose;  // for the tests: compare with the kinematic core

  // ---------------------------------------------------------------- charts
  function lineShape(y, name, colour) {
    return {type: "line", xref: "paper", x0: 0, x1: 1, yref: "y", y0: y, y1: y, line: {color: colour || "#444", width: 1.5, dash: "dash"}, name: name};
  }
  function bandShapes(runs, colour) {
    return runs.map(function (r) {
      return {type: "rect", xref: "x", yref: "paper", x0: r[0] - 0.5, x1: r[1] + 0.5, y0: 0, y1: 1, fillcolor: colour, opacity: 0.18, line: {width: 0}, layer: "below"};
    });
  }
  function drawChart(c) {
    var el = document.getElementById("chart-" + c.id);
    var traces = c.traces.map(function (tr, k) {
      var colour = COLOURS[(c.id === "eq34" ? Math.floor(k / 2) : k) % COLOURS.length];
      var t = {type: "scatter", mode: "lines", name: tr.name, x: tr.x, y: tr.y, line: {width: 1.3, color: colour}};
      if (tr.kind === "eq34") t.line.dash = "dot";
      if (c.id === "clearance") {
        t.customdata = tr.pair.map(function (p) { return c.pair_names[p]; });
        t.hovertemplate = "step %{x}<br>%{y:.3f} mm<br>%{customdata}<extra></extra>";
      } else {
        t.hovertemplate = "step %{x}<br>%{y:.3f}<extra>" + tr.name + "</extra>";
      }
      return t;
    });
    var shapes = bandShapes(c.failed_runs, "#888").concat(bandShapes(c.bands, "#d62728"));
    var annotations = [];
    c.limits.forEach(function (l) {
      if (l.y === null) return;
      shapes.push(lineShape(l.y, l.name, "#b3261e"));
      annotations.push({xref: "paper", x: 1, xanchor: "right", y: l.y, yanchor: "bottom", text: l.name, showarrow: false, font: {size: 10, color: "#b3261e"}});
    });
    var base = shapes.length;
    shapes.push({type: "line", xref: "x", yref: "paper", x0: 0, x1: 0, y0: 0, y1: 1, line: {color: "#000", width: 1}, visible: false});
    var title = c.title + (c.subtitle ? "<br><sub>" + c.subtitle + "</sub>" : "");
    var layout = {title: {text: title, font: {size: 14}}, margin: {l: 60, r: 20, t: c.subtitle ? 60 : 40, b: 40},
                  xaxis: {title: {text: "step"}, range: [-0.5, Math.max(N - 0.5, 0.5)]}, yaxis: {title: {text: c.yaxis}},
                  shapes: shapes, annotations: annotations, legend: {orientation: "h", y: -0.18}, hovermode: "closest"};
    Plotly.newPlot(el, traces, layout, CONFIG);
    el.on("plotly_click", function (ev) { if (ev.points && ev.points.length) location.hash = "step=" + ev.points[0].x; });
    charts.push({el: el, cursor: base});
  }

  // ---------------------------------------------------------------- 3D machine
  function cylinder(a, b, r, sides, out) {
    var d = sub(b, a), L = Math.hypot(d[0], d[1], d[2]);
    if (L === 0) return;
    var u = scale(d, 1 / L);
    var w = Math.abs(u[2]) < 0.9 ? [0, 0, 1] : [1, 0, 0];
    var e1 = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
    var n1 = Math.hypot(e1[0], e1[1], e1[2]); e1 = scale(e1, 1 / n1);
    var e2 = [u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0]];
    var o = out.x.length;
    for (var s = 0; s < sides; s++) {
      var ang = 2 * Math.PI * s / sides, off = add(scale(e1, r * Math.cos(ang)), scale(e2, r * Math.sin(ang)));
      var p = add(a, off), q = add(b, off);
      out.x.push(p[0], q[0]); out.y.push(p[1], q[1]); out.z.push(p[2], q[2]);
    }
    for (s = 0; s < sides; s++) {
      var i0 = o + 2 * s, i1 = o + 2 * ((s + 1) % sides);
      out.i.push(i0, i0 + 1); out.j.push(i1, i1); out.k.push(i0 + 1, i1 + 1);
    }
  }
  function closed(points) { var p = points.concat([points[0]]); return {x: p.map(function (v) { return v[0]; }), y: p.map(function (v) { return v[1]; }), z: p.map(function (v) { return v[2]; })}; }
  function rgba(c, fallback) { return c ? "rgb(" + c[0] + "," + c[1] + "," + c[2] + ")" : fallback; }

  function machineTraces(i) {
    var V = D.view, P = pose(i), w = V.scene ? V.scene.step : null, traces = [];
    if (!P || (V.scene && !pose(w))) return traces;
    var legs = {type: "mesh3d", name: "legs", x: [], y: [], z: [], i: [], j: [], k: [], color: "#5a6ec8", opacity: 1, flatshading: true, hoverinfo: "name"};
    var showSceneLegs = V.scene && i === w;
    if (!showSceneLegs) V.base_joints.forEach(function (B, j) { cylinder(B, P.A[j], V.leg_diameter / 2, 12, legs); });
    if (legs.x.length) traces.push(legs);
    var b = closed(V.base_joints), a = closed(P.A);
    traces.push({type: "scatter3d", mode: "lines+markers", name: "base joints B_j", x: b.x, y: b.y, z: b.z, line: {color: "#666", width: 4}, marker: {size: 3}});
    traces.push({type: "scatter3d", mode: "lines+markers", name: "platform joints A_j", x: a.x, y: a.y, z: a.z, line: {color: "#999", width: 4}, marker: {size: 3}});
    traces.push({type: "scatter3d", mode: "lines", name: "tool axis CL → platform", x: [P.cl[0], P.p[0]], y: [P.cl[1], P.p[1]], z: [P.cl[2], P.p[2]], line: {color: "#c87832", width: 6}});
    traces.push({type: "scatter3d", mode: "markers", name: "CL (ball centre)", x: [P.cl[0]], y: [P.cl[1]], z: [P.cl[2]], marker: {size: 4, color: "#dc3c3c"}});
    var off = P.offset;
    if (V.scene) {
      var Pw = pose(w), offw = D.steps.offset[slot(w)], Rrel = mul(P.R, transpose(Pw.R));
      V.scene.bodies.forEach(function (body) {
        if (body.group === "legs" && !showSceneLegs) return;
        var x = body.x, y = body.y, z = body.z, X = x, Y = y, Z = z;
        if (i !== w && body.group === "platform") {
          X = []; Y = []; Z = [];
          for (var n = 0; n < x.length; n++) { var q = add(apply(Rrel, sub([x[n], y[n], z[n]], Pw.p)), P.p); X.push(q[0]); Y.push(q[1]); Z.push(q[2]); }
        } else if (i !== w && body.group === "table") {
          var dd = sub(off, offw);
          X = x.map(function (v) { return v + dd[0]; }); Y = y.map(function (v) { return v + dd[1]; }); Z = z.map(function (v) { return v + dd[2]; });
        }
        var col = rgba(body.colour, "#aaa"), op = body.colour && body.colour[3] < 255 ? body.colour[3] / 255 : 1;
        traces.push({type: "mesh3d", name: body.name, x: X, y: Y, z: Z, i: body.i, j: body.j, k: body.k, color: col, opacity: op, flatshading: true, hoverinfo: "name"});
      });
    } else if (V.part) {
      var o = add(V.workpiece_origin, off);
      traces.push({type: "mesh3d", name: "part (design solid)", x: V.part.x.map(function (v) { return v + o[0]; }), y: V.part.y.map(function (v) { return v + o[1]; }), z: V.part.z.map(function (v) { return v + o[2]; }),
                   i: V.part.i, j: V.part.j, k: V.part.k, color: "#50aadc", opacity: 1, flatshading: true, hoverinfo: "name"});
    }
    // the toolpath, moved with the table to this step's offset
    var M = D.steps.cl.length, stride = Math.max(1, Math.ceil(M / 4000)), px = [], py = [], pz = [];
    for (var s = 0; s < M; s += stride) {
      var c = D.steps.cl[s], o2 = D.steps.offset[s];
      px.push(c[0] - o2[0] + off[0]); py.push(c[1] - o2[1] + off[1]); pz.push(c[2] - o2[2] + off[2]);
    }
    traces.push({type: "scatter3d", mode: "lines", name: "toolpath (CL)", x: px, y: py, z: pz, line: {color: "#2ca02c", width: 2}, hoverinfo: "name"});
    return traces;
  }
  var camera = null;
  function drawMachine(i) {
    var el = document.getElementById("machine3d");
    if (!el || N === 0) return;
    var layout = {margin: {l: 0, r: 0, t: 30, b: 0}, title: {text: "step " + i + (D.steps.ok[slot(i)] ? " (ok)" : " (fails)"), font: {size: 14}},
                  scene: {aspectmode: "data", xaxis: {title: {text: "x, mm"}}, yaxis: {title: {text: "y, mm"}}, zaxis: {title: {text: "z, mm"}}}, showlegend: true, uirevision: "keep"};
    if (camera) layout.scene.camera = camera;
    Plotly.react(el, machineTraces(i), layout, CONFIG);
    if (!el._pskCam) { el._pskCam = true; el.on("plotly_relayout", function (ev) { if (ev["scene.camera"]) camera = ev["scene.camera"]; }); }
  }

  // ---------------------------------------------------------------- cut
  function drawCut() {
    var el = document.getElementById("cut3d");
    if (!el || !D.cut || !D.cut.mesh) return;
    var M = D.cut.mesh, S = M.colour_scale, L = S.limits[1];
    // symmetric about 0 (zero = neutral white), set by the machined region's deviations
    // (report_model.deviation_scale); beyond +-L saturated; faces the tool never made in grey
    var nm = M.machined_faces;
    var traces = [{type: "mesh3d", name: "machined (tool-made) surface", x: M.x, y: M.y, z: M.z, i: M.i.slice(0, nm), j: M.j.slice(0, nm), k: M.k.slice(0, nm),
                   intensity: M.deviation, intensitymode: "vertex", colorscale: DIVERGING, cmin: -L, cmax: L, cauto: false,
                   colorbar: {title: {text: "deviation, mm<br>+ above design (red)<br>− below: gouge (blue)<br>±" + L.toFixed(4) + ", beyond: saturated<br>grey: untouched, off the scale"}},
                   hovertemplate: "%{intensity:.4f} mm<extra></extra>", flatshading: false, showlegend: true}];
    if (M.i.length > nm)
      traces.push({type: "mesh3d", name: "untouched (not on the scale)", x: M.x, y: M.y, z: M.z, i: M.i.slice(nm), j: M.j.slice(nm), k: M.k.slice(nm),
                   color: "#8c8c8c", opacity: 1, hoverinfo: "name", flatshading: false, showlegend: true});
    var marks = D.cut.marks;
    if (marks) {
      [["gouge", "#000", "x"], ["excess", "#ff7f0e", "circle"]].forEach(function (m) {
        var g = marks[m[0]];
        if (g && g.shown) traces.push({type: "scatter3d", mode: "markers", name: m[0] + " (" + g.count + ")", x: g.x, y: g.y, z: g.z, text: g.deviation,
                                       marker: {size: 3, color: m[1], symbol: m[2]}, hovertemplate: m[0] + " %{text} mm<extra></extra>"});
      });
    }
    Plotly.newPlot(el, traces, {margin: {l: 0, r: 0, t: 10, b: 0}, scene: {aspectmode: "data"}, legend: {x: 0, y: 1}}, CONFIG);
  }

  // ---------------------------------------------------------------- step selection
  var current = -1;
  function select(i) {
    if (!(i >= 0 && i < N)) return;
    var asked = Math.floor(i);
    i = stored(asked);
    current = i;
    document.getElementById("step-input").value = i;
    document.getElementById("step-range").value = i;
    var status = document.getElementById("step-status");
    var row = document.getElementById("fail-" + i);
    status.textContent = (D.steps.ok[slot(i)] ? "step " + i + " passes" : "step " + i + " fails") + (i !== asked ? " (nearest stored step to " + asked + ")" : "");
    Array.prototype.forEach.call(document.querySelectorAll("tr.selected"), function (r) { r.classList.remove("selected"); });
    if (row) row.classList.add("selected");
    charts.forEach(function (c) {
      var u = {}; u["shapes[" + c.cursor + "].x0"] = i; u["shapes[" + c.cursor + "].x1"] = i; u["shapes[" + c.cursor + "].visible"] = true;
      Plotly.relayout(c.el, u);
    });
    drawMachine(i);
  }
  function fromHash() {
    var m = /step=(\d+)/.exec(location.hash);
    if (m) { select(parseInt(m[1], 10)); var el = document.getElementById("view3d"); if (el && el.scrollIntoView) el.scrollIntoView(); }
  }

  D.charts.forEach(drawChart);
  drawCut();
  // ---------------------------------------------------------------- failure map (issue 15)
  function drawFailureMap() {
    var el = document.getElementById("failure-map");
    var M = D.explained && D.explained.map;
    if (!el || !M) return;
    var traces = [{type: "scattergl", mode: "markers", name: "ok", x: M.ok.x, y: M.ok.y, customdata: M.ok.step,
                   marker: {size: 3, color: "#bbbbbb"}, hovertemplate: "step %{customdata}<extra>ok</extra>"}];
    M.families.forEach(function (f, k) {
      var idx = [];
      M.fail.family.forEach(function (g, i) { if (g === k) idx.push(i); });
      traces.push({type: "scattergl", mode: "markers", name: f, x: idx.map(function (i) { return M.fail.x[i]; }),
                   y: idx.map(function (i) { return M.fail.y[i]; }), customdata: idx.map(function (i) { return M.fail.step[i]; }),
                   marker: {size: 5, color: COLOURS[(k + 3) % COLOURS.length]}, hovertemplate: "step %{customdata}<extra>" + f + "</extra>"});
    });
    Plotly.newPlot(el, traces, {margin: {l: 50, r: 10, t: 10, b: 40}, xaxis: {title: "x (mm, P)"}, yaxis: {title: "y (mm, P)", scaleanchor: "x"}}, CONFIG);
    el.on("plotly_click", function (ev) { if (ev.points && ev.points.length) location.hash = "step=" + ev.points[0].customdata; });
  }
  drawFailureMap();

  if (N > 0) {
    var start = /step=(\d+)/.exec(location.hash);
    select(start ? parseInt(start[1], 10) : D.view.worst_step);
  }
  window.addEventListener("hashchange", fromHash);
  document.getElementById("step-input").addEventListener("change", function (e) { location.hash = "step=" + e.target.value; });
  document.getElementById("step-range").addEventListener("change", function (e) { location.hash = "step=" + e.target.value; });
  document.body.setAttribute("data-rendered", "ok");
}

/* plotly's offline bundle is inlined gzip-compressed (base64 in #plotly-gz: 2.0 MB
   instead of 4.8 MB, the larger part of every report); it is decompressed here with the
   browser's own DecompressionStream (no network: a Blob's stream), evaluated, then the
   page is drawn. */
(function () {
  "use strict";
  var gz = document.getElementById("plotly-gz");
  function fail(msg) {
    var p = document.getElementById("plotly-error");
    if (p) { p.textContent = msg; p.hidden = false; }
    document.body.setAttribute("data-rendered", "error");
    console.error(msg);
  }
  if (window.Plotly || !gz) { pskReport(); return; }
  if (typeof DecompressionStream === "undefined" || typeof Response === "undefined") {
    fail("This browser cannot decompress the page's embedded charting library (DecompressionStream): the charts and 3D views need a current browser; the tables above are complete.");
    return;
  }
  var bin = atob(gz.textContent.replace(/\s+/g, ""));
  var bytes = new Uint8Array(bin.length);
  for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  new Response(new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"))).text().then(function (src) {
    (0, eval)(src);  // global scope: the UMD bundle defines window.Plotly
    pskReport();
  }).catch(function (e) { fail("The page could not load its charting library: " + e); });
})();
