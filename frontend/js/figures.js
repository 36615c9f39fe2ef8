// The dashboard's figures: results in, plotly traces out, drawn with units on every axis.
// Every trace carries `meta` (what it shows) so that scripts and tests can find it.

import { COLOURS, axis, draw, linspace } from "./plots.js";
import { bandAt, cyclicAt, lawAt, paperAt, polyval } from "./shapes.js";

/** An array of U95s for error bars: null (unknown) becomes NaN, which plotly leaves out. */
function bars(values) {
  return values.map((v) => (v === null || v === undefined ? Number.NaN : v));
}

/** A filled band between lower and upper curves over x (meta, name, colour). */
function band(meta, name, x, lower, upper, colour) {
  return {
    meta,
    name,
    type: "scatter",
    mode: "lines",
    x: [...x, ...[...x].reverse()],
    y: [...upper, ...[...lower].reverse()],
    fill: "toself",
    fillcolor: colour,
    line: { width: 0 },
    hoverinfo: "skip",
  };
}

const AZIMUTH_AXIS = axis("rotor azimuth \u03c8 (deg)", { range: [-5, 365], dtick: 60 });

/** A colour for azimuth index i of n, around a colour wheel (azimuth is cyclic). */
export function azimuthColour(i, n) {
  return `hsl(${Math.round((360 * i) / Math.max(n, 1))}, 70%, 42%)`;
}

/** A plotly colour scale through the azimuth colours, so that the 3D points match the modes' colours. */
function cyclicScale(n) {
  const m = Math.max(n - 1, 1);
  return Array.from({ length: m + 1 }, (_, i) => [i / m, azimuthColour(i, n)]);
}

function modeCurve(fit, hinge, xMax) {
  const x = linspace(hinge, xMax, 80);
  return { x, y: x.map((v) => polyval(fit.coefficients, v)) };
}

function hingeDecorations(hinge) {
  return {
    shapes: [{ type: "line", xref: "x", yref: "paper", x0: hinge, x1: hinge, y0: 0, y1: 1, line: { color: "#6e7781", width: 1.5, dash: "dot" } }],
    annotations: [{ x: hinge, y: 1, xref: "x", yref: "paper", text: "hinge", showarrow: false, xanchor: "left", yanchor: "top", xshift: 4, font: { color: "#57606a" } }],
  };
}

/**
 * The flap mode at one azimuth: the measured mean flap per marker with its expanded
 * uncertainty (error bars, U95: scatter over the revolutions, the reference's and the
 * calibration's; none where it is unknown), the fitted polynomial from the hinge to the tip
 * with its U95 band, and the hinge constraint (flap 0 at r_hinge/R).
 */
export function drawModeOne(id, { rows, fit, hinge, azimuthDeg, provisional }) {
  const xMax = Math.max(1, ...rows.map((r) => r.r_over_R));
  const traces = [];
  if (fit && fit.u_cov) {
    const c = modeCurve(fit, hinge, xMax);
    const u = c.x.map((x) => bandAt(fit, x));
    traces.push(band("fit-band", "fit \u00b1 U95", c.x, c.y.map((y, i) => y - u[i]), c.y.map((y, i) => y + u[i]), "rgba(213, 94, 0, 0.18)"));
  }
  traces.push({
    meta: "measured",
    name: "measured mean \u00b1 U95",
    type: "scatter",
    mode: "markers",
    x: rows.map((r) => r.r_over_R),
    y: rows.map((r) => r.flap_mm),
    customdata: rows.map((r) => [r.marker_id, r.n_used, r.n_rejected, r.flap_u95_mm == null ? "unknown" : r.flap_u95_mm.toFixed(3)]),
    error_y: { type: "data", array: bars(rows.map((r) => r.flap_u95_mm)), visible: true, thickness: 1.2, width: 3 },
    marker: { color: COLOURS[0], size: 8, symbol: rows.map((r) => (r.flap_u95_mm == null ? "circle-open" : "circle")) },
    hovertemplate: "marker %{customdata[0]}<br>r/R %{x:.3f}<br>flap %{y:.2f} \u00b1 %{customdata[3]} mm (U95)<br>used %{customdata[1]}, rejected %{customdata[2]}<extra></extra>",
  });
  if (fit) {
    const c = modeCurve(fit, hinge, xMax);
    traces.push({
      meta: "fit",
      name: `fit, order ${fit.order}`,
      type: "scatter",
      mode: "lines",
      x: c.x,
      y: c.y,
      line: { color: COLOURS[1], width: 2.5 },
      hovertemplate: "r/R %{x:.3f}<br>fit %{y:.2f} mm<extra></extra>",
    });
  }
  traces.push({
    meta: "hinge",
    name: "hinge: flap 0 at r_hinge/R",
    type: "scatter",
    mode: "markers",
    x: [hinge],
    y: [0],
    marker: { symbol: "diamond", size: 12, color: "#24292f", line: { color: "#fff", width: 1 } },
    hovertemplate: "hinge r/R %{x:.3f}<br>flap 0 mm (constraint)<extra></extra>",
  });
  const title = `\u03c8 = ${azimuthDeg.toFixed(1)} deg${provisional ? " (provisional)" : ""}`;
  return draw(
    id,
    traces,
    { xaxis: axis("r/R", { range: [0, xMax + 0.03] }), yaxis: axis("flap (mm)"), ...hingeDecorations(hinge) },
    title,
  );
}

