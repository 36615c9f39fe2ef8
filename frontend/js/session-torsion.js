// The session page's torsion section, for a campaign whose layout has torsion stations
// (markers of one blade at two chord positions): elastic twist against azimuth per station
// with its U95 and harmonic law, twist along the span at a chosen azimuth with the first-mode
// fit, and, for a cyclic session, the commanded against the measured 1/rev pitch.
// The torsion kind's JSON is read by its documented fields only (TorsionOut,
// backend/result_schemas_torsion.py).

import { fmt, h, table } from "./dom.js";
import { COLOURS, axis, draw, linspace } from "./plots.js";

const AZIMUTH_AXIS = axis("rotor azimuth \u03c8 (deg)", { range: [-5, 365], dtick: 60 });

/**
 * Whether a layout (campaign.json markers) has a torsion station, by flapscope's rule
 * (flapscope/rotor/torsion_layout.py): markers of one blade within one diameter of radius of
 * the group's innermost, chord positions at least half a diameter apart.
 */
export function hasTorsionStations(markers) {
  const blades = new Map();
  for (const m of markers || []) {
    if (!blades.has(m.blade)) blades.set(m.blade, []);
    blades.get(m.blade).push(m);
  }
  for (const specs of blades.values()) {
    specs.sort((a, b) => a.radius_mm - b.radius_mm || (b.chord_mm ?? 0) - (a.chord_mm ?? 0));
    let group = [];
    const groups = [];
    for (const m of specs) {
      if (group.length && m.radius_mm - group[0].radius_mm <= Math.max(group[0].diameter_mm, m.diameter_mm)) group.push(m);
      else groups.push((group = [m]));
    }
    for (const g of groups) {
      const chords = g.map((m) => m.chord_mm ?? 0);
      if (Math.max(...chords) - Math.min(...chords) >= 0.5 * Math.min(...g.map((m) => m.diameter_mm))) return true;
    }
  }
  return false;
}

/**
 * torsion (TorsionOut) -> {stations: [{station, radius_mm, r_over_R, fore, aft}], rows:
 * [{azimuth_index, azimuth_deg, station, theta_deg, theta_ref_deg, commanded_deg, twist_deg,
 * twist_std_deg, twist_u95_deg, n_used, flap_axis_mm, inplane_mm}], laws: [{station, offset_deg,
 * harmonics, failure, commanded_1rev, pitch_1rev}], span: [...], hinge, tip, commanded, reference}.
 */
export function normTorsion(t) {
  if (!t) return null;
  const step = 360 / t.azimuths_per_rev;
  const r = t.rows;
  const rows = r.azimuth_index.map((a, i) => ({
    azimuth_index: a,
    azimuth_deg: t.azimuth0_deg + a * step,
    station: r.station[i],
    theta_deg: r.theta_deg[i],
    theta_ref_deg: r.theta_ref_deg[i],
    commanded_deg: r.commanded_deg[i],
    twist_deg: r.twist_deg[i],
    twist_std_deg: r.twist_std_deg[i],
    twist_u95_deg: r.twist_u95_deg[i],
    n_used: r.n_used[i],
    flap_axis_mm: r.flap_axis_mm[i],
    inplane_mm: r.inplane_mm[i],
  }));
  return {
    stations: t.stations.map((s) => ({ station: s.station, radius_mm: s.radius_mm, r_over_R: s.radius_mm / t.tip_radius_mm, fore: s.marker_ids[0], aft: s.marker_ids[s.marker_ids.length - 1] })),
    rows,
    laws: t.laws.map((l) => ({
      station: l.station,
      failure: l.failure,
      offset_deg: l.fit ? l.fit.offset_deg : null,
      harmonics: l.fit ? l.fit.harmonics.map((k) => ({ k: k.k, a_cos_deg: k.a_cos_deg, b_sin_deg: k.b_sin_deg, amplitude_deg: k.amplitude_deg, amplitude_u95_deg: k.amplitude_u95_deg, phase_deg: k.phase_deg })) : [],
      commanded_1rev: l.commanded_1rev,
      pitch_1rev: l.pitch_1rev,
    })),
    span: t.span.map((s) => ({ azimuth_index: s.azimuth_index, azimuth_deg: s.azimuth_deg, root_deg: s.root_deg, tip_deg: s.tip_deg, tip_u95_deg: s.tip_u95_deg, rms_deg: s.rms_deg, dof: s.dof, failure: s.failure })),
    hinge: t.hinge_offset_mm / t.tip_radius_mm,
    commanded: t.commanded,
    reference: t.reference_commanded,
  };
}

/** A station's twist law at psi (deg): t0 + sum a cos k psi + b sin k psi. */
export function twistLawAt(law, psiDeg) {
  const p = (psiDeg * Math.PI) / 180;
  let y = law.offset_deg ?? 0;
  for (const k of law.harmonics) y += k.a_cos_deg * Math.cos(k.k * p) + k.b_sin_deg * Math.sin(k.k * p);
  return y;
}

