// The session page's tables: counts used and rejected, the flap table, and the CSV downloads.

import { API } from "./api.js";
import { csvLink, fmt, h, table } from "./dom.js";

const enc = encodeURIComponent;

/** The summary's figures (SessionSummaryOut), as summary.csv has them. */
function summaryEntries(s) {
  if (!s) return [];
  const range = (r, end) => (r ? r[end] : null);
  return [
    ["frames total", s.frames_total],
    ["frames used", s.frames_used],
    ["frames skipped", s.frames_skipped.length],
    ["frames without ids", s.frames_without_ids],
    ["points", s.points],
    ["revolutions", s.revolutions],
    ["mode fit rms min mm", range(s.mode_fit_rms_mm, "min")],
    ["mode fit rms max mm", range(s.mode_fit_rms_mm, "max")],
    ["mode failures", Object.keys(s.mode_failures).length],
    ["flap min mm", range(s.flap_mm, "min")],
    ["flap max mm", range(s.flap_mm, "max")],
    ["missing reference", s.missing_reference.length],
    ["warnings", s.warnings.length],
    ...Object.entries(s.rejected).map(([reason, n]) => [`rejected › ${reason}`, n]),
    ...(s.error ? [["error", s.error]] : []),
  ];
}

/** Frames, samples used and rejected (2 sigma), fits, and the summary's own figures. */
export function renderCounts(holder, session, results) {
  const f = session.frames;
  const used = results.flap.reduce((s, r) => s + (r.n_used || 0), 0);
  const rejected = results.flap.reduce((s, r) => s + (r.n_rejected || 0), 0);
  const rows = [
    { what: "Frames received", value: f.total },
    { what: "Frames measured", value: f.measured },
    { what: "Frames failed", value: f.failed },
    { what: "Frames pending", value: f.pending },
    { what: "Revolutions", value: f.revolutions },
    { what: "Flap samples used", value: used },
    { what: "Flap samples rejected (2\u03c3)", value: rejected },
    { what: "Hub-frame points", value: results.points.length },
  ];
  if (results.fits) {
    rows.push({ what: "Azimuths with a mode fit", value: results.modes.fits.length });
    if (results.modes.failures.length) rows.push({ what: "Azimuths whose mode fit failed", value: results.modes.failures.length });
    rows.push({ what: "Markers with a time law", value: results.laws.filter((l) => l.harmonics.length).length });
  }
  const summary = summaryEntries(results.summary).map(([what, v]) => ({
    what,
    value: typeof v === "number" && !Number.isInteger(v) ? fmt(v, 3) : v,
  }));
  holder.replaceChildren(
    table(
      [
        { key: "what", label: "Count" },
        { key: "value", label: "Value", numeric: true, format: (v) => (v === null || v === undefined ? "\u2013" : String(v)) },
      ],
      rows,
      { caption: "Counts used and rejected" },
    ),
  );
  holder.querySelector("table").id = "counts";
  if (summary.length) {
    holder.append(
      h(
        "details",
        {},
        h("summary", {}, "Processing summary (summary.csv)"),
        table(
          [
            { key: "what", label: "Figure" },
            { key: "value", label: "Value", numeric: true, format: (v) => (v === null || v === undefined ? "\u2013" : String(v)) },
          ],
          summary,
          { caption: "As the worker reported it" },
        ),
      ),
    );
  }
}