/**
 * Flap over azimuth and r/R: every azimuth's fitted mode evaluated from the hinge to the tip, as
 * a map (colour: flap, mm), the stations drawn across it.
 */
export function drawModeMap(id, { fits, hinge, xMax, stations }) {
  const ordered = [...fits].sort((a, b) => a.azimuth_deg - b.azimuth_deg);
  const y = linspace(hinge, xMax, 40);
  const x = ordered.map((f) => f.azimuth_deg);
  const z = y.map((r) => ordered.map((f) => polyval(f.coefficients, r)));
  const traces = [
    {
      meta: "map",
      name: "flap (mm)",
      type: "heatmap",
      x,
      y,
      z,
      colorscale: "RdBu",
      reversescale: true,
      zmid: 0,
      colorbar: { title: { text: "flap (mm)" }, thickness: 12 },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>r/R %{y:.3f}<br>flap %{z:.2f} mm<extra></extra>",
    },
  ];
  const shapes = stations.map((s) => ({ type: "line", xref: "paper", yref: "y", x0: 0, x1: 1, y0: s, y1: s, line: { color: "#24292f", width: 1, dash: "dot" } }));
  return draw(
    id,
    traces,
    { xaxis: AZIMUTH_AXIS, yaxis: axis("r/R", { range: [hinge, xMax] }), shapes, showlegend: false },
    "Flap over azimuth and r/R (the mode fits)",
  );
}

/** Flap at chosen stations (r/R) against azimuth, from each azimuth's mode fit, with its U95. */
export function drawStations(id, { fits, stations }) {
  const ordered = [...fits].sort((a, b) => a.azimuth_deg - b.azimuth_deg);
  const traces = stations.map((s, i) => ({
    meta: `station:${s}`,
    name: `r/R ${s}`,
    type: "scatter",
    mode: "lines+markers",
    x: ordered.map((f) => f.azimuth_deg),
    y: ordered.map((f) => polyval(f.coefficients, s)),
    error_y: { type: "data", array: bars(ordered.map((f) => bandAt(f, s))), visible: true, thickness: 1, width: 3 },
    marker: { color: COLOURS[i % COLOURS.length], size: 6 },
    line: { color: COLOURS[i % COLOURS.length], width: 1.5 },
    hovertemplate: `r/R ${s}<br>\u03c8 %{x:.1f} deg<br>flap %{y:.2f} mm<extra></extra>`,
  }));
  return draw(id, traces, { xaxis: AZIMUTH_AXIS, yaxis: axis("flap (mm)") }, "Flap at stations \u00b1 U95");
}

/**
 * The time law at one marker: the samples of each revolution (rejected ones crossed), their
 * mean per azimuth (flap table, with its scatter), the harmonic fit, and the paper's fit.
 */
