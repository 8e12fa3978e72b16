// Scene page image viewer: flicker, split, exposure, difference, zoom and a
// pixel inspector. Plain DOM and canvas, no network: the per-pixel data comes
// from viewer_data.js (a <script src>, since file:// pages may not fetch JSON),
// which harness/report/viewer_data.py writes.
"use strict";

(function () {
  const ZOOMS = [1, 2, 4, 8, 16];
  const DEFAULT_WIDTH_PX = 400; // the default zoom is the largest that fits this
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
    hold: $("viewer-hold"), message: $("viewer-message"),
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
    mode: "custom", // custom | reference | split | difference
    holds: new Set(), // why the reference is held on screen: "area" (hovered), "focus", "shift"
    exposure: 0, diffExposure: 0, zoom: 1, split: 0,
    hover: null, pinned: null, // {x, y} in image pixels
    pointerInside: false, overImage: false,
  };
  let data = null; // {width, height, classes, arrays, radiance}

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
        else if (mode === "split") writeSide(image.data, o, x < state.split ? "custom" : "reference", i, scale);
        else writeSide(image.data, o, mode, i, scale);
      }
    }
    ctx.putImageData(image, 0, 0);
    el.divider.hidden = mode !== "split";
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
    };
    el.label.textContent = texts[mode];
    el.label.dataset.shown = mode;
    // Dim the exposure that does not apply to what is shown.
    el.exposure.closest("label").classList.toggle("viewer-inactive", mode === "difference");
    el.diffExposure.closest("label").classList.toggle("viewer-inactive", mode !== "difference");
    for (const radio of root.querySelectorAll("input[name=viewer-mode]")) radio.checked = radio.value === state.mode;
  }

  // ---- zoom -------------------------------------------------------------------

  function setZoom(zoom, anchor) {
    const old = state.zoom;
    state.zoom = Math.min(ZOOMS[ZOOMS.length - 1], Math.max(ZOOMS[0], zoom));
    const w = `${data.width * state.zoom}px`, h = `${data.height * state.zoom}px`;
    el.canvas.style.width = w; el.canvas.style.height = h;
    el.frame.style.width = w; el.split.style.width = w;
    el.zoomValue.textContent = `${state.zoom}×`;
    el.zoomOut.disabled = state.zoom === ZOOMS[0];
    el.zoomIn.disabled = state.zoom === ZOOMS[ZOOMS.length - 1];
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
    const k = ZOOMS.indexOf(state.zoom) + direction;
    if (k >= 0 && k < ZOOMS.length) setZoom(ZOOMS[k], anchor);
  }

  // ---- pixel inspector --------------------------------------------------------

  function pixelAt(event) {
    const rect = el.canvas.getBoundingClientRect();
    const x = Math.floor((event.clientX - rect.left) / rect.width * data.width);
    const y = Math.floor((event.clientY - rect.top) / rect.height * data.height);
    return x >= 0 && y >= 0 && x < data.width && y < data.height ? { x, y } : null;
  }

  // The shortest text that reads back as the same value: 9 digits at most for
  // float32, JavaScript's own shortest form for float64.
  function formatFloat(value, dtype) {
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

  function cell(key, text) {
    const td = root.querySelector(`[data-k="${key}"]`);
    if (td) td.textContent = text;
  }

  const CHANNELS = ["r", "g", "b"];
  const RGB_ROWS = ["custom", "reference", "difference"];
  const HIT_ROWS = ["custom", "reference", "exact"];

  function inspect(pixel) {
    if (!pixel) {
      cell("pixel", "–");
      cell("class", "");
      for (const row of RGB_ROWS) CHANNELS.forEach((c) => cell(`${row}-${c}`, ""));
      for (const row of HIT_ROWS) ["index", "t", "t-err"].forEach((c) => cell(`${row}-${c}`, ""));
      return;
    }
    const i = pixel.y * data.width + pixel.x;
    cell("pixel", `(${pixel.x}, ${pixel.y})`);
    const rayClass = data.arrays.ray_class;
    cell("class", rayClass ? data.classes[rayClass.values[i]] || "" : "");
    inspectRadiance(i);
    inspectHits(i);
  }

  // Linear values as stored, before exposure and encoding.
  function inspectRadiance(i) {
    const custom = data.arrays.custom, reference = data.arrays.reference;
    CHANNELS.forEach((c, k) => {
      const j = 3 * i + k;
      cell(`custom-${c}`, custom ? formatFloat(custom.values[j], custom.dtype) : "n/a");
      cell(`reference-${c}`, reference ? formatFloat(reference.values[j], reference.dtype) : "n/a");
      // A difference of two floats is exact in float64.
      cell(`difference-${c}`, custom && reference
        ? formatFloat(Math.abs(custom.values[j] - reference.values[j]), "float64") : "n/a");
    });
  }

  function inspectHits(i) {
    const exact = hitOf("exact", i);
    for (const row of HIT_ROWS) {
      const hit = hitOf(row, i);
      cell(`${row}-index`, hit.index === null ? "n/a" : hit.index === MISS ? "miss" : String(hit.index));
      cell(`${row}-t`, hit.t === null ? "n/a" : formatFloat(hit.t, hit.tType));
      cell(`${row}-t-err`, row === "exact" ? "" : relativeError(hit, exact));
    }
  }

  function hitOf(side, i) {
    const index = data.arrays[`${side}_index`], t = data.arrays[`${side}_t`];
    return { index: index ? index.values[i] : null, t: t ? t.values[i] : null, tType: t ? t.dtype : null };
  }

  // |t - t_exact| / |t_exact|, only where both name the same sphere.
  function relativeError(hit, exact) {
    if (hit.t === null || exact.t === null || hit.index === null || hit.index === MISS || hit.index !== exact.index) {
      return "–";
    }
    return (Math.abs(hit.t - exact.t) / Math.abs(exact.t)).toPrecision(3);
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
    inspect(state.pinned || state.hover);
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
    data = { width: raw.width, height: raw.height, classes: raw.classes, arrays, radiance };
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
