// Jobs list: fill in the trust-report verdict of finished jobs whose report was not computed yet (two at a time).
(function () {
  "use strict";
  const cells = Array.from(document.querySelectorAll("a.lazy-verdict"));
  async function fill(link) {
    const id = link.closest("tr").dataset.job;
    try {
      const r = await fetch(`/jobs/${id}/report`, {credentials: "same-origin"});
      if (!r.ok) return;
      const report = await r.json();
      const span = document.createElement("span");
      span.className = `verdict ${report.verdict}`;
      span.textContent = report.verdict;
      link.replaceWith(span);
    } catch (e) { /* keep the link */ }
  }
  async function worker() { while (cells.length) await fill(cells.shift()); }
  worker(); worker();
})();
