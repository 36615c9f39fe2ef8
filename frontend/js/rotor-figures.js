// The rotor's figures: the blades' track split round the disk with its U95 and the campaign's
// tolerance, each blade's flap at the station, the tip-path plane in 3D, and across a
// campaign's sessions the plane against collective and cyclic. Every trace carries `meta`.

import { COLOURS, axis, draw, linspace } from "./plots.js";

const AZIMUTH_AXIS = axis("disk azimuth \u03c8 (deg)", { range: [-5, 365], dtick: 60 });

function bladeColour(b) {
  return COLOURS[b % COLOURS.length];
}

function byBlade(rows) {
  const out = new Map();
  for (const r of rows) {
    if (!out.has(r.blade)) out.set(r.blade, []);
    out.get(r.blade).push(r);
  }
  for (const list of out.values()) list.sort((a, b) => a.azimuth_index - b.azimuth_index);
  return [...out.entries()].sort((a, b) => a[0] - b[0]);
}

/**
 * The track split round the disk: each blade's split (against the reference blade, or the
 * blades' mean) at each disk azimuth with its U95 as error bars, and the tolerance at
 * +-`tolerance` mm (none when null).
 */
export function drawTrack(id, rows, { tolerance, reference }) {
  const traces = byBlade(rows).map(([b, list]) => ({
    meta: `split:${b}`,
    name: `blade ${b}`,
    type: "scatter",
    mode: "lines+markers",
    x: list.map((r) => r.azimuth_deg),
    y: list.map((r) => r.split_mm),
    // No bar where a value has no U95 (a revolution short of a frame there).
    error_y: { type: "data", array: list.map((r) => r.split_u95_mm), visible: true, thickness: 1, width: 2 },
    line: { color: bladeColour(b), width: 1.6 },
    marker: { color: bladeColour(b), size: 6, symbol: list.map((r) => (r.split_within_noise ? "circle-open" : "circle")) },
    customdata: list.map((r) => [r.split_u95_mm, r.split_within_noise ? "within the noise" : "beyond the noise"]),
    hovertemplate: `blade ${b}<br>\u03c8 %{x:.1f} deg<br>split %{y:.2f} mm \u00b1 %{customdata[0]:.2f} (U95)<br>%{customdata[1]}<extra></extra>`,
  }));
  const layout = { xaxis: AZIMUTH_AXIS, yaxis: axis(`split vs ${reference === "mean" ? "mean" : `blade ${reference}`} (mm)`) };
  if (tolerance !== null && tolerance !== undefined) {
    traces.push({
      meta: "tolerance",
      name: `tolerance \u00b1${tolerance} mm`,
      type: "scatter",
      mode: "lines",
      x: [-5, 365, null, -5, 365],
      y: [tolerance, tolerance, null, -tolerance, -tolerance],
      line: { color: "#cf222e", width: 1.5, dash: "dash" },
      hoverinfo: "skip",
    });
  }
  return draw(id, traces, layout, "Track split (open markers: within the noise)");
}

/** Each blade's flap at the station against the disk azimuth (the blade's height there). */
export function drawTips(id, rows, stationMm) {
  const traces = byBlade(rows).map(([b, list]) => ({
    meta: `tip:${b}`,
    name: `blade ${b}`,
    type: "scatter",
    mode: "lines+markers",
    x: list.map((r) => r.azimuth_deg),
    y: list.map((r) => r.tip_flap_mm),
    line: { color: bladeColour(b), width: 1.6 },
    marker: { color: bladeColour(b), size: 5 },
    hovertemplate: `blade ${b}<br>\u03c8 %{x:.1f} deg<br>flap %{y:.2f} mm<extra></extra>`,
  }));
  return draw(id, traces, { xaxis: AZIMUTH_AXIS, yaxis: axis(`flap at r = ${stationMm.toFixed(0)} mm (mm)`) }, "Tip height per blade");
}

/**
 * The tip-path plane in 3D, hub frame: each blade's station point at every disk azimuth (x, y
 * on the station's circle, psi in the direction of rotation; z its flap) and the plane of the
 * fitted cone and tilt, z = L tan(cone + tilt_1c cos psi + tilt_1s sin psi) round the circle
 * (L = r_s - e), filled as a fan from its centre.
 */
