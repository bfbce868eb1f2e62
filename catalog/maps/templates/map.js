// driftnav offline map: layer checkboxes, the policy selector (one policy shown at a time), the
// cursor's coordinates, and the URL fragment "#hide=danger,bearing&policy=1&where=SX,SY" that
// opens the map in that state.
(function () {
  function params() {
    var out = {};
    (window.location.hash || '').replace(/^#/, '').split('&').forEach(function (kv) {
      var i = kv.indexOf('=');
      if (i > 0) { out[kv.slice(0, i)] = decodeURIComponent(kv.slice(i + 1)); }
    });
    return out;
  }
  var p = params();
  var hidden = p.hide ? p.hide.split(',') : [];

  function applyLayer(cb) {
    document.querySelectorAll(cb.getAttribute('data-target')).forEach(function (el) {
      el.style.display = cb.checked ? '' : 'none';
    });
  }
  document.querySelectorAll('input[data-target]').forEach(function (cb) {
    if (hidden.indexOf(cb.getAttribute('data-layer-type')) >= 0) { cb.checked = false; }
    cb.addEventListener('change', function () { applyLayer(cb); });
    applyLayer(cb);
  });

  function countArrows() {
    var shown = document.querySelector('#map .policy.shown') || document.getElementById('map');
    document.getElementById('arrow-count').textContent = String(shown.querySelectorAll('.bearing-arrow').length);
  }
  var select = document.getElementById('policy-select');
  function showPolicy(i) {
    document.querySelectorAll('#map .policy').forEach(function (g) {
      var on = g.getAttribute('data-index') === String(i);
      g.style.display = on ? '' : 'none';
      g.classList.toggle('shown', on);
    });
    document.querySelectorAll('.policy-legend').forEach(function (d) {
      d.style.display = d.getAttribute('data-index') === String(i) ? '' : 'none';
    });
    countArrows();
  }
  if (select) {
    if (p.policy !== undefined && select.querySelector('option[value="' + p.policy + '"]')) { select.value = p.policy; }
    select.addEventListener('change', function () { showPolicy(select.value); });
    showPolicy(select.value);
  } else {
    countArrows();
  }
  var svg = document.getElementById('map');
  // the cursor's coordinates: SVG units are metres from the frame's north-west corner; lon/lat
  // from the cubic fit the page carries (data-lon-fit / data-lat-fit, catalog/maps/furniture.py)
  var readout = document.getElementById('cursor-readout');
  var x0 = +svg.getAttribute('data-xmin'), x1 = +svg.getAttribute('data-xmax');
  var y0 = +svg.getAttribute('data-ymin'), y1 = +svg.getAttribute('data-ymax');
  function coeffs(name) {
    var s = svg.getAttribute(name);
    return s ? s.split(',').map(Number) : null;
  }
  var cl = coeffs('data-lon-fit'), ca = coeffs('data-lat-fit');
  function cubic(c, u, v) {  // the terms of catalog/maps/furniture.py fit_terms, in its order
    var t = [1, u, v, u * u, u * v, v * v, u * u * u, u * u * v, u * v * v, v * v * v], s = 0;
    for (var i = 0; i < t.length; i++) { s += c[i] * t[i]; }
    return s;
  }
  function where(sx, sy) {
    var e = x0 + sx, n = y1 - sy;
    var text = 'E ' + Math.round(e).toLocaleString('en-US') + ' m, N ' + Math.round(n).toLocaleString('en-US') + ' m';
    if (cl && ca) {
      var u = (e - x0) / (x1 - x0), v = (n - y0) / (y1 - y0);
      var lon = cubic(cl, u, v), lat = cubic(ca, u, v);
      text += ' (' + Math.abs(lat).toFixed(5) + '°' + (lat >= 0 ? 'N' : 'S') + ' ' +
        Math.abs(lon).toFixed(5) + '°' + (lon >= 0 ? 'E' : 'W') + ')';
    }
    return text;
  }
  if (readout && p.where) {  // "#where=SX,SY" (SVG metres from the north-west corner) opens with that readout
    var w = p.where.split(',').map(Number);
    if (w.length === 2 && isFinite(w[0]) && isFinite(w[1])) { readout.textContent = where(w[0], w[1]); }
  }
  if (readout) {
    svg.addEventListener('mousemove', function (ev) {
      var m = svg.getScreenCTM();
      if (!m) { return; }
      var pt = svg.createSVGPoint();
      pt.x = ev.clientX; pt.y = ev.clientY;
      var p2 = pt.matrixTransform(m.inverse());
      readout.textContent = where(p2.x, p2.y);
    });
  }
  // a self-check of the drawing, as laid out by this browser: coordinate labels that overlap each
  // other, and a scale bar or north arrow that sticks out of the frame (body data attributes)
  function clash(a, b) { return a.left < b.right && b.left < a.right && a.top < b.bottom && b.top < a.bottom; }
  var labels = Array.prototype.map.call(document.querySelectorAll('#coordinates text'), function (t) {
    return t.getBoundingClientRect();
  });
  var overlaps = 0;
  for (var i = 0; i < labels.length; i++) {
    for (var j = i + 1; j < labels.length; j++) { if (clash(labels[i], labels[j])) { overlaps++; } }
  }
  var frame = document.getElementById('neatline');
  var outside = 0;
  if (frame) {
    var f = frame.getBoundingClientRect();
    ['scale-bar', 'north-arrow'].forEach(function (id) {
      var el = document.getElementById(id);
      if (!el) { return; }
      var r = el.getBoundingClientRect();
      if (r.left < f.left - 0.5 || r.right > f.right + 0.5 || r.top < f.top - 0.5 || r.bottom > f.bottom + 0.5) { outside++; }
    });
  }
  document.body.setAttribute('data-label-overlaps', String(overlaps));
  document.body.setAttribute('data-furniture-outside', String(outside));
  var box = svg.getBoundingClientRect();
  document.body.setAttribute('data-map-height', String(Math.round(box.height)));
  document.body.setAttribute('data-map-width', String(Math.round(box.width)));
  document.body.setAttribute('data-viewport-height', String(window.innerHeight));
  document.body.setAttribute('data-map-ready', '1');
})();
