/* Typeset the formulas pymdownx.arithmatex (generic mode) leaves in the page:
 * <span class="arithmatex">\( ... \)</span> inline and <div class="arithmatex">\[ ... \]</div>
 * displayed. KaTeX (assets/katex, vendored) renders them in place; nothing is fetched.
 * A formula KaTeX cannot parse is shown as its source in red (class katex-error) and
 * logged, so the docs tests, which look for katex-error, catch it. */
(function () {
  "use strict";

  function typeset(root) {
    var nodes = root.querySelectorAll(".arithmatex");
    for (var i = 0; i < nodes.length; i++) {
      var node = nodes[i];
      if (node.getAttribute("data-typeset") === "1") continue;
      var tex = node.textContent.trim();
      var display = node.tagName === "DIV";
      tex = tex.replace(/^\\[([]/, "").replace(/\\[)\]]$/, "");
      try {
        katex.render(tex, node, {
          displayMode: display,
          throwOnError: true,
          output: "htmlAndMathml",
        });
      } catch (err) {
        node.classList.add("katex-error");
        node.title = String(err);
        if (window.console) console.error("KaTeX: " + err + " in: " + tex);
      }
      node.setAttribute("data-typeset", "1");
    }
  }

  if (typeof document$ !== "undefined") {
    document$.subscribe(function () { typeset(document.body); });  // Material, instant loading too
  } else if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", function () { typeset(document.body); });
  } else {
    typeset(document.body);
  }
})();
