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
    [`${base}/flap_full.csv`, "flap_full.csv: the same with the standard errors"],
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

/** The flap table, formats.md's columns. */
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
      ],
      rows,
      { caption: `${rows.length} rows` },
    ),
  );
}
