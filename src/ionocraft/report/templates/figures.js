window.addEventListener("load", function () {
  var images = document.images, loaded = 0;
  for (var i = 0; i < images.length; i++) {
    if (images[i].complete && images[i].naturalWidth > 0) { loaded += 1; }
  }
  document.body.setAttribute("data-figures-loaded", String(loaded));
  document.body.setAttribute("data-figures-total", String(images.length));
});
