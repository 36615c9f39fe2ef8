// The dashboard's figures: results in, plotly traces out, drawn with units on every axis.
// Every trace carries `meta` (what it shows) so that scripts and tests can find it.

import { COLOURS, axis, draw, linspace } from "./plots.js";
import { cyclicAt, lawAt, paperAt, polyval } from "./shapes.js";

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
 * The flap mode at one azimuth: the measured mean flap per marker with its scatter (error
 * bars, one standard deviation over the revolutions), the fitted polynomial from the hinge
 * to the tip, and the hinge constraint (flap 0 at r_hinge/R).
 */
export function drawModeOne(id, { rows, fit, hinge, azimuthDeg, provisional }) {
  const xMax = Math.max(1, ...rows.map((r) => r.r_over_R));
  const traces = [
    {
      meta: "measured",
      name: "measured mean \u00b1 1 std",
      type: "scatter",
      mode: "markers",
      x: rows.map((r) => r.r_over_R),
      y: rows.map((r) => r.flap_mm),
      customdata: rows.map((r) => [r.marker_id, r.n_used, r.n_rejected]),
      error_y: { type: "data", array: rows.map((r) => r.flap_std_mm), visible: true, thickness: 1.2, width: 3 },
      marker: { color: COLOURS[0], size: 8 },
      hovertemplate: "marker %{customdata[0]}<br>r/R %{x:.3f}<br>flap %{y:.2f} mm<br>used %{customdata[1]}, rejected %{customdata[2]}<extra></extra>",
    },
  ];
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

/** The flap modes of every azimuth together: fitted curves coloured around the rotor, measured means as dots. */
export function drawModeAll(id, { rowsByAzimuth, fits, hinge, azimuths }) {
  const n = azimuths.length;
  const xMax = Math.max(1, ...[...rowsByAzimuth.values()].flat().map((r) => r.r_over_R));
  const traces = [];
  azimuths.forEach(({ index, deg }, i) => {
    const colour = azimuthColour(i, n);
    const rows = rowsByAzimuth.get(index) || [];
    const fit = fits.find((f) => f.azimuth_index === index);
    const group = `az${index}`;
    traces.push({
      meta: `measured:${index}`,
      name: `${deg.toFixed(0)} deg`,
      legendgroup: group,
      showlegend: !fit,
      type: "scatter",
      mode: "markers",
      x: rows.map((r) => r.r_over_R),
      y: rows.map((r) => r.flap_mm),
      marker: { color: colour, size: 5, opacity: 0.75 },
      hovertemplate: `\u03c8 ${deg.toFixed(1)} deg<br>r/R %{x:.3f}<br>flap %{y:.2f} mm<extra></extra>`,
    });
    if (fit) {
      const c = modeCurve(fit, hinge, xMax);
      traces.push({
        meta: `fit:${index}`,
        name: `${deg.toFixed(0)} deg`,
        legendgroup: group,
        type: "scatter",
        mode: "lines",
        x: c.x,
        y: c.y,
        line: { color: colour, width: 1.6 },
        hovertemplate: `\u03c8 ${deg.toFixed(1)} deg<br>r/R %{x:.3f}<br>fit %{y:.2f} mm<extra></extra>`,
      });
    }
  });
  traces.push({
    meta: "hinge",
    name: "hinge",
    type: "scatter",
    mode: "markers",
    x: [hinge],
    y: [0],
    marker: { symbol: "diamond", size: 12, color: "#24292f" },
    hovertemplate: "hinge r/R %{x:.3f}<br>flap 0 mm (constraint)<extra></extra>",
  });
  return draw(
    id,
    traces,
    {
      xaxis: axis("r/R", { range: [0, xMax + 0.03] }),
      yaxis: axis("flap (mm)"),
      legend: { orientation: "v", x: 1.01, y: 1, font: { size: 11 }, title: { text: "\u03c8" } },
      margin: { l: 64, r: 90, t: 40, b: 56 },
      ...hingeDecorations(hinge),
    },
    "All azimuths",
  );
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
      name: "mean over revolutions \u00b1 1 std",
      type: "scatter",
      mode: "markers",
      x: means.map((r) => r.azimuth_deg),
      y: means.map((r) => r.flap_mm),
      error_y: { type: "data", array: means.map((r) => r.flap_std_mm), visible: true, thickness: 1.2, width: 3 },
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
    traces.push({
      meta: "harmonic-fit",
      name: `harmonic fit, 1 to ${law.harmonics.length}/rev`,
      type: "scatter",
      mode: "lines",
      x: psi,
      y: psi.map((p) => lawAt(law, p)),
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

/** The amplitude spectrum of a marker's flap series: amplitude (mm) against frequency (per revolution). */
export function drawSpectrum(id, { title, spectrum }) {
  const traces = spectrum
    ? [
        {
          meta: "spectrum",
          name: "amplitude",
          type: "bar",
          x: spectrum.per_rev,
          y: spectrum.amplitude_mm,
          marker: { color: COLOURS[0] },
          hovertemplate: "%{x:.2f}/rev<br>%{y:.3f} mm<extra></extra>",
        },
      ]
    : [];
  return draw(id, traces, { xaxis: axis("frequency (per revolution)", { rangemode: "tozero" }), yaxis: axis("amplitude (mm)", { rangemode: "tozero" }), showlegend: false }, title);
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
      marker: { color: colour, size: 7, opacity: faded ? 0.35 : 1 },
      hovertemplate: "\u03c8 %{x:.1f} deg<br>delta %{y:.2f} mm<extra></extra>",
    });
    if (e.fit) {
      traces.push({
        meta: `sine-fit:${e.label}`,
        name: `sine fit: ${e.fit.amplitude_mm.toFixed(2)} mm, phase ${e.fit.phase_deg.toFixed(1)} deg`,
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

/** Lead-lag angle per azimuth with its scatter over the revolutions. */
export function drawLeadlag(id, rows) {
  return draw(
    id,
    [
      {
        meta: "leadlag",
        name: "lead-lag \u00b1 1 std",
        type: "scatter",
        mode: "lines+markers",
        x: rows.map((r) => r.azimuth_deg),
        y: rows.map((r) => r.lag_deg),
        error_y: { type: "data", array: rows.map((r) => r.lag_std_deg ?? 0), visible: rows.some((r) => r.lag_std_deg !== null) },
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
