// `/campaigns/{id}`: the campaign's rotor and calibration, its sessions as a table of states
// (live while any is processing), uploads with progress, its cyclic-pitch deltas and its
// tip-path planes against collective and cyclic.

import { API, getJSON, sleep } from "./api.js";
import { breadcrumbs, csvLink, fmt, fmtCollective, h, mountHeader, pathId, showMessage, stageText, statusBadge, table } from "./dom.js";
import { drawCyclic } from "./figures.js";
import { drawTppCollective, drawTppCyclic } from "./rotor-figures.js";
import { normCyclic } from "./shapes.js";
import { followJobs, mountUpload } from "./upload.js";

const POLL_MS = 2000;
const campaignId = pathId();
const selected = new Set();
let polling = false;
let lastCyclic = "";
let lastTpp = "";

function busy(campaign) {
  return campaign.calibration.status === "pending" || campaign.sessions.some((s) => s.status === "pending" || s.status === "processing");
}

function renderInfo(campaign) {
  const rotor = campaign.spec.rotor || {};
  const cal = campaign.calibration;
  const items = [
    ["Tip radius R", `${fmt(rotor.tip_radius_mm, 0)} mm`],
    ["Hinge offset", `${fmt(rotor.hinge_offset_mm, 0)} mm (r/R ${fmt(rotor.hinge_offset_mm / rotor.tip_radius_mm, 3)})`],
    ["Blades", rotor.blade_count],
    ["Markers", (campaign.spec.markers || []).length],
    ["Azimuths a revolution", campaign.spec.azimuths_per_rev],
    ["Calibration", h("span", {}, `${cal.kind === "images" ? "from images" : "solved"} `, statusBadge(cal.status))],
    ["Reprojection RMS", cal.rms_px === null ? "\u2013" : `${fmt(cal.rms_px, 3)} px`],
    ["Image size", `${cal.image_size[0]} \u00d7 ${cal.image_size[1]} px`],
  ];
  const dl = h("dl", { class: "state-line" }, items.map(([k, v]) => h("div", {}, h("dt", {}, k), h("dd", {}, v))));
  const parts = [dl];
  if (cal.error) parts.push(h("div", { class: "message message-error", role: "alert" }, h("p", {}, "The calibration failed:"), h("pre", {}, cal.error)));
  if (cal.doctor) parts.push(renderCheck(cal.doctor));
  document.getElementById("campaign-info").replaceChildren(...parts);
}

// The rig check made when the scene was measured from the reference's first frames
// (flapscope doctor): the rig's geometry, the scene, the resolution at the rotor, findings.
function renderCheck(d) {
  const lines = [];
  const g = d.geometry;
  if (g) {
    const cross = g.crossing_mm === null ? "parallel" : g.crossing_mm > 0 ? `cross at ${fmt(g.crossing_mm, 0)} mm` : "diverge";
    lines.push(`Baseline ${fmt(g.baseline_mm, 1)} mm (${g.baseline_axis}, right camera towards ${g.right_side}); optical axes ${fmt(g.axes_angle_deg, 2)} deg apart, ${cross}`);
  }
  const s = d.scene;
  if (s) lines.push(`Markers ${fmt(s.marker_px[0], 1)}–${fmt(s.marker_px[1], 1)} px across, depths ${fmt(s.near_mm, 0)}–${fmt(s.far_mm, 0)} mm (${s.source})`);
  const r = d.resolution || {};
  if (r.depth_mm) lines.push(`At the rotor (${fmt(r.depth_mm, 0)} mm): ${fmt(r.depth_per_px_mm, 2)} mm of depth per px of disparity; one frame's point to ${fmt(r.depth_sigma_mm, 2)} mm in depth`);
  const frames = d.frames || [];
  if (frames.length) {
    const ok = frames.filter((f) => !f.error);
    lines.push(`${ok.length} of ${frames.length} probed reference frames give points` + (ok.length ? `, ${ok.map((f) => f.pairs).join(", ")} marker pairs` : ""));
  }
  const findings = (d.findings || []).map((f) => h("li", { class: `finding finding-${f.severity}` }, h("strong", {}, `${f.severity}: `), f.what));
  const kind = d.ok ? (findings.length ? "message-warn" : "message-info") : "message-error";
  return h(
    "section",
    { class: `message ${kind} rig-check`, "aria-label": "Rig check" },
    h("p", {}, h("strong", {}, d.ok ? "Rig check" : "Rig check: this campaign will not work as it is")),
    ...lines.map((l) => h("p", {}, l)),
    findings.length ? h("ul", {}, ...findings) : h("p", {}, "No problems found."),
  );
}