export function drawLaw(id, { title, samples, means, law, paper, modeValues }) {
  const traces = [];
  if (samples && samples.length) {
    const used = samples.filter((s) => s.used);
    const rejected = samples.filter((s) => !s.used);
    traces.push({
      meta: "samples",
      name: rejected.length ? "samples, per revolution" : "samples of each revolution (before rejection)",
      type: "scatter",
      mode: "markers",
      x: used.map((s) => s.azimuth_deg),
      y: used.map((s) => s.flap_mm),
      customdata: used.map((s) => s.revolution),
      marker: { color: "#57606a", size: 6, symbol: "circle-open", opacity: 0.8 },
      hovertemplate: "revolution %{customdata}<br>\u03c8 %{x:.1f} deg<br>flap %{y:.2f} mm<extra></extra>",
    });
    if (rejected.length) {
      traces.push({
        meta: "rejected",
        name: "rejected (2\u03c3)",
        type: "scatter",
        mode: "markers",
        x: rejected.map((s) => s.azimuth_deg),
        y: rejected.map((s) => s.flap_mm),
        customdata: rejected.map((s) => s.revolution),
        marker: { color: COLOURS[1], size: 6, symbol: "x" },
        hovertemplate: "rejected: revolution %{customdata}<br>\u03c8 %{x:.1f} deg<br>flap %{y:.2f} mm<extra></extra>",
      });
    }
  }
  if (means && means.length) {
    traces.push({
      meta: "mean",
      name: "mean over revolutions \u00b1 U95",
      type: "scatter",
      mode: "markers",
      x: means.map((r) => r.azimuth_deg),
      y: means.map((r) => r.flap_mm),
      error_y: { type: "data", array: bars(means.map((r) => r.flap_u95_mm)), visible: true, thickness: 1.2, width: 3 },
      marker: { color: COLOURS[0], size: 8 },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>mean %{y:.2f} mm<extra></extra>",
    });
  }
  if (modeValues && modeValues.length) {
    traces.push({
      meta: "modes-at-r",
      name: "mode fits at this r/R",
      type: "scatter",
      mode: "lines+markers",
      x: modeValues.map((v) => v.azimuth_deg),
      y: modeValues.map((v) => v.flap_mm),
      marker: { color: COLOURS[2], size: 7 },
      line: { color: COLOURS[2] },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>mode fit %{y:.2f} mm<extra></extra>",
    });
  }
  const psi = linspace(0, 360, 180);
  if (law && law.harmonics.length) {
    const order = law.order ?? law.harmonics.length;
    traces.push({
      meta: "harmonic-fit",
      name: law.order === null ? `harmonic fit, 1 to ${order}/rev` : `harmonic fit, 1 to ${order}/rev (the order the data support)`,
      type: "scatter",
      mode: "lines",
      x: psi,
      y: psi.map((p) => lawAt(law, p, order)),
      line: { color: COLOURS[1], width: 2.5 },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>fit %{y:.2f} mm<extra></extra>",
    });
  }
  if (paper) {
    // The paper's fit runs over the whole series (free frequencies need not repeat each
    // revolution): one curve per revolution of the series, laid over the same azimuth axis.
    const x = [];
    const y = [];
    const local = linspace(0, 360, 90);
    paper.revolutions.forEach((rev, j) => {
      for (const p of local) {
        x.push(paper.azimuth0 + p);
        y.push(paperAt(paper.fit, j + p / 360));
      }
      x.push(null);
      y.push(null);
    });
    traces.push({
      meta: "paper-fit",
      name: "the paper's fit (free frequencies, 3-point smoothed series)",
      type: "scatter",
      mode: "lines",
      x,
      y,
      connectgaps: false,
      line: { color: COLOURS[3], width: 2, dash: "dash" },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>paper's fit %{y:.2f} mm<extra></extra>",
    });
  }
  return draw(id, traces, { xaxis: AZIMUTH_AXIS, yaxis: axis("flap (mm)") }, title);
}

/**
 * The amplitude spectrum of a marker's flap series (bars: amplitude against frequency per
 * revolution), with the fitted harmonics' amplitudes and their U95 (error bars; filled where
 * the harmonic stands above the noise, open within it) and each harmonic's noise floor.
 */
export function drawSpectrum(id, { title, spectrum, harmonics }) {
  const traces = spectrum
    ? [
        {
          meta: "spectrum",
          name: "FFT amplitude",
          type: "bar",
          x: spectrum.per_rev,
          y: spectrum.amplitude_mm,
          marker: { color: "#b6c8dc" },
          hovertemplate: "%{x:.2f}/rev<br>%{y:.3f} mm<extra></extra>",
        },
      ]
    : [];
  const hs = harmonics || [];
  if (hs.length) {
    traces.push({
      meta: "harmonics",
      name: "harmonic amplitude \u00b1 U95",
      type: "scatter",
      mode: "markers",
      x: hs.map((x) => x.k),
      y: hs.map((x) => x.amplitude_mm),
      error_y: { type: "data", array: bars(hs.map((x) => x.amplitude_u95_mm)), visible: true, thickness: 1.2, width: 4 },
      customdata: hs.map((x) => (x.significant === null ? "unknown" : x.significant ? "above the noise" : "within the noise")),
      marker: { color: COLOURS[1], size: 9, symbol: hs.map((x) => (x.significant ? "circle" : "circle-open")) },
      hovertemplate: "%{x}/rev: %{y:.3f} mm<br>%{customdata}<extra></extra>",
    });
    if (hs.some((x) => x.noise_floor_mm !== null)) {
      traces.push({
        meta: "noise-floor",
        name: "noise floor (noise exceeds it 5 % of the time)",
        type: "scatter",
        mode: "lines+markers",
        x: hs.map((x) => x.k),
        y: bars(hs.map((x) => x.noise_floor_mm)),
        line: { color: "#57606a", dash: "dash", width: 1.5 },
        marker: { color: "#57606a", size: 5, symbol: "line-ew-open" },
        hovertemplate: "%{x}/rev noise floor %{y:.3f} mm<extra></extra>",
      });
    }
  }
  return draw(id, traces, { xaxis: axis("frequency (per revolution)", { rangemode: "tozero" }), yaxis: axis("amplitude (mm)", { rangemode: "tozero" }) }, title);
}

