// Index page: filter the scene table by name and status. Plain DOM, no network,
// so the report works from file://.
"use strict";

(function () {
  const nameInput = document.getElementById("filter-name");
  const statusSelect = document.getElementById("filter-status");
  const counter = document.getElementById("filter-count");
  const rows = Array.from(document.querySelectorAll("table.scenes tbody tr"));

  function apply() {
    const needle = nameInput.value.trim().toLowerCase();
    const status = statusSelect.value;
    let shown = 0;
    for (const row of rows) {
      const visible = row.dataset.name.toLowerCase().includes(needle) &&
        (status === "" || row.dataset.status === status);
      row.hidden = !visible;
      shown += visible ? 1 : 0;
    }
    counter.textContent = `${shown} of ${rows.length} shown`;
  }

  nameInput.addEventListener("input", apply);
  statusSelect.addEventListener("change", apply);
  apply();
})();