// A job's error (why it failed, or what a waiting job is missing): its first clause, or its
// first 90 characters to a word's end, shown; the whole text, with what to do, one click away.
function jobNote(error) {
  const head = error.split("; ")[0];
  const summary = head.length <= 90 ? head : `${error.slice(0, 90).replace(/\s+\S*$/, "")}\u2026`;
  if (summary === error) return h("span", { class: "figure-note job-error" }, error);
  return h("details", { class: "figure-note job-error" }, h("summary", {}, summary), h("p", {}, error));
}

function progressCell(session) {
  const job = session.job;
  if (!job) return "\u2013";
  if (job.status === "failed") return job.error ? jobNote(job.error) : h("span", { class: "figure-note" }, "failed");
  if (job.status === "succeeded") return h("span", { class: "figure-note" }, "done");
  const bar = h("span", {}, h("progress", { max: "1", value: String(job.progress), "aria-label": `Progress of ${session.label}` }), ` ${stageText(job)} ${fmt(100 * job.progress, 0)} %`);
  return job.error ? h("div", {}, bar, jobNote(job.error)) : bar;
}

function updateCompareButton() {
  const button = document.getElementById("compare-selected");
  button.disabled = selected.size === 0;
  document.getElementById("compare-hint").textContent = selected.size ? `${selected.size} selected` : "none selected";
}

