/* uavpath report: draws the data in window.UAVPATH_DATA with Leaflet; no network access. */
(function () {
  "use strict";
  var D = window.UAVPATH_DATA;
  var COLORS = {astar: "#1f77b4", de: "#d62728", ade: "#2ca02c"};
  var map = L.map("map", {preferCanvas: true, zoomSnap: 0.25, attributionControl: true,
                          maxZoom: 22});
  map.attributionControl.setPrefix(false);
  map.attributionControl.addAttribution(D.attribution);
  var renderer = L.canvas({padding: 0.5, tolerance: 4});
  var overlays = {};
  var api = {map: map, layers: {}, groups: {}, paths: {}, waypoints: {}, ready: false};
  window.UAVPATH = api;

  function esc(t) {  // map data (ids from OSM or a user's no-fly file) is text, never HTML
    return String(t).replace(/[&<>"']/g, function (c) {
      return {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c];
    });
  }
  function fmt(v, d) {
    return (v === null || v === undefined || !isFinite(v)) ? "-" : Number(v).toFixed(d);
  }

  // the terrain, shaded (an image aligned to lon/lat), under everything else
  if (D.terrain_image) {
    var tb = D.terrain_image.bounds;
    overlays["terrain"] = L.imageOverlay(D.terrain_image.src, [[tb[1], tb[0]], [tb[3], tb[2]]],
      {opacity: 0.6, interactive: false}).addTo(map);
  }
  // cost layer (an image aligned to lon/lat), under everything but the terrain
  if (D.cost_image) {
    var b = D.cost_image.bounds;
    overlays["cost layer"] = L.imageOverlay(D.cost_image.src, [[b[1], b[0]], [b[3], b[2]]],
      {opacity: 0.55, interactive: false}).addTo(map);
  }
  // the safety margin (its cells), then the buildings over it
  if (D.margin_image) {  // the grid's margin cells, as an image
    var mb = D.margin_image.bounds;
    overlays["safety margin (" + D.margin_label + ")"] = L.imageOverlay(D.margin_image.src,
      [[mb[1], mb[0]], [mb[3], mb[2]]], {opacity: 0.9, interactive: false}).addTo(map);
  }
  // start and goal under the missions, so that a mission's first and last waypoints
  // (at the same places) take the clicks
  var ends = L.layerGroup().addTo(map);
  // buildings below the flight altitude (--altitude) are flown over: outlined, not filled
  var buildings = L.geoJSON(D.buildings, {
    renderer: renderer,
    style: function (f) {
      return f.properties.low
        ? {color: "#6f6f6f", weight: 0.8, dashArray: "3 2", fillColor: "#bdbdbd", fillOpacity: 0.25}
        : {color: "#3a3a3a", weight: 0.5, fillColor: "#4d4d4d", fillOpacity: 0.9};
    },
    onEachFeature: function (f, layer) {
      var p = f.properties, h = p.h === null ? "height unknown" : "height " + p.h + " m";
      var low = p.low ? ", below the flight altitude (" + D.altitude_m + " m): flown over" : "";
      layer.bindTooltip("OSM " + esc(p.id) + ", " + h + low, {sticky: true});
    }
  }).addTo(map);
  var nb = D.buildings.features.length;
  var over = D.buildings.features.filter(function (f) { return f.properties.low; }).length;
  overlays["buildings (" + nb + (over ? ", " + over + " flown over" : "") + ")"] = buildings;
  api.layers.buildings = buildings;
  if (D.no_fly && D.no_fly.features.length) {
    overlays["no-fly zones"] = L.geoJSON(D.no_fly, {
      renderer: renderer,
      style: {color: "#b00020", weight: 2, fillColor: "#ff5a6e", fillOpacity: 0.25},
      onEachFeature: function (f, layer) { layer.bindTooltip("no-fly zone " + esc(f.properties.id)); }
    }).addTo(map);
  }

  [["start", D.start, "#ffd700"], ["goal", D.goal, "#ff4500"]].forEach(function (e) {
    L.circleMarker([e[1][1], e[1][0]], {renderer: renderer, radius: 8, color: "#000",
                                         weight: 2, fillColor: e[2], fillOpacity: 1})
      .bindTooltip(e[0] + " (" + e[1][2] + ", " + e[1][3] + ")").addTo(ends);
  });
  overlays["start and goal"] = ends;

  // each algorithm: its path (the mission's waypoints, or the cell path without a mission)
  D.results.forEach(function (r) {
    var color = COLORS[r.algorithm] || "#9467bd";
    var group = L.layerGroup().addTo(map);
    api.groups[r.algorithm] = group;
    var pts = r.waypoints ? r.waypoints.map(function (w) { return [w[1], w[0]]; })
                          : r.path.map(function (c) { return [c[1], c[0]]; });
    if (pts.length) {
      var line = L.polyline(pts, {renderer: renderer, color: color, weight: 3, opacity: 0.9,
                                   dashArray: r.waypoints ? null : "6 6"}).addTo(group);
      line.bindTooltip(r.label + (r.waypoints ? "" : " (cell path, no mission)"), {sticky: true});
      api.paths[r.algorithm] = line;
      if (r.end === "rtl" && r.waypoints) {  // the straight return home, as flown
        L.polyline([pts[pts.length - 1], [D.start[1], D.start[0]]],
                   {renderer: renderer, color: color, weight: 2, opacity: 0.8, dashArray: "2 6"})
          .bindTooltip(r.label + ": return to launch").addTo(group);
      }
    }
    if (r.waypoints) {
      api.waypoints[r.algorithm] = r.waypoints.map(function (w, i) {
        var m = L.circleMarker([w[1], w[0]], {renderer: renderer, radius: 5, color: color,
                                              weight: 2, fillColor: "#ffffff", fillOpacity: 1});
        m.bindPopup("<b>" + r.label + "</b> waypoint " + (i + 1) + " of " + r.waypoints.length +
                    "<br>lon " + w[0].toFixed(7) + ", lat " + w[1].toFixed(7) +
                    "<br>altitude " + w[2] + " m above takeoff", {className: "wp-popup"});
        m.addTo(group);
        return m;
      });
    }
    overlays['<span style="color:' + color + '">&#9632;</span> ' + r.label] = group;
  });

  L.control.layers(null, overlays, {collapsed: false, position: "topright"}).addTo(map);
  L.control.scale({imperial: false, maxWidth: 160}).addTo(map);
  var North = L.Control.extend({
    options: {position: "topleft"},
    onAdd: function () {
      var d = L.DomUtil.create("div", "north-arrow");
      d.innerHTML = "&#8593;<br>N";
      d.title = "north is up";
      return d;
    }
  });
  new North().addTo(map);
  var bb = D.bbox;
  map.fitBounds([[bb[1], bb[0]], [bb[3], bb[2]]]);
  map.setMinZoom(map.getZoom() - 3);

  // click on the map: the cell (x, y) and lon/lat, by the bilinear lookup of cell coordinates
  function cellOf(lon, lat) {
    var L2 = D.lookup, n = L2.n - 1;
    var u = (lon - L2.lon0) / (L2.lon1 - L2.lon0) * n, v = (lat - L2.lat0) / (L2.lat1 - L2.lat0) * n;
    if (u < 0 || v < 0 || u > n || v > n) return null;
    var i = Math.min(Math.floor(u), n - 1), j = Math.min(Math.floor(v), n - 1);
    var fu = u - i, fv = v - j;
    function at(a, jj, ii) { return a[jj * L2.n + ii]; }
    function lerp(a) {
      return (1 - fv) * ((1 - fu) * at(a, j, i) + fu * at(a, j, i + 1)) +
             fv * ((1 - fu) * at(a, j + 1, i) + fu * at(a, j + 1, i + 1));
    }
    var x = Math.floor(lerp(L2.x)), y = Math.floor(lerp(L2.y));
    if (x < 0 || y < 0 || x >= D.width || y >= D.height) return null;
    return [x, y];
  }
  api.cellOf = cellOf;
  map.on("click", function (e) {
    var c = cellOf(e.latlng.lng, e.latlng.lat);
    var ll = e.latlng.lng.toFixed(6) + "," + e.latlng.lat.toFixed(6);
    var html = c ? "cell (" + c[0] + ", " + c[1] + ")" : "outside the grid";
    html += "<br>lon/lat " + ll + "<br><code>--start-lonlat " + ll + "</code>";
    L.popup({className: "click-popup"}).setLatLng(e.latlng).setContent(html).openOn(map);
  });

  // the side panel: the table, the run, the files, the convergence plot
  var smooth = D.results.some(function (r) { return r.smoothed_m !== null; });
  var rows = D.results.map(function (r) {
    return "<tr data-algorithm='" + r.algorithm + "'><td>" + r.label + "</td><td>" + r.status +
      "</td><td class='n'>" + fmt(r.cost, 2) + "</td>" + (D.has_cost ? "<td class='n'>" + fmt(r.risk, 2) + "</td>" : "") +
      "<td class='n'>" + r.steps + "</td><td class='n'>" + fmt(r.length_m, 1) +
      "</td><td class='n'>" + fmt(r.clearance_m, 2) + "</td><td class='n'>" + fmt(r.seconds, 3) + "</td>" +
      (smooth ? "<td class='n'>" + fmt(r.smoothed_m, 1) + "</td>" : "") + "</tr>";
  }).join("");
  var riskHead = D.has_cost ? "<th title='cost above length, under weight " + D.risk_weight +
    "'>risk (w=" + D.risk_weight + ")</th>" : "";
  document.getElementById("table").innerHTML =
    "<tr><th>algorithm</th><th>status</th><th>cost</th>" + riskHead +
    "<th>steps</th><th>length m</th><th>clearance m</th><th>seconds</th>" +
    (smooth ? "<th>smoothed m</th>" : "") + "</tr>" + rows;
  document.getElementById("notes").innerHTML = D.results.filter(function (r) { return r.note; })
    .map(function (r) { return "<li>" + esc(r.label) + ": " + esc(r.note) + "</li>"; }).join("");
  document.getElementById("seed").textContent = D.seed === null ? "-" : String(D.seed);
  document.getElementById("command").textContent = D.command;
  document.getElementById("grid").textContent = D.grid_line;
  document.getElementById("ground").textContent = D.ground_line || "";
  if (D.profile) {  // profile.png beside the page: ground, roofs, flight, clearance, ceiling
    var box = document.getElementById("profile-box");
    var h = document.createElement("h2");
    h.textContent = "Altitude profile";
    var img = document.createElement("img");
    img.src = "profile.png";
    img.alt = "altitude profile along each mission";
    img.style.width = "100%";
    box.appendChild(h);
    box.appendChild(img);
  }
  document.getElementById("files").innerHTML = D.files.map(function (f) {
    return "<a href='" + esc(encodeURI(f)) + "'>" + esc(f) + "</a>";
  }).join(" ");
  drawConvergence(document.getElementById("convergence"), D.results.filter(function (r) {
    return r.history && r.history.length > 1;
  }));
  api.ready = true;

  function drawConvergence(svg, series) {
    var W = 360, H = 190, ml = 52, mr = 8, mt = 8, mb = 30, ns = "http://www.w3.org/2000/svg";
    svg.setAttribute("viewBox", "0 0 " + W + " " + H);
    if (!series.length) { document.getElementById("conv-box").style.display = "none"; return; }
    var lo = Infinity, hi = -Infinity, n = 0;
    series.forEach(function (s) { s.history.forEach(function (v) {
      if (v > 0 && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } });
      n = Math.max(n, s.history.length); });
    if (hi <= lo) { hi = lo * 1.01; }
    var l0 = Math.log10(lo), l1 = Math.log10(hi);
    function X(i) { return ml + (W - ml - mr) * i / Math.max(n - 1, 1); }
    function Y(v) { return mt + (H - mt - mb) * (1 - (Math.log10(v) - l0) / (l1 - l0)); }
    function el(tag, attrs, text) {
      var e = document.createElementNS(ns, tag);
      for (var k in attrs) e.setAttribute(k, attrs[k]);
      if (text !== undefined) e.textContent = text;
      svg.appendChild(e);
      return e;
    }
    el("rect", {x: ml, y: mt, width: W - ml - mr, height: H - mt - mb, fill: "none", stroke: "#999"});
    [lo, Math.sqrt(lo * hi), hi].forEach(function (v) {
      el("text", {x: ml - 4, y: Y(v) + 4, "text-anchor": "end", "font-size": 10}, v.toFixed(1));
    });
    el("text", {x: (W + ml) / 2, y: H - 4, "text-anchor": "middle", "font-size": 10}, "generation");
    el("text", {x: ml, y: H - 16, "font-size": 10}, "0");
    el("text", {x: W - mr, y: H - 16, "text-anchor": "end", "font-size": 10}, String(n - 1));
    series.forEach(function (s, k) {
      var d = s.history.map(function (v, i) { return (i ? "L" : "M") + X(i).toFixed(1) + " " + Y(Math.max(v, lo)).toFixed(1); }).join(" ");
      el("path", {d: d, fill: "none", stroke: COLORS[s.algorithm] || "#9467bd", "stroke-width": 1.6, "class": "conv-" + s.algorithm});
      el("text", {x: W - mr - 4, y: mt + 12 + 12 * k, "text-anchor": "end", "font-size": 10,
                  fill: COLORS[s.algorithm] || "#9467bd"}, s.label);
    });
  }
})();
