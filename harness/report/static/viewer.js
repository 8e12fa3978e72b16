// Scene page image viewer: flicker, split, exposure, difference, the error
// on its fixed scale, the hit classes one by one, zoom (and fit to width), a
// walk through the worst pixels and a pixel inspector (inspector.js). Plain
// DOM and canvas, no network: the per-pixel data comes from viewer_data.js (a
// <script src>, since file:// pages may not fetch JSON), which
// harness/report/viewer_data.py writes.
"use strict";

(function () {
  const ZOOMS = [1, 2, 4, 8, 16];
  const DEFAULT_WIDTH_PX = 400; // the default zoom is the largest that fits this
  const WORST_ZOOM = 8; // stepping to a worst pixel zooms in at least this far, so that one pixel shows
  const FIT_MIN_SHARE = 0.5; // fit beside the inspector unless that leaves less than this share of the section
  const CLASS_OFF_RGB = [236, 236, 236]; // a hit class switched off (as the hit-class panels' background)
  const MISS = -1;
  const MISS_RGB = [34, 34, 34];
  const NONFINITE_RGB = [255, 0, 255]; // as in the report's PNGs: NaN cannot hide
  const DISAGREE_RGB = [255, 255, 255];
  const AGREE_RGB = [0, 0, 0];

  const root = document.getElementById("viewer");
  if (!root) return;
  const $ = (id) => document.getElementById(id);
  const el = {
    canvas: $("viewer-canvas"), frame: $("viewer-frame"), scroll: $("viewer-scroll"),
    label: $("viewer-label"), divider: $("viewer-divider"), marker: $("viewer-marker"),
    split: $("viewer-split"), exposure: $("viewer-exposure"), exposureValue: $("viewer-exposure-value"),
    diffExposure: $("viewer-diff-exposure"), diffExposureValue: $("viewer-diff-exposure-value"),
    zoomIn: $("viewer-zoom-in"), zoomOut: $("viewer-zoom-out"), zoomValue: $("viewer-zoom-value"),
    zoomFit: $("viewer-zoom-fit"), hold: $("viewer-hold"), message: $("viewer-message"),
    worstPrev: $("viewer-worst-prev"), worstNext: $("viewer-worst-next"), worstPos: $("viewer-worst-pos"),
    classToggles: $("viewer-class-toggles"), scale: $("viewer-scale"), inspector: $("viewer-inspector"),
  };
  const labels = { custom: root.dataset.customLabel, reference: root.dataset.referenceLabel };

  // ---- decoding: base64 -> zlib -> little-endian typed array ----------------

  const TYPES = {
    int8: [Int8Array, "getInt8"], int16: [Int16Array, "getInt16"], int32: [Int32Array, "getInt32"],
    float32: [Float32Array, "getFloat32"], float64: [Float64Array, "getFloat64"],
  };
  const HOST_IS_LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

  function base64Bytes(text) {
    const binary = atob(text);
    const bytes = new Uint8Array(binary.length);
    for (let i = 0; i < binary.length; i++) bytes[i] = binary.charCodeAt(i);
    return bytes;
  }

  async function inflate(bytes) {
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer();
  }

  function typedArray(buffer, dtype) {
    const [Type, getter] = TYPES[dtype];
    if (HOST_IS_LITTLE_ENDIAN) return new Type(buffer);
    // The file is little-endian; a big-endian host reads it value by value.
    const view = new DataView(buffer);
    const out = new Type(buffer.byteLength / Type.BYTES_PER_ELEMENT);
    for (let i = 0; i < out.length; i++) out[i] = view[getter](i * Type.BYTES_PER_ELEMENT, true);
    return out;
  }

  async function decodeArrays(records) {
    const arrays = {};
    for (const [name, record] of Object.entries(records)) {
      const values = typedArray(await inflate(base64Bytes(record.data)), record.dtype);
      arrays[name] = { values, dtype: record.dtype };
    }
    return arrays;
  }

  // ---- colour -----------------------------------------------------------------

  // IEC 61966-2-1 sRGB encoding of a linear value, clipped to [0, 1].
  function srgbEncode(linear) {
    if (!(linear > 0)) return 0;
    if (linear >= 1) return 1;
    return linear <= 0.0031308 ? 12.92 * linear : 1.055 * Math.pow(linear, 1 / 2.4) - 0.055;
  }

  function toByte(linear) {
    return Math.round(srgbEncode(linear) * 255);
  }

  // A distinct, stable colour per sphere index (golden-ratio hues), grey on a miss.
  function sphereColour(index) {
    if (index === MISS) return MISS_RGB;
    const hue = (index * 0.618033988749895 + 0.08) % 1;
    return hsvToRgb(hue, 0.55, 0.92);
  }

  function hsvToRgb(h, s, v) {
    const f = (n) => {
      const k = (n + h * 6) % 6;
      return Math.round(255 * (v - v * s * Math.max(0, Math.min(k, 4 - k, 1))));
    };
    return [f(5), f(3), f(1)];
  }

  // ---- state ------------------------------------------------------------------

  const state = {
    mode: "custom", // custom | reference | split | difference | error | classes
    holds: new Set(), // why the reference is held on screen: "area" (hovered), "focus", "shift"
    exposure: 0, diffExposure: 0, zoom: 1, split: 0,
    hover: null, pinned: null, // {x, y} in image pixels
    pointerInside: false, overImage: false,
    worst: -1, // the entry of the worst list shown last
    classesOn: new Set(), // hit-class codes drawn in the classes view
  };
  let data = null; // {width, height, classes, arrays, radiance, ...}: viewer_data.js, decoded
  let inspector = null;

  function held() {
    return state.holds.size > 0;
  }

  function shownMode() {
    return held() ? "reference" : state.mode;
  }

  // ---- drawing ----------------------------------------------------------------

  // Writes pixel i of one side (custom or reference) as bytes into rgba at o.
  function writeSide(rgba, o, side, i, scale) {
    if (data.radiance) {
      const image = data.arrays[side].values;
      writeLinear(rgba, o, image[3 * i] * scale, image[3 * i + 1] * scale, image[3 * i + 2] * scale);
    } else {
      writeRgb(rgba, o, sphereColour(indexOf(side, i)));
    }
  }

  function writeDifference(rgba, o, i, scale) {
    if (data.radiance) {
      const c = data.arrays.custom.values, r = data.arrays.reference.values;
      const k = 3 * i;
      writeLinear(rgba, o, Math.abs(c[k] - r[k]) * scale, Math.abs(c[k + 1] - r[k + 1]) * scale,
        Math.abs(c[k + 2] - r[k + 2]) * scale);
    } else {
      writeRgb(rgba, o, indexOf("custom", i) === indexOf("reference", i) ? AGREE_RGB : DISAGREE_RGB);
    }
  }

  // ---- the error on its fixed scale (harness/report/error_scale.py) ----------

  function hexRgb(hex) {
    const h = hex.replace("#", "");
    return [0, 2, 4].map((k) => parseInt(h.slice(k, k + 2), 16));
  }

  function errorScale() {
    const scale = data.error_scale;
    const colours = [];
    for (let k = 0; k < scale.colours.length; k += 6) colours.push(hexRgb(scale.colours.slice(k, k + 6)));
    const special = Object.fromEntries(Object.entries(scale.special).map(([k, v]) => [k, hexRgb(v)]));
    return { ...scale, lut: colours, rgb: special,
      logBottom: Math.log10(scale.bottom), logSpan: Math.log10(scale.top) - Math.log10(scale.bottom) };
  }

  // The error of pixel i that the error view shows, and what it is when it is no number.
  function errorOf(i) {
    const c = data.arrays.custom_index, e = data.arrays.exact_index, r = data.arrays.reference_index;
    if (data.error_kind === "radiance") {
      const a = data.arrays.custom.values, b = data.arrays.reference.values;
      const value = Math.max(Math.abs(a[3 * i] - b[3 * i]), Math.abs(a[3 * i + 1] - b[3 * i + 1]),
        Math.abs(a[3 * i + 2] - b[3 * i + 2]));
      if (c && r && c.values[i] !== r.values[i]) return { kind: "other" };
      if (c && r && c.values[i] === MISS && r.values[i] === MISS && value === 0) return { kind: "miss" };
      return { value };
    }
    const ci = c ? c.values[i] : MISS, ei = e ? e.values[i] : MISS;
    if (ci === MISS && ei === MISS) return { kind: "miss" };
    if (ci !== ei || !data.arrays.custom_t || !data.arrays.exact_t) return { kind: "other" };
    const t = data.arrays.custom_t.values[i], exact = data.arrays.exact_t.values[i];
    return { value: Math.abs(t - exact) / Math.abs(exact) };
  }

  function errorRgb(i) {
    const scale = data.scale, e = errorOf(i);
    if (e.kind) return scale.rgb[e.kind];
    if (!Number.isFinite(e.value)) return scale.rgb.nonfinite;
    if (e.value === 0) return scale.rgb.zero;
    const f = (Math.log10(e.value) - scale.logBottom) / scale.logSpan;
    if (f > 1) return scale.rgb.over;
    // As matplotlib's ListedColormap: index floor(f * N), the top end in the last colour.
    return scale.lut[Math.min(scale.lut.length - 1, Math.max(0, Math.floor(f * scale.lut.length)))];
  }

  function classRgb(i) {
    const code = data.arrays.ray_class ? data.arrays.ray_class.values[i] : 0;
    return state.classesOn.has(code) ? hexRgb(data.class_colours[code]) : CLASS_OFF_RGB;
  }

  function writeLinear(rgba, o, r, g, b) {
    if (!(Number.isFinite(r) && Number.isFinite(g) && Number.isFinite(b))) {
      writeRgb(rgba, o, NONFINITE_RGB);
      return;
    }
    rgba[o] = toByte(r); rgba[o + 1] = toByte(g); rgba[o + 2] = toByte(b); rgba[o + 3] = 255;
  }

  function writeRgb(rgba, o, rgb) {
    rgba[o] = rgb[0]; rgba[o + 1] = rgb[1]; rgba[o + 2] = rgb[2]; rgba[o + 3] = 255;
  }

  function indexOf(side, i) {
    const a = data.arrays[`${side}_index`];
    return a ? a.values[i] : MISS;
  }

  function draw() {
    const { width, height } = data;
    const mode = shownMode();
    const ctx = el.canvas.getContext("2d");
    const image = ctx.createImageData(width, height);
    const scale = Math.pow(2, state.exposure), diffScale = Math.pow(2, state.diffExposure);
    for (let y = 0; y < height; y++) {
      for (let x = 0; x < width; x++) {
        const i = y * width + x, o = 4 * i;
        if (mode === "difference") writeDifference(image.data, o, i, diffScale);
        else if (mode === "error") writeRgb(image.data, o, errorRgb(i));
        else if (mode === "classes") writeRgb(image.data, o, classRgb(i));
        else if (mode === "split") writeSide(image.data, o, x < state.split ? "custom" : "reference", i, scale);
        else writeSide(image.data, o, mode, i, scale);
      }
    }
    ctx.putImageData(image, 0, 0);
    el.divider.hidden = mode !== "split";
    el.scale.hidden = mode !== "error";
    el.classToggles.hidden = mode !== "classes";
    el.divider.style.left = `${state.split * state.zoom}px`;
    drawLabel(mode);
  }

  function drawLabel(mode) {
    const what = data.radiance ? "" : ": sphere index"; // without radiance the views are false colour
    const texts = {
      custom: labels.custom + what, reference: labels.reference + what + (held() ? " (held)" : ""),
      split: `◀ ${labels.custom} | ${labels.reference} ▶${what}`,
      difference: data.radiance ? `|${labels.custom} − ${labels.reference}|`
        : `sphere index: white where ${labels.custom} and ${labels.reference} differ`,
      error: data.error_kind === "radiance" ? `|${labels.custom} − ${labels.reference}|, largest channel, fixed log scale`
        : "relative t error against the exact root, fixed log scale",
      classes: "hit classes (tick the ones to show)",
    };
    el.label.textContent = texts[mode];
    el.label.dataset.shown = mode;
    // Dim the exposure that does not apply to what is shown.
    el.exposure.closest("label").classList.toggle("viewer-inactive", !["custom", "reference", "split"].includes(mode));
    el.diffExposure.closest("label").classList.toggle("viewer-inactive", mode !== "difference");
    for (const radio of root.querySelectorAll("input[name=viewer-mode]")) radio.checked = radio.value === state.mode;
  }

  // ---- zoom -------------------------------------------------------------------

  // A zoom from the buttons is one of ZOOMS; fit to width may give any other.
  function setZoom(zoom, anchor, fitted = false) {
    const old = state.zoom;
    state.zoom = Math.min(ZOOMS[ZOOMS.length - 1], Math.max(fitted ? 0.01 : ZOOMS[0], zoom));
    const w = `${data.width * state.zoom}px`, h = `${data.height * state.zoom}px`;
    el.canvas.style.width = w; el.canvas.style.height = h;
    el.frame.style.width = w; el.split.style.width = w;
    el.zoomValue.textContent = fitted ? `fit (${HarnessInspector.number(state.zoom)}×)` : `${state.zoom}×`;
    el.zoomOut.disabled = state.zoom <= ZOOMS[0];
    el.zoomIn.disabled = state.zoom >= ZOOMS[ZOOMS.length - 1];
    el.divider.style.left = `${state.split * state.zoom}px`;
    placeMarker();
    // Keep the image point under the cursor where it was (wheel zoom).
    if (anchor && old !== state.zoom) {
      const f = state.zoom / old;
      el.scroll.scrollLeft = (el.scroll.scrollLeft + anchor.x) * f - anchor.x;
      el.scroll.scrollTop = (el.scroll.scrollTop + anchor.y) * f - anchor.y;
    }
  }

  function stepZoom(direction, anchor) {
    // The next zoom of ZOOMS up or down from the present one (which fit may have put between two).
    const next = direction > 0 ? ZOOMS.find((z) => z > state.zoom) : [...ZOOMS].reverse().find((z) => z < state.zoom);
    if (next !== undefined) setZoom(next, anchor);
  }

  // The width the image may take: beside the inspector, or the whole section when that is too narrow.
  function fitWidth() {
    const section = root.clientWidth;
    const beside = section - el.inspector.getBoundingClientRect().width - 28;
    return beside >= FIT_MIN_SHARE * section ? beside : section;
  }

  function fitToWidth() {
    setZoom(fitWidth() / data.width, null, true);
    // A vertical scroll bar, if the fitted image is taller than the box, takes width from it: fit again.
    const bar = el.scroll.offsetWidth - el.scroll.clientWidth;
    if (bar > 0) setZoom((fitWidth() - bar) / data.width, null, true);
  }

  // ---- the worst pixels -------------------------------------------------------

  // Pin worst pixel k, zoom in far enough to see it, centre the viewer on it.
  function goWorst(k) {
    const list = data.worst || [];
    if (!list.length) return;
    state.worst = ((k % list.length) + list.length) % list.length;
    const entry = list[state.worst];
    state.pinned = { x: entry.x, y: entry.y };
    if (state.zoom < WORST_ZOOM) setZoom(WORST_ZOOM);
    el.scroll.scrollLeft = (entry.x + 0.5) * state.zoom - el.scroll.clientWidth / 2;
    el.scroll.scrollTop = (entry.y + 0.5) * state.zoom - el.scroll.clientHeight / 2;
    el.worstPos.textContent = `${state.worst + 1} of ${list.length}`;
    for (const row of document.querySelectorAll("#worst tbody tr")) {
      row.classList.toggle("current", Number(row.dataset.index) === state.worst);
    }
    showInspected();
  }

  // ---- pixel inspector (inspector.js) -----------------------------------------

  function pixelAt(event) {
    const rect = el.canvas.getBoundingClientRect();
    const x = Math.floor((event.clientX - rect.left) / rect.width * data.width);
    const y = Math.floor((event.clientY - rect.top) / rect.height * data.height);
    return x >= 0 && y >= 0 && x < data.width && y < data.height ? { x, y } : null;
  }

  function placeMarker() {
    const pixel = state.pinned || state.hover;
    el.marker.hidden = !pixel;
    if (!pixel) return;
    el.marker.classList.toggle("pinned", Boolean(state.pinned));
    Object.assign(el.marker.style, {
      left: `${pixel.x * state.zoom}px`, top: `${pixel.y * state.zoom}px`,
      width: `${state.zoom}px`, height: `${state.zoom}px`,
    });
  }

  function showInspected() {
    inspector.show(state.pinned || state.hover);
    placeMarker();
  }

  // ---- controls ---------------------------------------------------------------

  function setMode(mode) {
    state.mode = mode;
    draw();
  }

  function flicker() {
    setMode(state.mode === "custom" ? "reference" : "custom");
  }

  function setHold(reason, on) {
    const before = held();
    if (on) state.holds.add(reason);
    else state.holds.delete(reason);
    if (held() === before) return;
    el.hold.classList.toggle("active", held());
    draw();
  }

  function stops(value) {
    return `${value > 0 ? "+" : value < 0 ? "−" : "±"}${Math.abs(value).toFixed(1)}`;
  }

  function readExposures() {
    state.exposure = Number(el.exposure.value);
    state.diffExposure = Number(el.diffExposure.value);
    el.exposureValue.textContent = stops(state.exposure);
    el.diffExposureValue.textContent = stops(state.diffExposure);
  }

  function nudgeExposure(delta) {
    const input = shownMode() === "difference" ? el.diffExposure : el.exposure;
    input.value = String(Number(input.value) + delta); // the range clamps it
    readExposures();
    draw();
  }

  // Keys that a focused control uses itself are left to it.
  function ownsKey(target, key) {
    if (!(target instanceof HTMLElement)) return false;
    if (target.isContentEditable || ["TEXTAREA", "SELECT"].includes(target.tagName)) return true;
    if (target.tagName === "INPUT" && !["range", "radio", "checkbox"].includes(target.type)) return true;
    return key === " " && ["BUTTON", "INPUT", "A", "SUMMARY"].includes(target.tagName);
  }

  function onKeyDown(event) {
    if (event.key === "Shift") {
      if (state.overImage) setHold("shift", true);
      return;
    }
    if (event.ctrlKey || event.metaKey || event.altKey || ownsKey(event.target, event.key)) return;
    const actions = {
      f: flicker, c: () => setMode("custom"), r: () => setMode("reference"),
      s: () => setMode("split"), d: () => setMode("difference"),
      e: () => setMode("error"), h: () => setMode("classes"), w: fitToWidth,
      n: () => goWorst(state.worst + 1), p: () => goWorst(state.worst - 1),
      Escape: () => { state.pinned = null; showInspected(); },
      "+": () => stepZoom(1), "=": () => stepZoom(1), "-": () => stepZoom(-1),
      "]": () => nudgeExposure(1), "[": () => nudgeExposure(-1),
    };
    // Space flickers only over the viewer: elsewhere it keeps scrolling the page.
    if (event.key === " " && state.pointerInside) actions[" "] = flicker;
    const action = actions[event.key.length === 1 ? event.key.toLowerCase() : event.key];
    if (!action) return;
    event.preventDefault();
    action();
  }

  // A mouse wheel notch is about 100 px; a touchpad sends many small deltas,
  // so they add up to one zoom step per notch's worth instead of racing to 16x.
  const WHEEL_STEP_PX = 50;
  let wheelSum = 0;

  function onWheel(event) {
    event.preventDefault(); // the wheel zooms the image, not the page, while over it
    wheelSum += event.deltaY * (event.deltaMode === WheelEvent.DOM_DELTA_LINE ? 16 : 1);
    if (Math.abs(wheelSum) < WHEEL_STEP_PX) return;
    const direction = wheelSum < 0 ? 1 : -1;
    wheelSum = 0;
    const rect = el.scroll.getBoundingClientRect();
    stepZoom(direction, { x: event.clientX - rect.left, y: event.clientY - rect.top });
  }

  function wire() {
    for (const radio of root.querySelectorAll("input[name=viewer-mode]")) {
      radio.addEventListener("change", () => setMode(radio.value));
    }
    el.split.addEventListener("input", () => {
      state.split = Number(el.split.value);
      if (state.mode !== "split") state.mode = "split"; // dragging the divider means split view
      draw();
    });
    for (const input of [el.exposure, el.diffExposure]) {
      input.addEventListener("input", () => { readExposures(); draw(); });
    }
    el.zoomIn.addEventListener("click", () => stepZoom(1));
    el.zoomOut.addEventListener("click", () => stepZoom(-1));
    el.zoomFit.addEventListener("click", fitToWidth);
    el.worstNext.addEventListener("click", () => goWorst(state.worst + 1));
    el.worstPrev.addEventListener("click", () => goWorst(state.worst - 1));
    for (const button of document.querySelectorAll("#worst .worst-go")) {
      button.addEventListener("click", () => goWorst(Number(button.closest("tr").dataset.index)));
    }
    for (const box of el.classToggles.querySelectorAll("input[data-class]")) {
      box.addEventListener("change", () => {
        const code = Number(box.dataset.class);
        if (box.checked) state.classesOn.add(code); else state.classesOn.delete(code);
        draw();
      });
    }

    el.hold.addEventListener("pointerenter", () => setHold("area", true));
    el.hold.addEventListener("pointerleave", () => setHold("area", false));
    el.hold.addEventListener("focus", () => setHold("focus", true));
    el.hold.addEventListener("blur", () => setHold("focus", false));

    root.addEventListener("pointerenter", () => { state.pointerInside = true; });
    root.addEventListener("pointerleave", () => { state.pointerInside = false; });
    el.canvas.addEventListener("pointerenter", () => { state.overImage = true; });
    el.canvas.addEventListener("pointermove", (event) => {
      state.overImage = true;
      state.hover = pixelAt(event);
      setHold("shift", event.shiftKey); // Shift may have gone down before the pointer came
      showInspected();
    });
    el.canvas.addEventListener("pointerleave", () => {
      state.overImage = false;
      state.hover = null;
      setHold("shift", false);
      showInspected();
    });
    el.canvas.addEventListener("click", (event) => {
      // The pixel the inspector shows: a click's coordinates are whole CSS
      // pixels, a pointermove's are not, and at zoom 1 they can differ by one.
      const pixel = state.hover || pixelAt(event);
      const same = state.pinned && pixel && state.pinned.x === pixel.x && state.pinned.y === pixel.y;
      state.pinned = same ? null : pixel;
      showInspected();
    });
    el.canvas.addEventListener("wheel", onWheel, { passive: false });

    document.addEventListener("keydown", onKeyDown);
    document.addEventListener("keyup", (event) => {
      if (event.key === "Shift") setHold("shift", false);
    });
    window.addEventListener("blur", () => setHold("shift", false));
  }

  // The error view's colour bar: the scale as a gradient, the tolerance marked, the colours off the scale.
  function drawScale() {
    const scale = data.scale;
    const stops = [];
    for (let k = 0; k < scale.lut.length; k += 15) stops.push(`rgb(${scale.lut[k].join(",")})`);
    stops.push(`rgb(${scale.lut[scale.lut.length - 1].join(",")})`);
    $("viewer-scale-bar").style.background = `linear-gradient(to right, ${stops.join(", ")})`;
    const at = (Math.log10(scale.tolerance) - scale.logBottom) / scale.logSpan;
    const mark = $("viewer-scale-tolerance");
    mark.style.left = `${100 * at}%`;
    mark.dataset.value = String(scale.tolerance);
    const what = data.error_kind === "radiance" ? "pixel_abs_tol" : "t_rel_err_p99_max";
    $("viewer-scale-tolerance-label").textContent = `${what} = ${HarnessInspector.number(scale.tolerance)} (the mark)`;
    $("viewer-scale-bottom").textContent = HarnessInspector.number(scale.bottom);
    $("viewer-scale-top").textContent = HarnessInspector.number(scale.top);
    const special = $("viewer-scale-special");
    special.textContent = "";
    for (const [key, label] of Object.entries(scale.special_labels)) {
      const item = document.createElement("span");
      item.dataset.special = key;
      const swatch = document.createElement("span");
      swatch.className = "swatch";
      swatch.style.background = scale.special[key];
      item.append(swatch, ` ${label}`);
      special.appendChild(item);
    }
  }

  // ---- start ------------------------------------------------------------------

  function fail(text) {
    el.message.textContent = text;
    el.message.hidden = false;
    root.classList.add("viewer-unavailable");
  }

  async function start() {
    const raw = window.HARNESS_VIEWER_DATA;
    if (!raw || !raw.arrays) return fail("No viewer data (viewer_data.js is missing).");
    if (typeof DecompressionStream === "undefined") {
      return fail("This browser lacks DecompressionStream: the viewer cannot read its data.");
    }
    const arrays = await decodeArrays(raw.arrays);
    const radiance = Boolean(arrays.custom && arrays.reference);
    data = { ...raw, arrays, radiance };
    if (data.error_kind === "radiance" && !radiance) data.error_kind = "t";
    data.scale = errorScale();
    inspector = HarnessInspector.create(el.inspector, data);
    for (const box of el.classToggles.querySelectorAll("input[data-class]")) {
      if (box.checked) state.classesOn.add(Number(box.dataset.class));
    }
    drawScale();
    const worst = data.worst || [];
    el.worstPrev.disabled = el.worstNext.disabled = worst.length === 0;
    el.worstPos.textContent = worst.length ? `${worst.length} pixels` : "none";
    el.canvas.width = data.width;
    el.canvas.height = data.height;
    // Tests and tools read the pixels back; this also keeps the small canvas on the CPU.
    el.canvas.getContext("2d", { willReadFrequently: true });
    if (!radiance) root.classList.add("viewer-no-radiance");
    el.split.max = String(data.width);
    el.split.value = String(Math.floor(data.width / 2));
    state.split = Number(el.split.value);
    readExposures();
    const fits = ZOOMS.filter((z) => data.width * z <= DEFAULT_WIDTH_PX);
    setZoom(fits.length ? fits[fits.length - 1] : 1);
    wire();
    draw();
    showInspected();
    root.dataset.ready = "true";
  }

  start().catch((error) => fail(`The viewer could not read its data (${error}).`));
})();