function renderSessions(campaign) {
  const sessions = campaign.sessions;
  const holder = document.getElementById("sessions-table");
  if (!sessions.length) {
    holder.replaceChildren(h("div", { class: "message message-info", role: "status" }, "No session yet: upload a session bundle below."));
    return;
  }
  const check = (s) =>
    h("input", {
      type: "checkbox",
      "aria-label": `Select ${s.label} for comparison`,
      checked: selected.has(s.id),
      onchange: (ev) => {
        if (ev.target.checked) selected.add(s.id);
        else selected.delete(s.id);
        updateCompareButton();
      },
    });
  holder.replaceChildren(
    table(
      [
        { key: "id", label: "Compare", format: (_v, s) => check(s) },
        { key: "label", label: "Session", format: (v, s) => h("a", { href: `/sessions/${encodeURIComponent(s.id)}` }, v) },
        { key: "role", label: "Role" },
        { key: "rotor_speed_rpm", label: "Rotor speed (r/min)", numeric: true, format: (v) => fmt(v, 0) },
        { key: "collective_deg", label: "Collective (deg, approach)", numeric: true, format: (_v, s) => fmtCollective(s) },
        { key: "cyclic_deg", label: "Cyclic (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "frames", label: "Revolutions", numeric: true, format: (f) => f.revolutions },
        { key: "frames", label: "Frames measured", numeric: true, format: (f) => `${f.measured} / ${f.total}${f.failed ? ` (${f.failed} failed)` : ""}` },
        { key: "status", label: "Status", format: (v) => statusBadge(v) },
        { key: "job", label: "Progress", format: (_v, s) => progressCell(s) },
      ],
      sessions,
      { caption: `${sessions.length} session${sessions.length === 1 ? "" : "s"}`, className: "data sessions" },
    ),
  );
}

async function renderCyclic(campaign) {
  let raw;
  try {
    raw = await getJSON(`${API}/campaigns/${encodeURIComponent(campaignId)}/cyclic`);
  } catch {
    return;
  }
  const key = JSON.stringify(raw);
  if (key === lastCyclic) return;
  lastCyclic = key;
  const section = document.getElementById("cyclic-section");
  const entries = normCyclic(raw);
  if (!entries.length) {
    section.hidden = true;
    return;
  }
  section.hidden = false;
  if (!section.querySelector(".csv-links")) {
    const base = `${API}/campaigns/${encodeURIComponent(campaignId)}`;
    const links = [
      ["cyclic.csv", "cyclic.csv: the deltas per azimuth with the fit"],
      ["cyclic_fits.csv", "cyclic_fits.csv: the fit of each cyclic session"],
      ["cyclic_marker_fits.csv", "cyclic_marker_fits.csv: the fit per marker"],
      ["cyclic_marker_deltas.csv", "cyclic_marker_deltas.csv: the deltas per marker"],
    ];
    section.append(h("ul", { class: "csv-links" }, links.map(([file, label]) => h("li", {}, csvLink(`${base}/${file}`, label)))));
  }
  await drawCyclic("cyclic-campaign-plot", entries, null);
  const where = entries.find((e) => e.r_over_R !== null);
  const notes = entries.filter((e) => e.failure).map((e) => `${e.label}: ${e.failure}`);
  let note = section.querySelector(".figure-note");
  if (!note) {
    note = h("p", { class: "figure-note" });
    section.querySelector(".plot").after(note);
  }
  note.textContent = [where ? `Flap minus the flap at 0 cyclic, at r/R = ${fmt(where.r_over_R, 2)}, with the sine fit d0 sin(\u03c8 + d2) + d3.` : "", ...notes].join(" ");
}

// The tip-path plane of every measurement session: against collective and against cyclic,
// and the cyclic sessions' deltas of it (tpp.json).
async function renderTpp() {
  let raw;
  try {
    raw = await getJSON(`${API}/campaigns/${encodeURIComponent(campaignId)}/tpp`);
  } catch {
    return;
  }
  const key = JSON.stringify(raw);
  if (key === lastTpp) return;
  lastTpp = key;
  const section = document.getElementById("tpp-section");
  const rows = raw.sessions || [];
  if (!rows.length) {
    section.hidden = true;
    return;
  }
  section.hidden = false;
  await drawTppCollective("tpp-collective-plot", rows);
  await drawTppCyclic("tpp-cyclic-plot", rows);
  const pm = (v, u) => (v === null ? "\u2013" : u === null ? fmt(v, 3) : `${fmt(v, 3)} \u00b1 ${fmt(u, 3)}`);
  const holder = document.getElementById("tpp-table");
  holder.replaceChildren(
    table(
      [
        { key: "label", label: "Session" },
        { key: "collective_deg", label: "Collective (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "cyclic_deg", label: "Cyclic (deg)", numeric: true, format: (v) => fmt(v, 1) },
        { key: "cone_deg", label: "cone \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.cone_u95_deg) },
        { key: "tilt_1c_deg", label: "tilt 1c \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.tilt_1c_u95_deg) },
        { key: "tilt_1s_deg", label: "tilt 1s \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.tilt_1s_u95_deg) },
        { key: "split_max_mm", label: "largest split (mm)", numeric: true, format: (v) => fmt(v, 2) },
        { key: "delta_tilt_deg", label: "\u0394 tilt from base (deg)", numeric: true, format: (v) => fmt(v, 3) },
        { key: "delta_per_cyclic", label: "\u0394 tilt per deg of cyclic", numeric: true, format: (v) => fmt(v, 3) },
        { key: "base_label", label: "base (0 cyclic)", format: (v, r) => v ?? r.reason ?? "\u2013" },
      ],
      rows,
      { caption: "One row a measurement session (tpp.csv)" },
    ),
  );
  holder.querySelector("table").id = "tpp-rows";
  if (!section.querySelector(".csv-links")) {
    const href = `${API}/campaigns/${encodeURIComponent(campaignId)}/tpp.csv`;
    section.append(h("ul", { class: "csv-links" }, h("li", {}, csvLink(href, "tpp.csv: the tip-path plane of every session"))));
  }
}

function renderDownloads() {
  const list = document.getElementById("campaign-downloads");
  if (list.children.length) return;
  const base = `${API}/campaigns/${encodeURIComponent(campaignId)}`;
  const links = [
    [`${base}/export.zip`, "Download all (zip): every CSV of every session and of the campaign"],
    [`${base}/sessions.csv`, "sessions.csv: one row per session, what its frames gave"],
    [`${base}/hub_residuals.csv`, "hub_residuals.csv: the reference's markers about the shaft axis"],
  ];
  list.replaceChildren(...links.map(([href, label]) => h("li", {}, csvLink(href, label))));
  list.querySelector("a").id = "campaign-export";
}

async function refresh() {
  const message = document.getElementById("campaign-message");
  let campaign;
  try {
    campaign = await getJSON(`${API}/campaigns/${encodeURIComponent(campaignId)}`);
  } catch (err) {
    showMessage(message, "error", `This campaign could not be read: ${err.message}`);
    return null;
  }
  message.hidden = true;
  document.title = `${campaign.name} \u00b7 Flapscope`;
  document.getElementById("campaign-title").textContent = campaign.name;
  breadcrumbs([["Campaigns", "/"], [campaign.name]]);
  renderInfo(campaign);
  renderSessions(campaign);
  renderDownloads();
  await renderCyclic(campaign);
  await renderTpp();
  return campaign;
}

async function poll() {
  if (polling) return;
  polling = true;
  try {
    for (;;) {
      const campaign = await refresh();
      document.body.dataset.ready = "1";
      if (!campaign || !busy(campaign)) break;
      await sleep(POLL_MS);
    }
  } finally {
    polling = false;
  }
}

mountHeader("campaigns");
document.getElementById("compare-selected").addEventListener("click", () => {
  window.location.href = `/compare?sessions=${[...selected].map(encodeURIComponent).join(",")}`;
});
mountUpload(document.getElementById("upload"), {
  campaignId,
  onUploaded: ({ kind, created }) => {
    const jobs = document.getElementById("jobs");
    if (kind === "campaign") {
      jobs.append(h("p", {}, "New campaign ", h("a", { href: `/campaigns/${encodeURIComponent(created.id)}` }, created.name), " uploaded."));
      followJobs(jobs, created.sessions.filter((s) => s.job_id).map((s) => ({ id: s.job_id, label: s.label })));
      return;
    }
    poll();
    if (created.job_id) followJobs(jobs, [{ id: created.job_id, label: created.label }], { onChange: () => poll() });
  },
});
poll();
