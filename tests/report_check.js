// Injected into a copy of the report by tests/test_report.py and run by headless Chromium
// (--dump-dom): checks that every figure decoded and that no element's content overflows it.
window.addEventListener("load", function () {
  var out = {images: 0, broken: [], overflow: [], width: document.documentElement.clientWidth};
  var imgs = document.querySelectorAll("img");
  for (var i = 0; i < imgs.length; i++) {
    out.images++;
    var im = imgs[i];
    if (!im.complete || im.naturalWidth === 0) out.broken.push(im.alt || ("image " + i));
    if (im.getBoundingClientRect().right > out.width + 1) out.overflow.push("image wider than the page: " + im.alt);
  }
  // text must not overflow its box; a table may scroll inside its .table-wrap, which must not overflow
  var els = document.querySelectorAll("h1, h2, h3, p, li, figcaption, .table-wrap, main, section, nav, footer");
  for (var j = 0; j < els.length; j++) {
    var e = els[j];
    if (e.scrollWidth > e.clientWidth + 1 && !e.classList.contains("table-wrap")) {
      out.overflow.push(e.tagName + ": " + (e.textContent || "").slice(0, 60));
    }
    if (e.getBoundingClientRect().right > out.width + 1) {
      out.overflow.push("outside the page: " + e.tagName + " " + (e.textContent || "").slice(0, 60));
    }
  }
  var cells = document.querySelectorAll("td, th");
  for (var k = 0; k < cells.length; k++) {
    var c = cells[k];
    if (c.scrollWidth > c.clientWidth + 1) out.overflow.push("cell: " + c.textContent.slice(0, 60));
  }
  var pre = document.createElement("pre");
  pre.id = "acc-bench-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
