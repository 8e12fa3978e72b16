// Scene page pixel inspector: what the viewer (viewer.js) shows for the pixel
// under the cursor or pinned. One number format for every value (4
// significant digits, scientific below 1e-3 and from 1e4, as
// harness/report/pixels.py `number` writes the page), every digit in the
// cell's title and data-v; the pass or fail of each test comes from the
// judge (the per-pixel verdict bits of viewer_data.js), never recomputed here.
"use strict";

(function () {
  const MISS = -1;

  // Values the harness wrote as JSON strings (JSON has no inf or NaN).
  function numeric(value) {
    if (typeof value !== "string") return value;
    return { inf: Infinity, "-inf": -Infinity, nan: NaN }[value] ?? Number(value);
  }

  // The page's one number format (harness/report/pixels.py `number`).
  function number(value) {
    value = numeric(value);
    if (value === null || value === undefined) return "–";
    if (Number.isNaN(value)) return "nan";
    if (!Number.isFinite(value)) return value > 0 ? "inf" : "-inf";
    if (value === 0) return "0";
    if (Number.isInteger(value) && Math.abs(value) < 1e5) return String(value);
    const rounded = Number(value.toExponential(3)); // the format is chosen by the value as shown: 9999.7 is 1e4
    if (Math.abs(rounded) >= 1e-3 && Math.abs(rounded) < 1e4) return String(rounded);
    const [mantissa, exponent] = rounded.toExponential(3).split("e");
    return `${mantissa.replace(/\.?0+$/, "")}e${Number(exponent)}`;
  }

  // Every digit: the shortest text that reads back as the same value (9
  // digits at most for float32, JavaScript's own shortest form for float64).
  function full(value, dtype) {
    value = numeric(value);
    if (Number.isNaN(value)) return "nan";
    if (!Number.isFinite(value)) return value > 0 ? "inf" : "-inf";
    if (dtype === "float32") {
      for (let p = 1; p <= 9; p++) {
        const text = value.toPrecision(p);
        if (Math.fround(Number(text)) === value) return String(Number(text));
      }
    }
    return String(value);
  }

  function create(root, data) {
    const arrays = data.arrays;
    const tolerances = data.tolerances || {};
    const criteria = data.criteria || {};
    const tracedByPixel = new Map();
    for (const ray of data.traced_wrong || []) {
      if (!tracedByPixel.has(ray.pixel)) tracedByPixel.set(ray.pixel, []);
      tracedByPixel.get(ray.pixel).push(ray);
    }

    function node(key) {
      return root.querySelector(`[data-k="${key}"]`);
    }

    function text(key, value) {
      const el = node(key);
      if (el) { el.textContent = value; delete el.dataset.v; el.removeAttribute("title"); }
    }

    // A number cell: 4 digits shown, every digit in data-v and the title.
    function num(key, value, dtype) {
      const el = node(key);
      if (!el) return;
      el.textContent = number(value);
      el.dataset.v = full(value, dtype || "float64");
      el.title = el.dataset.v;
    }

    function at(name, i) {
      const a = arrays[name];
      return a ? a.values[i] : null;
    }

    function fails(name, i) {
      return Boolean(at("verdict", i) & (criteria[name] || 0));
    }

    function verdictCell(name, i, judged = true) {
      const el = node(`test-${name}-verdict`);
      if (!el) return;
      el.textContent = judged ? (fails(name, i) ? "fail" : "pass") : "not judged";
      el.className = judged ? `badge ${fails(name, i) ? "fail" : "pass"}` : "";
    }

    function clear() {
      for (const el of root.querySelectorAll("[data-k]")) {
        el.textContent = "";
        delete el.dataset.v;
        el.removeAttribute("title");
      }
      text("pixel", "–");
      const verdict = node("verdict");
      if (verdict) { verdict.className = "viewer-verdict"; delete verdict.dataset.verdict; }
    }

    function showVerdict(i) {
      const el = node("verdict");
      if (!el || !arrays.verdict) return;
      const failing = Object.keys(criteria).filter((name) => fails(name, i));
      el.dataset.verdict = failing.length ? "fail" : "pass";
      el.className = `viewer-verdict ${el.dataset.verdict}`;
      el.textContent = failing.length ? `fail: ${failing.map((n) => TEST_WORDS[n] || n).join(", ")}`
        : "pass: every test at this pixel is within its limit";
    }

    const TEST_WORDS = {
      primary: "primary ray wrong", radiance: data.alpha_pixel ? "z-test" : "radiance over its tolerance",
      t: "t error over t_rel_err_max", normal: "normal over normal_err_max_rad",
      shadow: "a shadow ray wrong", secondary: "a secondary ray wrong",
    };

    function showRadiance(i) {
      const custom = arrays.custom, reference = arrays.reference;
      ["r", "g", "b"].forEach((c, k) => {
        const j = 3 * i + k;
        if (custom) num(`custom-${c}`, custom.values[j], custom.dtype); else text(`custom-${c}`, "n/a");
        if (reference) num(`reference-${c}`, reference.values[j], reference.dtype); else text(`reference-${c}`, "n/a");
        // A difference of two floats is exact in float64.
        if (custom && reference) num(`difference-${c}`, Math.abs(custom.values[j] - reference.values[j]));
        else text(`difference-${c}`, "n/a");
      });
    }

    function hitOf(side, i) {
      const index = arrays[`${side}_index`], t = arrays[`${side}_t`];
      return { index: index ? index.values[i] : null, t: t ? t.values[i] : null, tType: t ? t.dtype : null };
    }

    // |t - t_exact| / |t_exact|, only where both name the same sphere; null elsewhere.
    function relativeError(hit, exact) {
      if (hit.t === null || exact.t === null || hit.index === null || hit.index === MISS || hit.index !== exact.index) {
        return null;
      }
      return Math.abs(hit.t - exact.t) / Math.abs(exact.t);
    }

    function showHits(i) {
      const exact = hitOf("exact", i);
      for (const row of ["custom", "reference", "exact"]) {
        const hit = hitOf(row, i);
        text(`${row}-index`, hit.index === null ? "n/a" : hit.index === MISS ? "miss" : String(hit.index));
        if (hit.t === null) text(`${row}-t`, "n/a"); else num(`${row}-t`, hit.t, hit.tType);
        if (row === "exact") continue;
        const err = relativeError(hit, exact);
        if (err === null) text(`${row}-t-err`, "–"); else num(`${row}-t-err`, err);
      }
      return { custom: hitOf("custom", i), exact, reference: hitOf("reference", i) };
    }

    function showTests(i, hits) {
      if ("primary" in criteria) {
        const label = at("custom_label", i);
        text("test-primary-value", label === null ? "n/a" : data.labels[label]);
        text("test-primary-limit", "the oracle's answer");
        verdictCell("primary", i);
      }
      if ("radiance" in criteria) showRadianceTest(i, hits);
      if ("t" in criteria) {
        const err = relativeError(hits.custom, hits.exact);
        if (err === null) text("test-t-value", "–"); else num("test-t-value", err);
        num("test-t-limit", tolerances.t_rel_err_max);
        verdictCell("t", i, err !== null);
      }
      if ("normal" in criteria) {
        const angle = at("normal_err", i);
        const judged = angle !== null && !Number.isNaN(angle);
        if (judged) num("test-normal-value", angle, "float32"); else text("test-normal-value", "–");
        num("test-normal-limit", tolerances.normal_err_max_rad);
        verdictCell("normal", i, judged);
      }
      for (const kind of ["shadow", "secondary"]) {
        if (!(kind in criteria)) continue;
        const rays = at(`${kind}_rays`, i) || 0, wrong = at(`${kind}_wrong`, i) || 0;
        text(`test-${kind}-value`, rays ? `${wrong} of ${rays} wrong` : "none traced");
        text(`test-${kind}-limit`, "0 wrong");
        verdictCell(kind, i, rays > 0);
      }
    }

    function showRadianceTest(i, hits) {
      if (data.alpha_pixel) {
        const p = at("p_value", i);
        if (p === null) text("test-radiance-value", "n/a"); else num("test-radiance-value", p, "float32");
        num("test-radiance-limit", data.alpha_pixel);
        verdictCell("radiance", i);
        return;
      }
      const custom = arrays.custom, reference = arrays.reference;
      if (!custom || !reference) return;
      // The worst channel against its own tolerance: abs + rel |Mitsuba| (harness/compare/images.py).
      let worst = -1, diff = 0, limit = 0;
      for (let k = 0; k < 3; k++) {
        const c = custom.values[3 * i + k], r = reference.values[3 * i + k];
        const tol = tolerances.pixel_abs_tol + tolerances.pixel_rel_tol * Math.abs(r);
        const ratio = Number.isFinite(c) ? Math.abs(c - r) / tol : Infinity;
        if (ratio > worst) { worst = ratio; diff = Math.abs(c - r); limit = tol; }
      }
      num("test-radiance-value", diff);
      num("test-radiance-limit", limit);
      const judged = fails("radiance", i) || (hits.custom.index === hits.reference.index
        && data.classes[at("ray_class", i)] !== "Mitsuba wrong");
      verdictCell("radiance", i, judged);
      if (!judged) node("test-radiance-verdict").textContent = "not judged (the hits differ)";
    }

    function showNormal(i) {
      const normal = arrays.custom_normal;
      if (!normal || at("custom_index", i) === MISS) {
        text("normal", normal ? "– (miss)" : "n/a");
        text("normal-err", "");
        return;
      }
      const v = [0, 1, 2].map((k) => normal.values[3 * i + k]);
      text("normal", `(${v.map(number).join(", ")})`);
      const angle = at("normal_err", i);
      text("normal-err", angle === null || Number.isNaN(angle) ? "not compared (another sphere than the exact one)"
        : `${number(angle)} rad from the exact normal (limit ${number(tolerances.normal_err_max_rad)})`);
    }

    function vector(values) {
      return `(${values.map(number).join(", ")})`;
    }

    function showTraced(i) {
      const el = node("traced");
      if (!el) return;
      el.textContent = "";
      for (const kind of ["shadow", "secondary"]) {
        const rays = at(`${kind}_rays`, i);
        if (rays === null) continue;
        const wrong = at(`${kind}_wrong`, i), listed = (tracedByPixel.get(i) || []).filter((r) => r.kind === kind);
        const p = document.createElement("p");
        p.className = `viewer-traced-summary ${wrong ? "fail" : "pass"}`;
        p.dataset.kind = kind;
        if (!rays) {
          p.textContent = `${kind} rays: none traced for this pixel`;
        } else if (!wrong) {
          const blocked = kind === "shadow" ? at("shadow_blocked", i) : null;
          p.textContent = `${kind} rays: ${rays}, all judged right` + (blocked === null ? ""
            : blocked ? ` (${blocked} found blocked: in shadow)` : " (none blocked: lit)");
        } else {
          p.textContent = `${kind} rays: ${wrong} of ${rays} judged wrong`
            + (listed.length < wrong ? ` (${listed.length} listed; the page keeps the first wrong rays only)` : "");
        }
        el.appendChild(p);
        if (!listed.length) continue;
        const list = document.createElement("ul");
        for (const ray of listed) {
          const li = document.createElement("li");
          li.className = "fail";
          li.dataset.kind = kind;
          const answer = (t, index) => (numeric(index) === MISS ? "miss" : `t ${number(t)}, sphere ${index}`);
          li.textContent = `${kind} ray: ${ray.label}. From ${vector(ray.origin)} along ${vector(ray.direction)}`
            + ` up to t ${number(ray.tmax)}; returned ${answer(ray.t, ray.index)}, exact ${answer(ray.exact_t, ray.exact_index)}`;
          list.appendChild(li);
        }
        el.appendChild(list);
      }
    }

    function show(pixel) {
      clear();
      if (!pixel) return;
      const i = pixel.y * data.width + pixel.x;
      text("pixel", `(${pixel.x}, ${pixel.y})`);
      const rayClass = at("ray_class", i);
      text("class", rayClass === null ? "" : data.classes[rayClass] || "");
      showVerdict(i);
      showRadiance(i);
      const hits = showHits(i);
      showTests(i, hits);
      showNormal(i);
      showTraced(i);
    }

    return { show };
  }

  window.HarnessInspector = { create, number, full, numeric };
})();