/** Cyclic-pitch deltas: flap minus the 0-cyclic base per azimuth, with the sine fit d0 sin(psi + d2) + d3. */
export function drawCyclic(id, entries, highlightLabel) {
  const traces = [];
  const psi = linspace(0, 360, 180);
  entries.forEach((e, i) => {
    const colour = COLOURS[i % COLOURS.length];
    const faded = highlightLabel && e.label !== highlightLabel;
    const name = `${e.label} (cyclic ${e.cyclic_deg ?? "?"} deg${e.base_label ? ` \u2212 ${e.base_label}` : ""})`;
    traces.push({
      meta: `deltas:${e.label}`,
      name,
      legendgroup: e.label,
      type: "scatter",
      mode: "markers",
      x: e.deltas.map((d) => d.azimuth_deg),
      y: e.deltas.map((d) => d.delta_mm),
      error_y: { type: "data", array: bars(e.deltas.map((d) => d.delta_u95_mm)), visible: true, thickness: 1, width: 3 },
      marker: { color: colour, size: 7, opacity: faded ? 0.35 : 1 },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>delta %{y:.2f} mm<extra></extra>",
    });
    if (e.fit) {
      traces.push({
        meta: `sine-fit:${e.label}`,
        name: `sine fit: ${e.fit.amplitude_mm.toFixed(2)} \u00b1 ${e.fit.amplitude_u95_mm == null ? "?" : e.fit.amplitude_u95_mm.toFixed(2)} mm, phase ${e.fit.phase_deg.toFixed(1)} \u00b1 ${e.fit.phase_u95_deg == null ? "?" : e.fit.phase_u95_deg.toFixed(1)} deg`,
        legendgroup: e.label,
        type: "scatter",
        mode: "lines",
        x: psi,
        y: psi.map((p) => cyclicAt(e.fit, p)),
        line: { color: colour, width: 2, dash: faded ? "dot" : "solid" },
        opacity: faded ? 0.5 : 1,
        hovertemplate: "\u03c8 %{x:.1f} deg<br>fit %{y:.2f} mm<extra></extra>",
      });
    }
  });
  return draw(id, traces, { xaxis: AZIMUTH_AXIS, yaxis: axis("flap delta (mm)") });
}

/** Lead-lag angle per azimuth with its expanded uncertainty (U95; none where unknown). */
export function drawLeadlag(id, rows) {
  return draw(
    id,
    [
      {
        meta: "leadlag",
        name: "lead-lag \u00b1 U95",
        type: "scatter",
        mode: "lines+markers",
        x: rows.map((r) => r.azimuth_deg),
        y: rows.map((r) => r.lag_deg),
        error_y: { type: "data", array: bars(rows.map((r) => r.lag_u95_deg)), visible: true },
        marker: { color: COLOURS[2], size: 7 },
        line: { color: COLOURS[2], width: 1 },
        hovertemplate: "\u03c8 %{x:.1f} deg<br>lead-lag %{y:.3f} deg<extra></extra>",
      },
    ],
    { xaxis: AZIMUTH_AXIS, yaxis: axis("lead-lag (deg)"), showlegend: false },
  );
}

/** Marker points in the hub frame (mm), coloured by azimuth index. */
export function drawPoints(id, points, azimuthsPerRev) {
  return draw(
    id,
    [
      {
        meta: "points",
        name: "marker points",
        type: "scatter3d",
        mode: "markers",
        x: points.map((p) => p.x_mm),
        y: points.map((p) => p.y_mm),
        z: points.map((p) => p.z_mm),
        customdata: points.map((p) => [p.marker_id, p.revolution, p.azimuth_index]),
        marker: {
          size: 2.5,
          color: points.map((p) => p.azimuth_index),
          colorscale: cyclicScale(azimuthsPerRev),
          cmin: 0,
          cmax: Math.max(azimuthsPerRev - 1, 1),
          colorbar: { title: { text: "azimuth index" }, thickness: 12, len: 0.7 },
        },
        hovertemplate: "marker %{customdata[0]}, revolution %{customdata[1]}, azimuth %{customdata[2]}<br>X %{x:.1f} mm<br>Y %{y:.1f} mm<br>Z %{z:.2f} mm<extra></extra>",
      },
    ],
    {
      margin: { l: 0, r: 0, t: 10, b: 0 },
      showlegend: false,
      scene: {
        xaxis: { title: { text: "X (mm)" } },
        yaxis: { title: { text: "Y (mm)" } },
        zaxis: { title: { text: "Z (mm)" } },
        aspectmode: "manual",
        aspectratio: { x: 1, y: 1, z: 0.35 },
        camera: { eye: { x: 1.3, y: -1.5, z: 0.8 } },
      },
    },
  );
}
