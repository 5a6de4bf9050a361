(function () {
  "use strict";
  var imgs = document.querySelectorAll("img.px");
  var buttons = document.querySelectorAll("button[data-zoom]");
  function zoom(s) {
    imgs.forEach(function (img) {
      img.width = Number(img.dataset.w) * s;
      img.height = Number(img.dataset.h) * s;
    });
    buttons.forEach(function (b) { b.classList.toggle("on", Number(b.dataset.zoom) === s); });
  }
  buttons.forEach(function (b) {
    b.addEventListener("click", function () { zoom(Number(b.dataset.zoom)); });
  });
  // hover a render to see the golden in its place (and the golden to see the render)
  document.querySelectorAll("img[data-swap]").forEach(function (img) {
    var own = img.getAttribute("src");
    var other = img.dataset.swap;
    img.addEventListener("mouseenter", function () { img.setAttribute("src", other); });
    img.addEventListener("mouseleave", function () { img.setAttribute("src", own); });
  });
  // flicker / swipe between any two frames of the strip
  var ia = document.getElementById("cmp-img-a");
  var ib = document.getElementById("cmp-img-b");
  var sa = document.getElementById("cmp-a");
  var sb = document.getElementById("cmp-b");
  var pos = document.getElementById("cmp-pos");
  if (ia && ib && sa && sb && pos) {
    var timer = null;
    var mode = function () {
      var m = document.querySelector("input[name=cmp-mode]:checked");
      return m ? m.value : "swipe";
    };
    var update = function () {
      ia.setAttribute("src", sa.value);
      ib.setAttribute("src", sb.value);
      if (timer !== null) { clearInterval(timer); timer = null; }
      ib.style.visibility = "visible";
      if (mode() === "swipe") {
        ib.style.clipPath = "inset(0 " + (100 - Number(pos.value)) + "% 0 0)";
      } else {
        ib.style.clipPath = "none";
        timer = setInterval(function () {
          ib.style.visibility = ib.style.visibility === "hidden" ? "visible" : "hidden";
        }, 500);
      }
    };
    [sa, sb, pos].forEach(function (el) { el.addEventListener("input", update); });
    [sa, sb].forEach(function (el) { el.addEventListener("change", update); });
    document.querySelectorAll("input[name=cmp-mode]").forEach(function (el) {
      el.addEventListener("change", update);
    });
    update();
  }
})();
