// Marks on <body> how many of the page's images loaded (data-images-total, data-images-loaded), once
// they all settle: the suite opens the built site in headless Chromium and reads the marks
// (tests/test_docs_site.py). Nothing else on the page depends on it.
window.addEventListener("load", function () {
  var images = Array.prototype.slice.call(document.images);
  var loaded = images.filter(function (img) { return img.complete && img.naturalWidth > 0; });
  document.body.setAttribute("data-images-total", String(images.length));
  document.body.setAttribute("data-images-loaded", String(loaded.length));
});
