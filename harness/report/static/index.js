// Index pages: filter the scene table by name and status, sort it by a column, flip a scene's thumbnail
// between custom and Mitsuba. Plain DOM, no network, so the report works from file://.
"use strict";

(function () {
  const table = document.querySelector("table.scenes");
  if (!table) return;

  // ---- filter --------------------------------------------------------------------------------------------

  const nameInput = document.getElementById("filter-name");
  const statusSelect = document.getElementById("filter-status");
  const counter = document.getElementById("filter-count");
  const rows = Array.from(table.querySelectorAll("tbody tr"));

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

  if (nameInput && statusSelect && counter) {
    nameInput.addEventListener("input", apply);
    statusSelect.addEventListener("change", apply);
    apply();
  }

  // ---- sort: a header with data-sort-type sorts the rows of tbody.sortable by its column --------------------
  // Each cell's data-sort holds the key (a number, "Infinity", or text); data-sort2 breaks ties. Empty keys
  // (not measured) go last either way. A second click reverses; the first click on a number column puts the
  // largest first (the worst check, the slowest scene), on a text column A to Z.

  const body = table.querySelector("tbody.sortable");

  function key(cell, attribute, numeric) {
    const text = cell ? (cell.dataset[attribute] ?? "") : "";
    if (text === "") return null;
    return numeric ? Number(text) : text.toLowerCase();
  }

  function compare(a, b, direction) {
    if (a === b) return 0;
    if (a === null) return 1;
    if (b === null) return -1;
    return (a < b ? -1 : 1) * direction;
  }

  function sortBy(header) {
    const column = Array.from(header.parentElement.children).indexOf(header);
    const numeric = header.dataset.sortType === "number";
    const current = header.getAttribute("aria-sort");
    const ascending = current ? current === "descending" : !numeric;
    for (const other of header.parentElement.children) other.removeAttribute("aria-sort");
    header.setAttribute("aria-sort", ascending ? "ascending" : "descending");
    const direction = ascending ? 1 : -1;
    const sorted = Array.from(body.rows).map((row, index) => ({ row, index })).sort((x, y) => {
      const cx = x.row.cells[column], cy = y.row.cells[column];
      return compare(key(cx, "sort", numeric), key(cy, "sort", numeric), direction) ||
        compare(key(cx, "sort2", numeric), key(cy, "sort2", numeric), direction) || x.index - y.index;
    });
    for (const { row } of sorted) body.appendChild(row);
  }

  if (body) {
    for (const header of table.querySelectorAll("thead th[data-sort-type]")) {
      header.tabIndex = 0;
      header.addEventListener("click", (event) => {
        if (!event.target.closest("a")) sortBy(header); // a heading's link (the matrix) opens its report
      });
      header.addEventListener("keydown", (event) => {
        if (event.key === "Enter" || event.key === " ") {
          event.preventDefault();
          sortBy(header);
        }
      });
    }
  }

  // ---- flip: hover shows Mitsuba, a click keeps it (pinned) until the next click ---------------------------

  const flips = Array.from(document.querySelectorAll(".flip"));

  function show(flip, side) {
    flip.dataset.shown = side;
    const label = flip.querySelector(".flip-label");
    if (label) label.textContent = side === "reference" ? "Mitsuba" : "custom";
  }

  function resting(flip) {
    return flip.classList.contains("pinned") ? "reference" : "custom";
  }

  for (const flip of flips) {
    flip.addEventListener("mouseenter", () => show(flip, resting(flip) === "custom" ? "reference" : "custom"));
    flip.addEventListener("mouseleave", () => show(flip, resting(flip)));
    const toggle = () => {
      flip.classList.toggle("pinned");
      show(flip, resting(flip));
    };
    flip.addEventListener("click", toggle);
    flip.addEventListener("keydown", (event) => {
      if (event.key === "Enter" || event.key === " ") {
        event.preventDefault();
        toggle();
      }
    });
  }

  const flipAll = document.getElementById("flip-all");
  if (flipAll) {
    flipAll.addEventListener("click", () => {
      const toReference = flipAll.dataset.shown !== "reference";
      flipAll.dataset.shown = toReference ? "reference" : "custom";
      flipAll.textContent = toReference ? "show custom in every row" : "show Mitsuba in every row";
      for (const flip of flips) {
        flip.classList.toggle("pinned", toReference);
        show(flip, resting(flip));
      }
    });
  }
})();
