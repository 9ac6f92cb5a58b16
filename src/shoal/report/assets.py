"""Inline CSS and JavaScript of the HTML report (no external resources)."""

from __future__ import annotations

#: Installed first in <head>: every script error (and unhandled promise rejection) is
#: collected in ``window.__shoal_errors`` and, on load, written into ``#shoal-errors``
#: (``data-count``) together with the number of plots that rendered an SVG
#: (``#shoal-status[data-plots-rendered]``), so a headless browser's DOM dump shows both.
ERROR_TRAP_JS = r"""
window.__shoal_errors = [];
window.onerror = function (msg, src, line, col, err) {
  window.__shoal_errors.push(String(msg) + " (line " + line + ":" + col + ")");
  return false;
};
window.addEventListener("unhandledrejection", function (ev) {
  window.__shoal_errors.push("unhandled rejection: " + String(ev.reason));
});
window.addEventListener("load", function () {
  setTimeout(function () {
    var plots = document.querySelectorAll(".js-plotly-plot");
    var rendered = 0;
    plots.forEach(function (p) { if (p.querySelector("svg")) { rendered += 1; } });
    var st = document.getElementById("shoal-status");
    if (st) {
      st.setAttribute("data-plots", String(plots.length));
      st.setAttribute("data-plots-rendered", String(rendered));
      st.textContent = rendered + " of " + plots.length + " interactive plots rendered";
    }
    var el = document.getElementById("shoal-errors");
    if (el) {
      el.setAttribute("data-count", String(window.__shoal_errors.length));
      el.textContent = window.__shoal_errors.join("\n");
      el.hidden = window.__shoal_errors.length === 0;
    }
  }, 0);
});
"""

#: A small table sorter: click a header of ``table.sortable`` to sort by that column,
#: click again to reverse.  Cells may carry ``data-sort`` (the value to sort by);
#: numbers sort numerically, empty / NaN / "—" cells always last.
SORTER_JS = r"""
(function () {
  function key(cell) {
    var raw = cell.hasAttribute("data-sort") ? cell.getAttribute("data-sort") : cell.textContent;
    raw = (raw || "").trim();
    if (raw === "" || raw === "—" || raw.toLowerCase() === "nan") { return {kind: 2, v: 0}; }
    var num = Number(raw);
    if (!isNaN(num)) { return {kind: 0, v: num}; }
    return {kind: 1, v: raw.toLowerCase()};
  }
  function compare(a, b, dir) {
    if (a.kind === 2 || b.kind === 2) { return a.kind === b.kind ? 0 : (a.kind === 2 ? 1 : -1); }
    if (a.kind !== b.kind) { return (a.kind - b.kind) * dir; }
    if (a.v < b.v) { return -dir; }
    if (a.v > b.v) { return dir; }
    return 0;
  }
  function sortTable(table, col, dir) {
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    var keyed = rows.map(function (r, i) { return {r: r, k: key(r.cells[col]), i: i}; });
    keyed.sort(function (x, y) { return compare(x.k, y.k, dir) || (x.i - y.i); });
    keyed.forEach(function (x) { body.appendChild(x.r); });
    var ths = table.tHead.rows[0].cells;
    for (var j = 0; j < ths.length; j++) {
      ths[j].setAttribute("aria-sort", j === col ? (dir > 0 ? "ascending" : "descending") : "none");
    }
  }
  function install(root) {
    (root || document).querySelectorAll("table.sortable").forEach(function (table) {
      if (!table.tHead) { return; }
      var ths = table.tHead.rows[0].cells;
      Array.prototype.forEach.call(ths, function (th, col) {
        th.addEventListener("click", function () {
          var dir = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
          sortTable(table, col, dir);
        });
      });
    });
  }
  window.shoalSort = {key: key, compare: compare, sortTable: sortTable, install: install};
  if (typeof document !== "undefined" && document.addEventListener) {
    document.addEventListener("DOMContentLoaded", function () { install(document); });
  }
})();
"""

CSS = r"""
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto; max-width: 1250px;
       padding: 0 1.2em 3em; color: #222; line-height: 1.4; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 2px solid #ddd; padding-bottom: 0.2em; margin-top: 2em; }
h3 { margin-top: 1.4em; }
.muted { color: #666; } .small { font-size: 0.85em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.86em; }
th, td { border: 1px solid #ddd; padding: 3px 7px; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
table.sortable { display: block; max-width: 100%; overflow-x: auto; }
table.sortable th { cursor: pointer; background: #f4f4f4; user-select: none; }
table.sortable th::after { content: " \2195"; color: #aaa; }
table.sortable th[aria-sort="ascending"]::after { content: " \2191"; color: #333; }
table.sortable th[aria-sort="descending"]::after { content: " \2193"; color: #333; }
tr.diverged td { background: #fde8e8; }
.badge { display: inline-block; padding: 0 6px; border-radius: 8px; font-size: 0.8em; color: #fff; }
.badge.ok { background: #2e7d32; } .badge.bad { background: #c62828; }
.alert { background: #fde8e8; border-left: 5px solid #c62828; padding: 0.5em 1em; margin: 1em 0; }
.grid { display: flex; flex-wrap: wrap; gap: 1.5em; align-items: flex-start; }
code, pre { background: #f6f6f6; padding: 1px 4px; border-radius: 3px; }
pre#shoal-errors { color: #c62828; }
details > summary { cursor: pointer; font-weight: 600; margin: 0.6em 0; }
nav a { margin-right: 1em; }
img.static { max-width: 100%; border: 1px solid #eee; }
.grid > .plot { flex: 1 1 480px; min-width: 360px; }
details.case > summary h2 { display: inline; }
details.case { border-top: 1px solid #ddd; }
"""

#: Folded case sections (``details.case``): a link to ``#case-X`` opens its section, and the
#: plotly plots of a section are resized when it opens (they were drawn while it was folded).
DETAILS_JS = r"""
(function () {
  function openTarget() {
    var id = decodeURIComponent(location.hash.slice(1));
    var el = id ? document.getElementById(id) : null;
    if (el && el.tagName === "DETAILS") { el.open = true; }
  }
  window.addEventListener("hashchange", openTarget);
  window.addEventListener("load", openTarget);
  document.addEventListener("toggle", function (ev) {
    var d = ev.target;
    if (!d.open || !window.Plotly) { return; }
    d.querySelectorAll(".js-plotly-plot").forEach(function (p) { window.Plotly.Plots.resize(p); });
  }, true);
})();
"""