/** Links to every CSV of this session (its kinds, docs/results.md), and to all of them in one zip. */
export function renderCsvLinks(list, session, results) {
  const base = `${API}/sessions/${enc(session.id)}`;
  const links = [
    [`${base}/flap.csv`, "flap.csv: flap per azimuth and marker"],
    [`${base}/flap_full.csv`, "flap_full.csv: the same with the standard errors and the whole uncertainty budget"],
    [`${base}/points.csv`, "points.csv: hub- and rig-frame points"],
  ];
  if (results.summary) links.push([`${base}/summary.csv`, "summary.csv: counts and figures"]);
  if (results.fits) {
    links.push(
      [`${base}/modes.csv`, "modes.csv: mode fits per azimuth"],
      [`${base}/laws.csv`, "laws.csv: harmonics per marker"],
      [`${base}/spectrum.csv`, "spectrum.csv: spectra per marker"],
      [`${base}/paper_fit.csv`, "paper_fit.csv: the paper's fit per marker"],
      [`${base}/series.csv`, "series.csv: each marker's series of revolutions"],
      [`${base}/leadlag.csv`, "leadlag.csv: lead-lag per azimuth"],
    );
    if (results.torsion) links.push([`${base}/torsion.csv`, "torsion.csv: elastic twist per station and azimuth"]);
    if (results.cyclic.length) links.push([`${API}/campaigns/${enc(session.campaign_id)}/cyclic.csv`, "cyclic.csv: the campaign's cyclic deltas"]);
    if (results.rotor) {
      links.push(
        [`${base}/track.csv`, "track.csv: each blade's track split round the disk, with U95"],
        [`${base}/rotor.csv`, "rotor.csv: each blade's cone, flap angles and splits, with U95"],
        [`${base}/track_harmonics.csv`, "track_harmonics.csv: harmonics of each blade's split"],
        [`${base}/modes_blades.csv`, "modes_blades.csv: every blade's mode fits"],
        [`${base}/laws_blades.csv`, "laws_blades.csv: every blade's time laws"],
      );
    }
  }
  if (results.rotor || session.role === "reference") {
    links.push(
      [`${base}/blades.csv`, "blades.csv: the marked blades and how they were told apart"],
      [`${base}/flap_blades.csv`, "flap_blades.csv: every blade's flap"],
      [`${base}/leadlag_blades.csv`, "leadlag_blades.csv: every blade's lead-lag"],
    );
  }
  if (session.role === "reference") links.push([`${base}/hub_residuals.csv`, "hub_residuals.csv: the hub frame's markers"]);
  const items = links.map(([href, label]) => h("li", {}, csvLink(href, label)));
  const all = csvLink(`${base}/export.zip`, "Download all (zip): every CSV above with a README of the columns");
  all.id = "session-export";
  list.replaceChildren(h("li", {}, all), ...items);
}