/** The span fit at r/R x: t_root + t_tip sin(pi/2 (x - hinge)/(1 - hinge)). */
export function spanFitAt(fit, hinge, x) {
  return fit.root_deg + fit.tip_deg * Math.sin((0.5 * Math.PI * (x - hinge)) / (1 - hinge));
}

function u95Bars(rows) {
  return { type: "data", array: rows.map((r) => r.twist_u95_deg ?? 0), visible: rows.some((r) => r.twist_u95_deg !== null), thickness: 1.2, width: 3 };
}

/** Twist against azimuth: each station's means with their U95 and its harmonic law. */
export function drawTwistAzimuth(id, t) {
  const traces = [];
  const psi = linspace(0, 360, 180);
  t.stations.forEach((s, i) => {
    const colour = COLOURS[i % COLOURS.length];
    const rows = t.rows.filter((r) => r.station === s.station).sort((a, b) => a.azimuth_index - b.azimuth_index);
    const group = `station${s.station}`;
    traces.push({
      meta: `twist:${s.station}`,
      name: `station ${s.station}, r/R ${s.r_over_R.toFixed(3)} \u00b1 U95`,
      legendgroup: group,
      type: "scatter",
      mode: "markers",
      x: rows.map((r) => r.azimuth_deg),
      y: rows.map((r) => r.twist_deg),
      customdata: rows.map((r) => [r.n_used, r.twist_u95_deg]),
      error_y: u95Bars(rows),
      marker: { color: colour, size: 7 },
      hovertemplate: `station ${s.station}<br>\u03c8 %{x:.1f} deg<br>twist %{y:.3f} deg<br>U95 %{customdata[1]:.3f} deg, %{customdata[0]} revolutions<extra></extra>`,
    });
    const law = t.laws.find((l) => l.station === s.station);
    if (law && law.harmonics.length) {
      traces.push({
        meta: `twist-law:${s.station}`,
        name: `station ${s.station}: harmonic law`,
        legendgroup: group,
        showlegend: false,
        type: "scatter",
        mode: "lines",
        x: psi,
        y: psi.map((p) => twistLawAt(law, p)),
        line: { color: colour, width: 1.8 },
        hovertemplate: `station ${s.station} law<br>\u03c8 %{x:.1f} deg<br>%{y:.3f} deg<extra></extra>`,
      });
    }
  });
  return draw(id, traces, { xaxis: AZIMUTH_AXIS, yaxis: axis("elastic twist (deg)") });
}

/** Twist along the span at one azimuth: the stations' means with their U95 and the first-mode fit. */
export function drawTwistSpan(id, t, azimuthIndex) {
  const rows = t.rows.filter((r) => r.azimuth_index === azimuthIndex);
  const at = rows.map((r) => ({ ...r, x: t.stations.find((s) => s.station === r.station).r_over_R })).sort((a, b) => a.x - b.x);
  const traces = [
    {
      meta: "span-twist",
      name: "stations \u00b1 U95",
      type: "scatter",
      mode: "markers",
      x: at.map((r) => r.x),
      y: at.map((r) => r.twist_deg),
      customdata: at.map((r) => r.station),
      error_y: u95Bars(at),
      marker: { color: COLOURS[0], size: 9 },
      hovertemplate: "station %{customdata}<br>r/R %{x:.3f}<br>twist %{y:.3f} deg<extra></extra>",
    },
  ];
  const fit = t.span.find((s) => s.azimuth_index === azimuthIndex);
  if (fit && fit.root_deg !== null) {
    const x = linspace(t.hinge, 1, 60);
    traces.push({
      meta: "span-fit",
      name: "first torsion mode, t_root + t_tip sin(\u03c0x/2)",
      type: "scatter",
      mode: "lines",
      x,
      y: x.map((v) => spanFitAt(fit, t.hinge, v)),
      line: { color: COLOURS[1], width: 2.2 },
      hovertemplate: "r/R %{x:.3f}<br>mode fit %{y:.3f} deg<extra></extra>",
    });
  }
  const deg = rows.length ? rows[0].azimuth_deg : 0;
  return draw(id, traces, { xaxis: axis("r/R", { range: [0, 1.03] }), yaxis: axis("elastic twist (deg)") }, `\u03c8 = ${deg.toFixed(1)} deg`);
}

