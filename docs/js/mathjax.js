// MathJax for the guide's arithmatex blocks (\( \), \[ \]) and the notebooks' $ $, $$ $$.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true
  },
  options: {
    ignoreHtmlClass: "highlight|jp-OutputArea|md-search"  // code and printed output are no math
  }
};

document$.subscribe(() => {  // Material's instant navigation: typeset each new page
  if (window.MathJax && MathJax.typesetPromise) {
    MathJax.startup.output.clearCache();
    MathJax.typesetClear();
    MathJax.texReset();
    MathJax.typesetPromise();
  }
});
