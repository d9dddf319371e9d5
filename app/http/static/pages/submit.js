// Submit page: a problem JSON (POST /jobs) or OpenSim files (POST /jobs/import, multipart); the options form is
// built from GET /methods; a refusal lands next to the field it names; a queued job opens its page.
(function () {
  "use strict";
  const form = document.getElementById("submit-form");
  const methodSelect = document.getElementById("method");
  const box = document.getElementById("options");
  const jsonSource = document.getElementById("json-source");
  const opensimSource = document.getElementById("opensim-source");  // absent when the service cannot import
  const FILES = ["model", "ik", "id", "emg", "grf", "external_loads"];
  const FIELDS = ["side", "dofs", "muscles", "emg_map", "start", "end", "name"];
  let described = {};

  function source() {
    const checked = form.querySelector('input[name="source"]:checked');
    return checked ? checked.value : "json";
  }

  for (const radio of form.querySelectorAll('input[name="source"]')) {
    radio.addEventListener("change", () => {
      const opensim = source() === "opensim";
      jsonSource.hidden = opensim;
      if (opensimSource) opensimSource.hidden = !opensim;
      clearErrors();
    });
  }

  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) if (v !== undefined && v !== null) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function input(name, spec) {
    const id = `opt-${name}`;
    if (spec.kind === "bool" || spec.kind === "choice") {
      const sel = el("select", {id, name});
      sel.appendChild(el("option", {value: ""}, `default (${spec.default})`));
      const choices = spec.kind === "bool" ? ["true", "false"] : spec.choices;
      for (const c of choices) sel.appendChild(el("option", {value: c}, c));
      return sel;
    }
    if (spec.kind.endsWith("-list") || spec.kind === "name-map") {  // names, comma-separated; NAME=VALUE pairs
      const shown = spec.kind === "name-map" ? "MUSCLE=VALUE, ..." : (spec.default.join(", ") || "none");
      return el("input", {id, name, type: "text", placeholder: shown});
    }
    const text = spec.kind.includes("int") || spec.kind.includes("float");
    return el("input", {id, name, type: text ? "number" : "text", step: spec.kind.includes("int") ? "1" : "any",
      min: spec.minimum, max: spec.maximum, placeholder: spec.default === null ? "none" : String(spec.default)});
  }

  function renderOptions() {
    box.textContent = "";
    const options = described[methodSelect.value] || {};
    for (const [name, spec] of Object.entries(options)) {
      const row = el("div", {class: "option"});
      const label = el("label", {for: `opt-${name}`}, name);
      const limits = [spec.minimum !== undefined ? `min ${spec.minimum}` : "", spec.maximum !== undefined ? `max ${spec.maximum}` : ""]
        .filter(Boolean).join(", ");
      row.append(label, input(name, spec), el("span", {class: "help"}, `${spec.help || ""}${limits ? ` (${limits})` : ""}`),
        el("div", {class: "field-error", "data-field": `options.${name}`}));
      box.appendChild(row);
    }
  }

  function optionValues() {
    const out = {};
    for (const [name, spec] of Object.entries(described[methodSelect.value] || {})) {
      const raw = document.getElementById(`opt-${name}`).value.trim();
      if (raw === "") continue;
      const items = () => raw.split(",").map((x) => x.trim()).filter(Boolean);
      if (spec.kind.endsWith("-list")) out[name] = items();
      else if (spec.kind === "name-map") {
        out[name] = Object.fromEntries(items().map((p) => {
          const [k, v] = p.split("=").map((x) => x.trim());
          return [k, Number.isFinite(Number(v)) ? Number(v) : v];
        }));
      } else if (spec.kind === "bool") out[name] = raw === "true";
      else if (spec.kind.includes("int")) out[name] = Number.isInteger(Number(raw)) ? Number(raw) : raw;
      else if (spec.kind.includes("float")) out[name] = Number.isFinite(Number(raw)) ? Number(raw) : raw;
      else out[name] = raw;
    }
    return out;
  }

  function clearErrors() { for (const e of form.querySelectorAll(".field-error")) e.textContent = ""; }

  function showError(field, msg) {
    // The exact field's slot, else the nearest named parent (problem.muscles[2]... -> problem), else the form's.
    let target = null;
    for (let f = field || ""; f && !target; f = f.replace(/(\.[^.\[]*|\[\d+\])$/, "")) {
      target = form.querySelector(`.field-error[data-field="${CSS.escape(f)}"]`);
      if (f === f.replace(/(\.[^.\[]*|\[\d+\])$/, "")) break;
    }
    target = target || document.getElementById("form-error");
    const line = el("div", {}, field ? `${field}: ${msg}` : msg);
    target.appendChild(line);
  }

  // The request for the chosen source, or null (with the reason shown) when the JSON file is missing or unreadable.
  async function request() {
    if (source() === "opensim") {
      const data = new FormData();  // the files the service names in its 422 when one is missing
      for (const role of FILES) {
        const file = document.getElementById(`import-${role}`).files[0];
        if (file) data.append(role, file);
      }
      for (const field of FIELDS) {
        const value = document.getElementById(`import-${field}`).value.trim();
        if (value !== "") data.append(field, value);
      }
      data.append("method", methodSelect.value);
      data.append("options", JSON.stringify(optionValues()));
      return {url: "/jobs/import", init: {method: "POST", credentials: "same-origin", body: data}};
    }
    const file = document.getElementById("problem-file").files[0];
    if (!file) { showError("problem", "choose a problem JSON file"); return null; }
    let problem;
    try {
      problem = JSON.parse(await file.text());
    } catch (e) {
      showError("problem", `not valid JSON: ${e.message}`);
      return null;
    }
    const headers = {"content-type": "application/json"};
    const body = JSON.stringify({problem, method: methodSelect.value, options: optionValues()});
    return {url: "/jobs", init: {method: "POST", credentials: "same-origin", headers, body}};
  }

  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors();
    const req = await request();
    if (!req) return;
    const button = document.getElementById("submit-button");
    button.disabled = true;
    try {
      const r = await fetch(req.url, req.init);
      const body = await r.json().catch(() => ({}));
      if (r.status === 202) { window.location.href = `/ui/jobs/${body.id}`; return; }
      const whole = r.status === 413 && source() === "json" ? "problem" : "";
      const detail = Array.isArray(body.detail) ? body.detail : [{field: whole, msg: body.detail || r.statusText}];
      for (const d of detail) showError(d.field === "body" ? whole : d.field || "", d.msg);
    } catch (e) {
      showError("", `could not reach the service: ${e.message}`);
    } finally {
      button.disabled = false;
    }
  });

  methodSelect.addEventListener("change", renderOptions);
  fetch("/methods", {credentials: "same-origin"}).then((r) => r.json()).then((body) => {
    described = body.options || {};
    renderOptions();
  }).catch(() => { box.textContent = "could not load GET /methods"; });
})();