/** Measured pitch against the reference (theta - theta_ref) per station, and the commanded pitch. */
export function drawPitch(id, t) {
  const traces = [];
  t.stations.forEach((s, i) => {
    const rows = t.rows.filter((r) => r.station === s.station).sort((a, b) => a.azimuth_index - b.azimuth_index);
    traces.push({
      meta: `pitch:${s.station}`,
      name: `measured, station ${s.station}`,
      type: "scatter",
      mode: "lines+markers",
      x: rows.map((r) => r.azimuth_deg),
      y: rows.map((r) => r.theta_deg - r.theta_ref_deg),
      marker: { color: COLOURS[i % COLOURS.length], size: 6 },
      line: { color: COLOURS[i % COLOURS.length], width: 1 },
      hovertemplate: `station ${s.station}<br>\u03c8 %{x:.1f} deg<br>pitch %{y:.3f} deg<extra></extra>`,
    });
  });
  const psi = linspace(0, 360, 180);
  const c = t.commanded;
  const r = t.reference;
  traces.push({
    meta: "commanded",
    name: "commanded: collective + cyclic cos \u03c8",
    type: "scatter",
    mode: "lines",
    x: psi,
    y: psi.map((p) => c.collective_deg - r.collective_deg + (c.cyclic_deg - r.cyclic_deg) * Math.cos((p * Math.PI) / 180)),
    line: { color: "#24292f", width: 2, dash: "dash" },
    hovertemplate: "\u03c8 %{x:.1f} deg<br>commanded %{y:.3f} deg<extra></extra>",
  });
  return draw(id, traces, { xaxis: AZIMUTH_AXIS, yaxis: axis("pitch against the reference (deg)") });
}

export class TorsionView {
  constructor() {
    this.data = null;
    this.azimuth = null;
  }

  bind() {
    this.select = document.getElementById("torsion-azimuth");
    this.select.addEventListener("change", () => {
      this.azimuth = Number(this.select.value);
      this.drawSpan();
    });
  }

  async render(torsion) {
    this.data = torsion;
    const azimuths = [...new Map(torsion.rows.map((r) => [r.azimuth_index, r.azimuth_deg])).entries()].sort((a, b) => a[0] - b[0]);
    if (this.azimuth === null || !azimuths.some(([a]) => a === this.azimuth)) this.azimuth = azimuths.length ? azimuths[0][0] : null;
    const wanted = azimuths.map(([a]) => a).join("|");
    if (this.select.dataset.options !== wanted) {
      this.select.replaceChildren(...azimuths.map(([a, deg]) => h("option", { value: String(a) }, `\u03c8 = ${deg.toFixed(1)} deg (index ${a})`)));
      this.select.dataset.options = wanted;
    }
    this.select.value = String(this.azimuth);
    await drawTwistAzimuth("twist-plot", torsion);
    await this.drawSpan();
    const cyclic = torsion.commanded.cyclic_deg - torsion.reference.cyclic_deg;
    const pitchNote = document.getElementById("pitch-note");
    const pitchPlot = document.getElementById("pitch-plot");
    if (cyclic !== 0) {
      pitchPlot.hidden = false;
      pitchNote.textContent = `Commanded cyclic ${fmt(cyclic, 2)} deg (1/rev, peak at \u03c8 = 0) against the 1/rev of the measured pitch (the section's pitch minus the reference's) at each station, with its U95.`;
      await drawPitch("pitch-plot", torsion);
    } else {
      pitchPlot.hidden = true;
      pitchNote.textContent = "No cyclic pitch is commanded in this session: the 1/rev of its pitch is the blade's own.";
    }
    document.getElementById("pitch-table").replaceChildren(this.pitchTable());
  }

  async drawSpan() {
    if (!this.data || this.azimuth === null) return;
    await drawTwistSpan("span-plot", this.data, this.azimuth);
    const fit = this.data.span.find((s) => s.azimuth_index === this.azimuth);
    document.getElementById("span-figure").textContent = fit && fit.root_deg !== null
      ? `t_root ${fmt(fit.root_deg, 3)} deg, t_tip ${fmt(fit.tip_deg, 3)}${fit.tip_u95_deg !== null ? ` \u00b1 ${fmt(fit.tip_u95_deg, 3)}` : ""} deg${fit.dof > 0 ? `, residual ${fmt(fit.rms_deg, 3)} deg` : ""}`
      : `No mode fit at this azimuth${fit && fit.failure ? `: ${fit.failure}` : ""}`;
  }

  pitchTable() {
    const rows = this.data.laws.map((l) => ({
      station: l.station,
      commanded: l.commanded_1rev.amplitude_deg,
      commanded_phase: l.commanded_1rev.amplitude_deg > 0 ? l.commanded_1rev.phase_deg : null,
      measured: l.pitch_1rev ? l.pitch_1rev.amplitude_deg : null,
      u95: l.pitch_1rev ? l.pitch_1rev.amplitude_u95_deg : null,
      phase: l.pitch_1rev ? l.pitch_1rev.phase_deg : null,
      twist1: l.harmonics.length ? l.harmonics[0].amplitude_deg : null,
      note: l.failure ?? "",
    }));
    return table(
      [
        { key: "station", label: "station", numeric: true },
        { key: "commanded", label: "commanded 1/rev (deg)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "commanded_phase", label: "phase (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "measured", label: "measured 1/rev (deg)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "u95", label: "\u00b1 U95 (deg)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "phase", label: "phase (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "twist1", label: "twist 1/rev (deg)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "note", label: "note" },
      ],
      rows,
      { caption: "1/rev pitch A sin(\u03c8 + \u03c6): commanded against measured (twist plus command), per station" },
    );
  }
}
