// `/compare?sessions=ID,ID,...`: sessions from any campaigns side by side: overlays of their
// flap modes and time laws, the collective sweep (tip flap against collective, up and down
// approaches apart), and the differences A - B (the first session minus another) for flap,
// harmonics and cyclic deltas with their combined U95, marked where they are beyond the noise.
// Sessions are chosen from every campaign with the form on the page.

import { API, getJSON } from "./api.js";
import { fmt, fmtCollective, h, mountHeader, queryParam, showMessage, statusBadge, table } from "./dom.js";
import { COLOURS, axis, draw, linspace } from "./plots.js";
import { lawAt, normLaws, normModes, polyval } from "./shapes.js";

const enc = encodeURIComponent;
const ids = (queryParam("sessions") || "").split(",").map((s) => s.trim()).filter(Boolean);
let compared = [];
let differences = [];

function go(list) {
  window.location.href = list.length ? `/compare?sessions=${list.map(enc).join(",")}` : "/compare";
}

function colour(i) {
  return COLOURS[i % COLOURS.length];
}

function nameOf(c) {
  return `${c.session.label} (${c.campaign_name})`;
}

/** The outermost marker of a session's flap table and its flap averaged over the azimuths (mm). */
export function tipFlap(flap) {
  if (!flap.length) return null;
  const byMarker = new Map();
  for (const r of flap) {
    const m = byMarker.get(r.marker_id) || { r: 0, flap: 0, n: 0 };
    m.r += r.r_over_R;
    m.flap += r.flap_mm;
    m.n += 1;
    byMarker.set(r.marker_id, m);
  }
  let best = null;
  for (const [id, m] of byMarker) if (!best || m.r / m.n > best.r_over_R) best = { marker_id: id, r_over_R: m.r / m.n, flap_mm: m.flap / m.n };
  return best;
}

