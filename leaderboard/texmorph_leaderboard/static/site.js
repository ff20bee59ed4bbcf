// texmorph site: sortable tables (click a column title; or open a page with #sort=<column>[:asc|:desc])
(function () {
  function sortTable(table, col, dir) {
    const body = table.tBodies[0];
    const rows = Array.from(body.rows);
    const idx = Array.from(table.tHead.rows[0].cells).findIndex(th => th.dataset.col === col);
    if (idx < 0) return false;
    const th = table.tHead.rows[0].cells[idx];
    const higher = th.dataset.higher === "true";
    const order = dir || th.dataset.next || (higher ? "desc" : "asc");
    const key = r => {
      const v = r.cells[idx].dataset.value;
      return v === undefined || v === "" ? null : (isNaN(Number(v)) ? v : Number(v));
    };
    rows.sort((a, b) => {
      const x = key(a), y = key(b);
      if (x === null && y === null) return 0;
      if (x === null) return 1;  // missing values last, whatever the order
      if (y === null) return -1;
      const c = x < y ? -1 : x > y ? 1 : 0;
      return order === "asc" ? c : -c;
    });
    rows.forEach(r => body.appendChild(r));
    Array.from(table.tHead.rows[0].cells).forEach(c => c.removeAttribute("aria-sort"));
    th.setAttribute("aria-sort", order === "asc" ? "ascending" : "descending");
    th.dataset.next = order === "asc" ? "desc" : "asc";
    table.dataset.sortedBy = col + ":" + order;
    return true;
  }
  function init() {
    document.querySelectorAll("table.sortable").forEach(table => {
      Array.from(table.tHead.rows[0].cells).forEach(th => {
        if (!th.dataset.col) return;
        th.tabIndex = 0;
        th.addEventListener("click", () => sortTable(table, th.dataset.col));
        th.addEventListener("keydown", e => { if (e.key === "Enter") sortTable(table, th.dataset.col); });
      });
    });
    const m = /#sort=([\w-]+)(?::(asc|desc))?/.exec(window.location.hash);
    if (m) document.querySelectorAll("table.sortable").forEach(t => sortTable(t, m[1], m[2]));
  }
  document.addEventListener("DOMContentLoaded", init);
  window.addEventListener("load", () => {
    const broken = Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0);
    document.body.dataset.brokenImages = String(broken.length);
    document.body.dataset.ready = "true";
  });
})();