export function drawTpp(id, rotor, rotation) {
  const sign = rotation === "cw" ? -1 : 1;
  const rs = rotor.station_r_mm;
  const lever = rs - rotor.hinge_offset_mm;
  const rad = Math.PI / 180;
  const traces = byBlade(rotor.track).map(([b, list]) => ({
    meta: `tips:${b}`,
    name: `blade ${b}`,
    type: "scatter3d",
    mode: "markers",
    x: list.map((r) => rs * Math.cos(r.azimuth_deg * rad)),
    y: list.map((r) => sign * rs * Math.sin(r.azimuth_deg * rad)),
    z: list.map((r) => r.tip_flap_mm),
    marker: { size: 4, color: bladeColour(b) },
    hovertemplate: `blade ${b}<br>X %{x:.0f} mm<br>Y %{y:.0f} mm<br>flap %{z:.2f} mm<extra></extra>`,
  }));
  const t = rotor.tip_path_plane;
  if (t.cone_deg !== null && t.tilt_1c_deg !== null && t.tilt_1s_deg !== null) {
    const psi = linspace(0, 360, 72).slice(0, 72);
    const z = (p) => lever * Math.tan((t.cone_deg + t.tilt_1c_deg * Math.cos(p * rad) + t.tilt_1s_deg * Math.sin(p * rad)) * rad);
    const x = [0, ...psi.map((p) => rs * Math.cos(p * rad))];
    const y = [0, ...psi.map((p) => sign * rs * Math.sin(p * rad))];
    const zz = [lever * Math.tan(t.cone_deg * rad), ...psi.map(z)];
    const n = psi.length;
    traces.push({
      meta: "tpp",
      name: "tip-path plane",
      type: "mesh3d",
      x,
      y,
      z: zz,
      i: Array.from({ length: n }, () => 0),
      j: Array.from({ length: n }, (_, k) => 1 + k),
      k: Array.from({ length: n }, (_, k) => 1 + ((k + 1) % n)),
      color: "#8c959f",
      opacity: 0.35,
      hoverinfo: "skip",
      showlegend: true,
    });
  }
  return draw(
    id,
    traces,
    {
      margin: { l: 0, r: 0, t: 30, b: 0 },
      scene: {
        xaxis: { title: { text: "X (mm)" } },
        yaxis: { title: { text: "Y (mm)" } },
        zaxis: { title: { text: "flap at the station (mm)" } },
        aspectmode: "manual",
        aspectratio: { x: 1, y: 1, z: 0.45 },
        camera: { eye: { x: 0.95, y: -1.1, z: 0.55 } },
      },
    },
    "Tip-path plane",
  );
}

function errorTrace(meta, name, rows, x, y, u, colour) {
  const keep = rows.filter((r) => r[y] !== null && r[y] !== undefined);
  return {
    meta,
    name,
    type: "scatter",
    mode: "markers",
    x: keep.map((r) => r[x]),
    y: keep.map((r) => r[y]),
    customdata: keep.map((r) => r.label),
    error_y: { type: "data", array: keep.map((r) => r[u] ?? null), visible: true, thickness: 1, width: 3 },
    marker: { color: colour, size: 8 },
    hovertemplate: `%{customdata}<br>${name}: %{y:.3f} deg<extra></extra>`,
  };
}

/** The tip-path plane's cone and tilts against collective (sessions without cyclic), with U95. */
export function drawTppCollective(id, rows) {
  const flat = rows.filter((r) => !r.cyclic_deg);
  const traces = [
    errorTrace("cone", "cone", flat, "collective_deg", "cone_deg", "cone_u95_deg", COLOURS[0]),
    errorTrace("tilt_1c", "tilt 1c", flat, "collective_deg", "tilt_1c_deg", "tilt_1c_u95_deg", COLOURS[1]),
    errorTrace("tilt_1s", "tilt 1s", flat, "collective_deg", "tilt_1s_deg", "tilt_1s_u95_deg", COLOURS[2]),
  ];
  return draw(id, traces, { xaxis: axis("collective (deg)"), yaxis: axis("angle (deg)") }, "Cone and tilt against collective");
}

/** Against commanded cyclic: every session's tilt, and the cyclic sessions' deltas of the plane from their base. */
export function drawTppCyclic(id, rows) {
  const withDelta = rows.filter((r) => r.delta_tilt_deg !== null && r.delta_tilt_deg !== undefined);
  const traces = [
    errorTrace("delta_1c", "\u0394 tilt 1c", withDelta, "cyclic_deg", "delta_1c_deg", "delta_1c_u95_deg", COLOURS[1]),
    errorTrace("delta_1s", "\u0394 tilt 1s", withDelta, "cyclic_deg", "delta_1s_deg", "delta_1s_u95_deg", COLOURS[2]),
    { ...errorTrace("delta_tilt", "\u0394 tilt", withDelta, "cyclic_deg", "delta_tilt_deg", "none", COLOURS[3]), error_y: { visible: false } },
    { ...errorTrace("tilt", "tilt", rows, "cyclic_deg", "tilt_deg", "none", COLOURS[0]), error_y: { visible: false }, marker: { color: COLOURS[0], size: 7, symbol: "diamond-open" } },
  ];
  return draw(id, traces, { xaxis: axis("commanded cyclic (deg)"), yaxis: axis("tip-path plane tilt (deg)") }, "Tilt and its cyclic deltas against cyclic");
}