/** The flap table: formats.md's columns, then the flap's U95 (empty: unknown, one revolution). */
export function renderFlapTable(holder, rows) {
  holder.replaceChildren(
    table(
      [
        { key: "azimuth_index", label: "azimuth index", numeric: true },
        { key: "azimuth_deg", label: "\u03c8 (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "marker_id", label: "marker", numeric: true },
        { key: "r_mm", label: "r (mm)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "r_over_R", label: "r/R", numeric: true, format: (v) => fmt(v, 4) },
        { key: "flap_mm", label: "flap (mm)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "flap_std_mm", label: "std (mm)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "n_used", label: "used", numeric: true },
        { key: "n_rejected", label: "rejected", numeric: true },
        { key: "flap_u95_mm", label: "\u00b1 U95 (mm)", numeric: true, format: (v) => (v === null || v === undefined ? "unknown" : fmt(v, 3)) },
      ],
      rows,
      { caption: `${rows.length} rows` },
    ),
  );
}

function quantile(sorted, q) {
  if (!sorted.length) return null;
  const i = Math.min(sorted.length - 1, Math.max(0, Math.round(q * (sorted.length - 1))));
  return sorted[i];
}

/**
 * The quality card: what every result rests on. calibration: the campaign's (CalibrationOut:
 * its report's per-pair errors and each parameter's standard deviation); hub: the reference's
 * hub frame (HubFrameOut: per-marker axis residuals, rejected markers, azimuth residuals);
 * summary: this session's (rejections by reason, frames skipped); points: its marker points
 * (each centre pair's reprojection residual).
 */
export function renderQuality(holder, { calibration, hub, summary, points }) {
  const parts = [];
  const cal = h("div", { id: "quality-calibration" }, h("h3", {}, "Calibration"));
  if (!calibration) {
    cal.append(h("p", { class: "figure-note" }, "The campaign's calibration could not be read."));
  } else {
    const report = calibration.report;
    cal.append(
      h(
        "p",
        {},
        `${calibration.kind === "images" ? "Solved from the campaign's images" : "Supplied solved"}; RMS reprojection error ${calibration.rms_px === null ? "not given" : `${fmt(calibration.rms_px, 4)} px`}.`,
      ),
    );
    if (report && report.pairs && report.pairs.length) {
      cal.append(
        table(
          [
            { key: "pair", label: "pair" },
            { key: "rms_px", label: "RMS (px)", numeric: true, format: (v) => fmt(v, 4) },
            { key: "left_rms_px", label: "left (px)", numeric: true, format: (v) => fmt(v, 4) },
            { key: "right_rms_px", label: "right (px)", numeric: true, format: (v) => fmt(v, 4) },
          ],
          report.pairs,
          { caption: `Per-view errors: ${report.pairs.length} pairs used, ${report.pairs_dropped ?? 0} dropped, ${(report.corners_dropped || []).length} corners dropped` },
        ),
      );
      cal.lastChild.id = "quality-views";
    } else {
      const p = h("p", { class: "figure-note" }, "No per-view errors: the calibration was supplied solved, not solved here.");
      p.id = "quality-no-views";
      cal.append(p);
    }
    const std = Object.entries((report && report.std) || calibration.std || {});
    if (std.length) {
      cal.append(
        h(
          "details",
          {},
          h("summary", {}, `Each parameter's standard deviation (${std.length})`),
          table(
            [
              { key: "name", label: "parameter" },
              { key: "std", label: "std", numeric: true, format: (v) => (v === null ? "\u2013" : String(v)) },
            ],
            std.map(([name, v]) => ({ name, std: v })),
            { caption: "px for fx fy cx cy, 1 for distortion, rad for R, mm for T" },
          ),
        ),
      );
      cal.lastChild.querySelector("table").id = "quality-std";
    } else {
      const p = h("p", { class: "figure-note" }, "No parameter covariance: the calibration's own uncertainty is not in the budget (solve it with the bundle adjustment).");
      p.id = "quality-no-std";
      cal.append(p);
    }
  }
  parts.push(cal);

  const hubEl = h("div", { id: "quality-hub" }, h("h3", {}, "Hub frame"));
  if (!hub) {
    hubEl.append(h("p", { class: "figure-note" }, "No hub frame yet (the reference session has not been fitted)."));
  } else {
    const az = hub.azimuth_residual_deg.map((a) => Math.abs(a.residual_deg));
    hubEl.append(
      h(
        "p",
        {},
        `Axis fit (${hub.method}): ${hub.residuals.length} markers, ${hub.rejected.length} rejected; azimuth residuals up to ${fmt(az.length ? Math.max(...az) : null, 3)} deg; origin scatter ${fmt(hub.origin_scatter_mm, 3)} mm.`,
      ),
      table(
        [
          { key: "marker_id", label: "marker", numeric: true },
          { key: "rms_mm", label: "axis residual RMS (mm)", numeric: true, format: (v) => fmt(v, 3) },
        ],
        hub.residuals,
        { caption: "Each marker's distance from its circle about the fitted shaft axis" },
      ),
    );
    hubEl.lastChild.id = "quality-axis";
    for (const r of hub.rejected) hubEl.append(h("p", { class: "figure-note" }, `marker ${r.marker_id} left out: ${r.reason}`));
  }
  parts.push(hubEl);

  const det = h("div", { id: "quality-detection" }, h("h3", {}, "Detection"));
  const rejected = summary ? Object.entries(summary.rejected || {}) : [];
  det.append(
    h("p", {}, summary ? `${summary.frames_used} of ${summary.frames_total} frames used, ${summary.frames_skipped.length} skipped, ${summary.frames_without_ids ?? 0} without marker ids.` : "No summary yet."),
    table(
      [
        { key: "reason", label: "rejected candidates, by reason" },
        { key: "n", label: "count", numeric: true },
      ],
      rejected.map(([reason, n]) => ({ reason, n })),
      { caption: rejected.length ? "What the detector and the matching refused" : "Nothing was rejected" },
    ),
  );
  det.lastChild.id = "quality-rejections";
  parts.push(det);

  const cen = h("div", { id: "quality-centres" }, h("h3", {}, "Marker centres"));
  const res = (points || []).map((p) => p.residual_px).filter((v) => v !== null && v !== undefined).sort((a, b) => a - b);
  cen.append(
    table(
      [
        { key: "what", label: "reprojection residual of the centre pairs" },
        { key: "v", label: "px", numeric: true, format: (v, r) => (r.what === "points" ? String(v) : fmt(v, 4)) },
      ],
      [
        { what: "points", v: res.length },
        { what: "median", v: quantile(res, 0.5) },
        { what: "95th percentile", v: quantile(res, 0.95) },
        { what: "largest", v: res.length ? res[res.length - 1] : null },
      ],
      { caption: "How well each left-right pair of centres meets in 3D" },
    ),
  );
  cen.lastChild.id = "quality-residuals";
  parts.push(cen);
  holder.replaceChildren(...parts);
}