function renderSessionsTable() {
  const holder = document.getElementById("compare-sessions");
  if (!compared.length) {
    holder.replaceChildren(h("p", { class: "figure-note" }, "No session chosen yet."));
    return;
  }
  holder.replaceChildren(
    table(
      [
        { key: "i", label: "Colour", format: (i) => h("span", { class: "swatch", style: `display:inline-block;width:1.2em;height:0.8em;background:${colour(i)}`, "aria-hidden": "true" }) },
        { key: "label", label: "Session", format: (v, r) => h("a", { href: `/sessions/${enc(r.id)}` }, v) },
        { key: "campaign", label: "Campaign", format: (v, r) => h("a", { href: `/campaigns/${enc(r.campaign_id)}` }, v) },
        { key: "rpm", label: "Rotor speed (r/min)", numeric: true, format: (v) => fmt(v, 0) },
        { key: "collective", label: "Collective (deg, approach)", numeric: true },
        { key: "cyclic", label: "Cyclic (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "status", label: "Status", format: (v) => statusBadge(v) },
        { key: "id", label: "", format: (id, r) => h("button", { type: "button", class: "secondary", "aria-label": `Remove ${r.label} from the comparison`, onclick: () => go(ids.filter((x) => x !== id)) }, "Remove") },
      ],
      compared.map((c, i) => ({
        i,
        id: c.session.id,
        label: c.session.label,
        campaign: c.campaign_name,
        campaign_id: c.session.campaign_id,
        rpm: c.session.rotor_speed_rpm,
        collective: fmtCollective(c.session),
        cyclic: c.session.cyclic_deg,
        status: c.session.status,
      })),
      { caption: `${compared.length} session${compared.length === 1 ? "" : "s"}` },
    ),
  );
}

async function drawSweep() {
  const groups = { up: [], down: [], none: [] };
  let skipped = 0;
  for (const c of compared) {
    const tip = tipFlap(c.flap);
    if (c.session.role !== "measurement" || c.session.cyclic_deg !== 0 || !tip) {
      skipped += 1;
      continue;
    }
    groups[c.session.collective_approach || "none"].push({ x: c.session.collective_deg, y: tip.flap_mm, label: nameOf(c), r: tip.r_over_R, colour: colour(compared.indexOf(c)) });
  }
  // Approach by symbol and line style; each point in its session's colour (as in the table).
  const styles = { up: ["approach up", "triangle-up", "#24292f"], down: ["approach down", "triangle-down", "#57606a"], none: ["approach not given", "circle", "#8c959f"] };
  const traces = Object.entries(groups)
    .filter(([, pts]) => pts.length)
    .map(([key, pts]) => {
      pts.sort((a, b) => a.x - b.x);
      const [name, symbol, col] = styles[key];
      return {
        meta: `sweep:${key}`,
        name,
        type: "scatter",
        mode: "lines+markers",
        x: pts.map((p) => p.x),
        y: pts.map((p) => p.y),
        text: pts.map((p) => p.label),
        marker: { symbol, size: 12, color: pts.map((p) => p.colour), line: { color: col, width: 1.5 } },
        line: { color: col, dash: key === "down" ? "dash" : "solid" },
        hovertemplate: "%{text}<br>collective %{x:.2f} deg<br>tip flap %{y:.2f} mm<extra></extra>",
      };
    });
  document.getElementById("sweep-note").textContent =
    "Tip flap: each session's outermost marker, its flap averaged over the azimuths. Measurement sessions at 0 cyclic only" +
    (skipped ? ` (${skipped} other session${skipped === 1 ? "" : "s"} left out).` : ".");
  await draw("sweep-plot", traces, { xaxis: axis("collective (deg)"), yaxis: axis("tip flap (mm)") });
}

function azimuthOptions() {
  const seen = new Map();
  for (const c of compared) for (const r of c.flap) seen.set(r.azimuth_deg.toFixed(3), r.azimuth_deg);
  return [...seen.values()].sort((a, b) => a - b);
}

async function drawModes() {
  const select = document.getElementById("compare-azimuth");
  const options = azimuthOptions();
  if (!select.options.length) select.replaceChildren(...options.map((deg) => h("option", { value: String(deg) }, `\u03c8 = ${deg.toFixed(1)} deg`)));
  const deg = Number(select.value || options[0]);
  const traces = [];
  compared.forEach((c, i) => {
    const rows = c.flap.filter((r) => Math.abs(r.azimuth_deg - deg) < 1e-6).sort((a, b) => a.r_over_R - b.r_over_R);
    if (!rows.length) return;
    const group = c.session.id;
    traces.push({
      meta: `measured:${c.session.id}`,
      name: nameOf(c),
      legendgroup: group,
      type: "scatter",
      mode: "markers",
      x: rows.map((r) => r.r_over_R),
      y: rows.map((r) => r.flap_mm),
      error_y: { type: "data", array: rows.map((r) => (r.flap_u95_mm == null ? Number.NaN : r.flap_u95_mm)), visible: true, thickness: 1, width: 2 },
      marker: { color: colour(i), size: 6 },
      hovertemplate: `${nameOf(c)}<br>r/R %{x:.3f}<br>flap %{y:.2f} mm<extra></extra>`,
    });
    const fit = normModes(c.modes).fits.find((f) => f.azimuth_index === rows[0].azimuth_index);
    if (fit) {
      const x = linspace(fit.hinge_r_over_R ?? 0, Math.max(1, ...rows.map((r) => r.r_over_R)), 60);
      traces.push({
        meta: `fit:${c.session.id}`,
        name: `${c.session.label} fit`,
        legendgroup: group,
        showlegend: false,
        type: "scatter",
        mode: "lines",
        x,
        y: x.map((v) => polyval(fit.coefficients, v)),
        line: { color: colour(i), width: 2 },
        hovertemplate: `${nameOf(c)}<br>r/R %{x:.3f}<br>fit %{y:.2f} mm<extra></extra>`,
      });
    }
  });
  await draw("compare-modes-plot", traces, { xaxis: axis("r/R", { range: [0, 1.03] }), yaxis: axis("flap (mm)") }, `\u03c8 = ${deg.toFixed(1)} deg`);
}

function markerOptions() {
  const seen = new Map();
  for (const c of compared) {
    for (const r of c.flap) if (!seen.has(r.marker_id)) seen.set(r.marker_id, r.r_over_R);
  }
  return [...seen.entries()].sort((a, b) => a[1] - b[1]);
}

async function drawLaws() {
  const select = document.getElementById("compare-marker");
  const options = markerOptions();
  if (!select.options.length) {
    select.replaceChildren(...options.map(([id, r]) => h("option", { value: String(id) }, `marker ${id}, r/R ${r.toFixed(3)}`)));
    if (options.length) select.value = String(options[options.length - 1][0]);
  }
  const marker = Number(select.value);
  const psi = linspace(0, 360, 180);
  const traces = [];
  compared.forEach((c, i) => {
    const rows = c.flap.filter((r) => r.marker_id === marker).sort((a, b) => a.azimuth_deg - b.azimuth_deg);
    if (!rows.length) return;
    traces.push({
      meta: `mean:${c.session.id}`,
      name: nameOf(c),
      legendgroup: c.session.id,
      type: "scatter",
      mode: "markers",
      x: rows.map((r) => r.azimuth_deg),
      y: rows.map((r) => r.flap_mm),
      marker: { color: colour(i), size: 6 },
      hovertemplate: `${nameOf(c)}<br>\u03c8 %{x:.1f} deg<br>mean %{y:.2f} mm<extra></extra>`,
    });
    const law = normLaws(c.laws).find((l) => l.marker_id === marker);
    if (law && law.harmonics.length) {
      traces.push({
        meta: `harmonic-fit:${c.session.id}`,
        name: `${c.session.label} harmonic fit`,
        legendgroup: c.session.id,
        showlegend: false,
        type: "scatter",
        mode: "lines",
        x: psi,
        y: psi.map((p) => lawAt(law, p)),
        line: { color: colour(i), width: 2 },
        hovertemplate: `${nameOf(c)}<br>\u03c8 %{x:.1f} deg<br>fit %{y:.2f} mm<extra></extra>`,
      });
    }
  });
  await draw("compare-laws-plot", traces, { xaxis: axis("rotor azimuth \u03c8 (deg)", { range: [-5, 365], dtick: 60 }), yaxis: axis("flap (mm)") }, `marker ${marker}`);
}

function pmText(v, u, digits = 2) {
  if (v === null || v === undefined) return "\u2013";
  return `${v.toFixed(digits)} \u00b1 ${u === null || u === undefined ? "?" : u.toFixed(digits)}`;
}

function verdict(row) {
  return row.beyond_noise === null ? "unknown" : row.beyond_noise ? "differs" : "within the noise";
}

function diffTrace(meta, name, rows, colourName) {
  return {
    meta,
    name,
    type: "scatter",
    mode: "markers",
    x: rows.map((r) => r.azimuth_deg),
    y: rows.map((r) => r.diff),
    error_y: { type: "data", array: rows.map((r) => (r.u95 === null ? Number.NaN : r.u95)), visible: true, thickness: 1.2, width: 3 },
    customdata: rows.map((r) => verdict(r)),
    marker: { color: colourName, size: 8, symbol: rows.map((r) => (r.beyond_noise ? "circle" : "circle-open")) },
    hovertemplate: "\u03c8 %{x:.1f} deg<br>A \u2212 B %{y:.3f} mm<br>%{customdata}<extra></extra>",
  };
}

async function drawDifferences() {
  const bSelect = document.getElementById("diff-b");
  const d = differences[Number(bSelect.value || 0)];
  if (!d) return;
  const counts = d.counts;
  document.getElementById("diff-summary").replaceChildren(
    table(
      [
        { key: "part", label: "" },
        { key: "compared", label: "compared", numeric: true },
        { key: "beyond_noise", label: "beyond the noise", numeric: true },
        { key: "unknown", label: "unknown", numeric: true },
      ],
      ["flap", "harmonics", "cyclic"].map((part) => ({ part, ...counts[part] })),
      { caption: `${d.a_label} \u2212 ${d.b_label}; shared (cancels): ${d.shared.length ? d.shared.join(", ") : "nothing (separate campaigns)"}` },
    ),
  );
  document.getElementById("diff-summary").querySelector("table").id = "diff-counts";
  const markerSelect = document.getElementById("diff-marker");
  const markers = [...new Set(d.flap.map((r) => r.marker_id))].sort((x, y) => x - y);
  const wanted = markers.map(String).join(",");
  if (markerSelect.dataset.options !== wanted) {
    markerSelect.replaceChildren(...markers.map((m) => h("option", { value: String(m) }, `marker ${m}`)));
    markerSelect.dataset.options = wanted;
    markerSelect.value = String(markers[markers.length - 1]);
  }
  const marker = Number(markerSelect.value);
  const rows = d.flap.filter((r) => r.marker_id === marker).sort((x, y) => x.azimuth_index - y.azimuth_index);
  await draw("diff-flap-plot", [diffTrace("diff-flap", "flap A \u2212 B \u00b1 U95", rows, COLOURS[0])], { xaxis: axis("rotor azimuth \u03c8 (deg)", { range: [-5, 365], dtick: 60 }), yaxis: axis("flap difference (mm)"), showlegend: false }, `Flap, marker ${marker}`);
  const cyc = d.cyclic.filter((r) => r.quantity === "delta_mm");
  const cycHolder = document.getElementById("diff-cyclic-plot");
  cycHolder.hidden = !cyc.length;
  if (cyc.length) {
    await draw("diff-cyclic-plot", [diffTrace("diff-cyclic", "cyclic delta A \u2212 B \u00b1 U95", cyc, COLOURS[2])], { xaxis: axis("rotor azimuth \u03c8 (deg)", { range: [-5, 365], dtick: 60 }), yaxis: axis("delta difference (mm)"), showlegend: false }, "Cyclic deltas at r/R");
  }
  const fits = d.cyclic.filter((r) => r.quantity !== "delta_mm");
  document.getElementById("diff-cyclic-table").replaceChildren(
    fits.length
      ? table(
          [
            { key: "quantity", label: "sine fit" },
            { key: "a", label: "A", numeric: true, format: (v) => fmt(v, 2) },
            { key: "b", label: "B", numeric: true, format: (v) => fmt(v, 2) },
            { key: "d", label: "A \u2212 B \u00b1 U95", numeric: true },
            { key: "verdict", label: "" },
          ],
          fits.map((r) => ({ quantity: r.quantity, a: r.a, b: r.b, d: pmText(r.diff, r.u95), verdict: verdict(r) })),
          { caption: "Cyclic sine fits, d0 sin(\u03c8 + d2) + d3" },
        )
      : h("p", { class: "figure-note" }, "No cyclic deltas to compare: both sessions must be cyclic sessions with a fit."),
  );
  const hs = d.harmonics.filter((r) => r.marker_id === marker);
  const ks = [...new Set(hs.map((r) => r.k))].sort((x, y) => x - y);
  const cell = (k, q, digits) => {
    const r = hs.find((x) => x.k === k && x.quantity === q);
    return r ? `${pmText(r.diff, r.u95, digits)}${r.beyond_noise ? " *" : ""}` : "\u2013";
  };
  const htable = table(
    [
      { key: "k", label: "k (per rev)", numeric: true },
      { key: "amp", label: "amplitude (mm)", numeric: true },
      { key: "phase", label: "phase (deg)", numeric: true },
      { key: "cos", label: "a_k cos (mm)", numeric: true },
      { key: "sin", label: "b_k sin (mm)", numeric: true },
    ],
    ks.map((k) => ({ k, amp: cell(k, "amplitude_mm", 3), phase: cell(k, "phase_deg", 1), cos: cell(k, "a_cos_mm", 3), sin: cell(k, "b_sin_mm", 3) })),
    { caption: `A \u2212 B \u00b1 U95 at marker ${marker}; * beyond the noise` },
  );
  htable.id = "diff-harmonics-table";
  document.getElementById("diff-harmonics").replaceChildren(htable);
}

async function mountChooser() {
  const form = document.getElementById("chooser");
  form.replaceChildren(h("p", { class: "figure-note" }, "Loading the campaigns\u2026"));
  let campaigns;
  try {
    campaigns = await getJSON(`${API}/campaigns`);
  } catch (err) {
    form.replaceChildren(h("p", {}, `The campaigns could not be read: ${err.message}`));
    return;
  }
  const groups = [];
  for (const summary of campaigns) {
    const campaign = await getJSON(`${API}/campaigns/${enc(summary.id)}`);
    groups.push(
      h(
        "fieldset",
        { class: "chooser-campaign" },
        h("legend", {}, campaign.name),
        campaign.sessions.map((s) =>
          h(
            "label",
            { style: "display:inline-flex;gap:0.3rem;margin-right:1rem" },
            h("input", { type: "checkbox", name: "session", value: s.id, checked: ids.includes(s.id) }),
            `${s.label} (${fmtCollective(s)}, cyclic ${fmt(s.cyclic_deg, 1)} deg)`,
          ),
        ),
      ),
    );
  }
  form.replaceChildren(...groups, h("button", { type: "submit", id: "chooser-submit" }, "Compare the ticked sessions"));
  form.onsubmit = (ev) => {
    ev.preventDefault();
    go([...form.querySelectorAll('input[name="session"]:checked')].map((i) => i.value));
  };
}

async function main() {
  mountHeader("compare");
  const details = document.getElementById("chooser-details");
  details.addEventListener("toggle", () => {
    if (details.open && !details.dataset.loaded) {
      details.dataset.loaded = "1";
      mountChooser();
    }
  });
  const message = document.getElementById("compare-message");
  if (!ids.length) {
    showMessage(message, "info", "Choose sessions to compare below, or tick them on a campaign's page.");
    details.open = true;
    renderSessionsTable();
    return;
  }
  try {
    const body = await getJSON(`${API}/compare?sessions=${ids.map(enc).join(",")}${ids.length > 1 ? "&diff=true" : ""}`);
    compared = body.sessions;
    differences = body.differences || [];
  } catch (err) {
    showMessage(message, "error", `These sessions could not be compared: ${err.message}`);
    return;
  }
  renderSessionsTable();
  const without = compared.filter((c) => !c.flap.length).map((c) => c.session.label);
  if (without.length) showMessage(message, "warn", `No results yet for ${without.join(", ")}: they are left out of the plots.`);
  if (without.length === compared.length) return;
  document.getElementById("compare-results").hidden = false;
  document.getElementById("compare-azimuth").addEventListener("change", drawModes);
  document.getElementById("compare-marker").addEventListener("change", drawLaws);
  await drawSweep();
  await drawModes();
  await drawLaws();
  if (differences.length) {
    document.getElementById("diff-section").hidden = false;
    const bSelect = document.getElementById("diff-b");
    bSelect.replaceChildren(...differences.map((d, i) => h("option", { value: String(i) }, d.b_label)));
    bSelect.addEventListener("change", drawDifferences);
    document.getElementById("diff-marker").addEventListener("change", drawDifferences);
    await drawDifferences();
  }
  document.body.dataset.ready = "1";
}

main();
