// Job page: live IPOPT progress while the job runs (then reload), plots of the solution once it has one.
(function () {
  "use strict";
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
  const color = (i) => COLORS[i % COLORS.length];

  function chart(parent, title, width, height, series, data, scales) {
    const div = document.createElement("div");
    div.className = "plot";
    div.dataset.title = title;
    parent.appendChild(div);
    const opts = {title, width, height, series: [{label: "t (s)"}, ...series], scales: scales || {x: {time: false}},
      legend: {show: width > 300}, cursor: {drag: {x: true, y: false}}};
    if (!opts.scales.x) opts.scales.x = {time: false};
    const plot = new uPlot(opts, data, div);
    div.dataset.drawn = String(data[0].length);
    return plot;
  }

  // --- live progress -------------------------------------------------------------------------------------
  const progress = document.getElementById("progress");
  if (progress) {
    const id = progress.dataset.job;
    const hist = [[], [], []];
    const target = document.getElementById("progress-plot");
    const plot = new uPlot({title: "IPOPT progress", width: Math.min(900, target.clientWidth || 900), height: 260,
      scales: {x: {time: false}, inf: {distr: 3}},
      series: [{label: "iteration"}, {label: "objective", stroke: color(0)}, {label: "infeasibility", stroke: color(1), scale: "inf"}],
      axes: [{}, {label: "objective"}, {side: 1, scale: "inf", label: "infeasibility", grid: {show: false}}]}, hist, target);
    target.dataset.drawn = "0";
    async function poll() {
      try {
        const r = await fetch(`/jobs/${id}`, {credentials: "same-origin"});
        if (r.ok) {
          const job = await r.json();
          const p = job.progress;
          // before IPOPT's first iteration: what the solve does (the first solve of a model compiles it)
          document.getElementById("phase").textContent = p && p.phase && p.iteration == null ? p.phase : "";
          if (p && p.iteration !== null && p.iteration !== hist[0][hist[0].length - 1]) {
            hist[0].push(p.iteration); hist[1].push(p.objective); hist[2].push(p.infeasibility > 0 ? p.infeasibility : null);
            plot.setData(hist);
            target.dataset.drawn = String(hist[0].length);
            document.getElementById("iteration").textContent = p.iteration;
            document.getElementById("objective").textContent = p.objective?.toPrecision(6);
            document.getElementById("infeasibility").textContent = p.infeasibility?.toExponential(2);
          }
          if (job.status !== "queued" && job.status !== "running") { window.location.reload(); return; }
          document.getElementById("job-status").textContent = job.status;
        }
      } catch (e) { /* try again */ }
      setTimeout(poll, 700);
    }
    poll();
  }

  // --- solution plots ------------------------------------------------------------------------------------
  const section = document.getElementById("plots");
  if (!section) return;
  const status = document.getElementById("plots-status");
  const trial = section.dataset.trial ? `?trial=${section.dataset.trial}` : "";
  fetch(`/ui/jobs/${section.dataset.job}/plots.json${trial}`, {credentials: "same-origin"}).then((r) => {
    if (!r.ok) throw new Error(r.statusText);
    return r.json();
  }).then(draw).catch((e) => { status.textContent = `could not load the plots: ${e.message}`; });

  function constant(t, v) { return t.map(() => v); }

  // metabolic rate per model and joint reaction forces, each on its own time points
  function drawEnergy(root, d, wide) {
    let count = 0;
    const sec = document.createElement("section");
    sec.className = "group";
    sec.id = "energy-loads";
    sec.dataset.dof = "energy";
    const h = document.createElement("h3");
    h.textContent = "Metabolic rate and joint loads";
    sec.appendChild(h);
    const row = document.createElement("div");
    row.className = "group-plots";
    sec.appendChild(row);
    const m = d.metabolics;
    if (m) {
      const names = Object.keys(m.models);
      const perKg = m.body_mass ? ` (${m.body_mass} kg)` : "";
      const series = names.map((n, i) => {
        const s = m.models[n];
        const mean = m.body_mass ? `${s.mean_rate_per_kg.toFixed(2)} W/kg` : `${s.total_mean_rate.toFixed(0)} W`;
        return {label: `${n}, mean ${mean}`, stroke: color(i), width: 1.5};
      });
      chart(row, `muscles' metabolic rate (W)${perKg}`, wide, 220, series, [m.time, ...names.map((n) => m.models[n].total_rate)]);
      count++;
    }
    const j = d.joint_loads;
    if (j) {
      for (const [name, load] of Object.entries(j.joints)) {
        const series = ["x", "y", "z"].map((c, i) => ({label: c, stroke: color(i), width: 1}));
        series.push({label: `|F|, peak ${load.peak_force_bw?.toFixed(2)} BW`, stroke: "#000", width: 2});
        chart(row, `${name} reaction force on the child, ${j.frame} frame (body weights)`, wide, 220, series,
          [j.time, ...load.components, load.magnitude]);
        count++;
      }
    }
    if (count) root.appendChild(sec);
    return count;
  }

  function draw(d) {
    const root = document.getElementById("plot-groups");
    const t = d.time;
    const wide = Math.max(320, Math.min(560, (root.clientWidth || 1100) / 2 - 20));
    let count = 0;
    const lines = (names, cols) => names.map((n, i) => ({label: n, stroke: color(i), width: 1.25}));
    for (const group of d.groups) {
      const sec = document.createElement("section");
      sec.className = "group";
      sec.dataset.dof = group.dof || "other";
      const h = document.createElement("h3");
      h.textContent = group.dof ? `Muscles crossing ${group.dof} (${group.muscles.length})` : `Other muscles (${group.muscles.length})`;
      sec.appendChild(h);
      root.appendChild(sec);
      const names = group.muscles.map((j) => d.muscles[j]);
      // small multiples: excitation, activation (and EMG) per muscle
      const small = document.createElement("div");
      small.className = "small-multiples";
      sec.appendChild(small);
      for (const j of group.muscles) {
        const series = [], data = [t];
        if (d.excitations) { series.push({label: "excitation", stroke: color(0), width: 1}); data.push(d.excitations[j]); }
        if (d.activations) { series.push({label: "activation", stroke: color(1), width: 1.5}); data.push(d.activations[j]); }
        if (d.emg && d.emg[j]) {
          const s = d.emg_scales[d.muscles[j]];
          series.push({label: `${s.toPrecision(3)}·EMG`, stroke: "#888", dash: [4, 3], width: 1}); data.push(d.emg[j]);
        }
        chart(small, d.muscles[j], 210, 130, series, data, {x: {time: false}, y: {range: [0, 1]}}); count++;
      }
      const row = document.createElement("div");
      row.className = "group-plots";
      sec.appendChild(row);
      const pick = (cols) => group.muscles.map((j) => cols[j]);
      if (d.tendon_forces) { chart(row, "tendon force (N)", wide, 220, lines(names), [t, ...pick(d.tendon_forces)]); count++; }
      if (d.passive_forces) {
        chart(row, "passive fiber force along the tendon (N)", wide, 220, lines(names), [t, ...pick(d.passive_forces)]); count++;
      }
      if (d.norm_fiber_lengths) {
        const [lo, hi] = d.bounds.fiber_length;
        const measured = d.ultrasound ? group.muscles.map((j, i) => [j, i]).filter(([j]) => d.ultrasound[j]) : [];
        const usLines = measured.map(([j, i]) => ({label: `${d.muscles[j]} ultrasound`, stroke: color(i), dash: [2, 3], width: 2}));
        chart(row, measured.length ? "fiber length (lMopt), ultrasound dotted" : "fiber length (lMopt)", wide, 220,
          [...lines(names), ...usLines, {label: "0.5 lMopt", stroke: "#000", dash: [6, 4]}, {label: "1.5 lMopt", stroke: "#000", dash: [6, 4]}],
          [t, ...pick(d.norm_fiber_lengths), ...measured.map(([j]) => d.ultrasound[j]), constant(t, lo), constant(t, hi)]); count++;
      }
      if (d.norm_fiber_velocities) {
        const [lo, hi] = d.bounds.fiber_velocity;
        chart(row, "fiber velocity (vmax lMopt)", wide, 220, [...lines(names), {label: "-vmax", stroke: "#000", dash: [6, 4]}, {label: "+vmax", stroke: "#000", dash: [6, 4]}],
          [t, ...pick(d.norm_fiber_velocities), constant(t, lo), constant(t, hi)]); count++;
      }
      const k = group.dof ? d.dofs.indexOf(group.dof) : -1;
      if (k >= 0 && d.reserve_torques) {
        const series = [{label: "reserve", stroke: color(1), width: 1.5}], data = [t, d.reserve_torques[k]];
        if (d.id_torques) { series.push({label: "ID torque", stroke: "#000", width: 1}); data.push(d.id_torques[k]); }
        chart(row, `${group.dof}: reserve vs ID torque (N*m)`, wide, 220, series, data); count++;
      }
      if (k >= 0 && d.torque_errors) {
        chart(row, `${group.dof}: torque-balance error (N*m)`, wide, 220, [{label: "muscles + reserve - ID", stroke: color(4)}], [t, d.torque_errors[k]]); count++;
      }
    }
    count += drawEnergy(root, d, wide);
    const overlays = [d.emg ? "s·EMG overlaid" : "no EMG in the problem", d.ultrasound ? "ultrasound overlaid" : ""];
    status.textContent = `${count} plots, ${t.length} points, ${overlays.filter(Boolean).join(", ")}.`;
    document.body.dataset.plots = String(count);
    window.plotsDrawnAt = performance.now();
  }
})();
