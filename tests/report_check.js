// Injected into a copy of the report by tests/test_report.py and run by headless Chromium
// (--dump-dom): checks that every figure decoded and that nothing is wider than the page:
// no element's content overflows it, no table scrolls inside its box (a column behind a
// scrollbar is a column lost in print), no cell clips its text.
window.addEventListener("load", function () {
  var out = {images: 0, tables: 0, broken: [], overflow: [], width: document.documentElement.clientWidth};
  var imgs = document.querySelectorAll("img");
  for (var i = 0; i < imgs.length; i++) {
    out.images++;
    var im = imgs[i];
    if (!im.complete || im.naturalWidth === 0) out.broken.push(im.alt || ("image " + i));
    if (im.getBoundingClientRect().right > out.width + 1) out.overflow.push("image wider than the page: " + im.alt);
  }
  var els = document.querySelectorAll("h1, h2, h3, p, li, figcaption, .table-wrap, table, main, section, nav, footer");
  for (var j = 0; j < els.length; j++) {
    var e = els[j];
    var what = e.tagName + (e.className ? "." + e.className : "") + ": " + (e.textContent || "").slice(0, 60);
    if (e.tagName === "TABLE") out.tables++;
    if (e.scrollWidth > e.clientWidth + 1) out.overflow.push("content wider than its box: " + what);
    if (e.getBoundingClientRect().right > out.width + 1) out.overflow.push("outside the page: " + what);
  }
  var cells = document.querySelectorAll("td, th");
  for (var k = 0; k < cells.length; k++) {
    var c = cells[k];
    if (c.scrollWidth > c.clientWidth + 1) out.overflow.push("cell: " + c.textContent.slice(0, 60));
    if (c.getBoundingClientRect().right > out.width + 1) out.overflow.push("cell outside the page: " + c.textContent.slice(0, 60));
  }
  var pre = document.createElement("pre");
  pre.id = "acc-bench-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
