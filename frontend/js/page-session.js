// `/sessions/{id}`: one session's state and status, and its results: flap modes per azimuth,
// time laws, cyclic deltas, the marked blades compared (track, cone, tip-path plane),
// lead-lag, hub-frame points, counts and CSV downloads. While the
// session is pending or processing the page polls it and redraws as results come in.

import { API, getJSON, getToken, postEmpty, sleep } from "./api.js";
import { breadcrumbs, clearMessage, fmt, fmtCollective, h, mountHeader, pathId, showMessage, stageText, statusBadge } from "./dom.js";
import { drawCyclic, drawLeadlag, drawPoints } from "./figures.js";
import { normCyclic, normLaws, normLeadlag, normModes, normPoints, pm } from "./shapes.js";
import { renderCounts, renderCsvLinks, renderFlapTable, renderQuality } from "./session-tables.js";
import { RotorView } from "./rotor-view.js";
import { LawView, ModesView } from "./session-views.js";
import { TorsionView, hasTorsionStations, normTorsion } from "./session-torsion.js";
import { LiveView } from "./session-live.js";

const POLL_MS = 2000;
const sessionId = pathId();
const enc = encodeURIComponent;

const state = { session: null, campaign: null, results: null, signature: "" };
const modesView = new ModesView();
const lawView = new LawView();
const torsionView = new TorsionView();
const rotorView = new RotorView();
const liveView = new LiveView(sessionId);

function running(session) {
  return session.status === "pending" || session.status === "processing";
}

function hasFits(session) {
  return session.role === "measurement" && (session.status === "succeeded" || session.provisional);
}

function hasTables(session) {
  return session.status === "succeeded" || session.provisional;
}

function renderState(session, campaign) {
  const items = [
    ["Role", session.role],
    ["Rotor speed", `${fmt(session.rotor_speed_rpm, 0)} r/min`],
    ["Collective", fmtCollective(session)],
    ["Cyclic", `${fmt(session.cyclic_deg, 1)} deg`],
    ["Revolutions", session.frames.revolutions],
    ["Frames", `${session.frames.measured} measured of ${session.frames.total}${session.frames.failed ? `, ${session.frames.failed} failed` : ""}`],
    ["Status", statusBadge(session.status)],
  ];
  if (session.streaming) items.push(["Streamed", session.open ? "open: frames still arriving" : "closed"]);
  document.getElementById("session-state").replaceChildren(...items.map(([k, v]) => h("div", {}, h("dt", {}, k), h("dd", {}, v))));
  document.getElementById("session-title").textContent = session.label;
  document.title = `${session.label} \u00b7 Flapscope`;
  breadcrumbs([["Campaigns", "/"], [campaign ? campaign.name : "campaign", `/campaigns/${enc(session.campaign_id)}`], [session.label]]);

  const job = session.job;
  const progress = document.getElementById("session-progress");
  if (job && running(session)) {
    progress.replaceChildren(
      h(
        "div",
        { class: "progress-row" },
        h("span", { class: "label" }, "Processing"),
        h("progress", { id: "job-progress", max: "1", value: String(job.progress), "aria-label": "Processing progress" }),
        h("span", {}, `${stageText(job)} ${fmt(100 * job.progress, 0)} %`),
      ),
    );
  } else {
    progress.replaceChildren();
  }

  const message = document.getElementById("session-message");
  if (session.status === "failed" && job && job.reason_code === "reference_failed") {
    // Reprocessing this session would fail the same way: the cure is the reference's.
    showMessage(
      message,
      "error",
      h("p", {}, h("strong", {}, "Processing failed because of the campaign's reference session."), " The job's error:"),
      h("pre", { id: "job-error" }, job.error || "no error was recorded"),
      h(
        "p",
        {},
        "This session restarts by itself once a new reference session is uploaded to ",
        h("a", { href: `/campaigns/${enc(session.campaign_id)}` }, "its campaign"),
        ", or the failed one is reprocessed or its job retried.",
      ),
    );
  } else if (session.status === "failed") {
    showMessage(
      message,
      "error",
      h("p", {}, h("strong", {}, "Processing failed."), " The job's error:"),
      h("pre", { id: "job-error" }, (job && job.error) || "no error was recorded"),
      h(
        "p",
        {},
        "Fix the cause and upload the session again, or measure it again from its stored images: ",
        h("button", { type: "button", id: "reprocess", onclick: reprocess }, "Reprocess"),
        h("span", { id: "reprocess-state", "aria-live": "polite" }),
      ),
    );
  } else if (running(session) && session.provisional) {
    showMessage(message, "info", "Results so far are provisional: the session is still ", h("strong", {}, session.status), ". The plots update by themselves as frames are measured.");
  } else if (running(session)) {
    const note = job && job.error ? h("p", { id: "job-note" }, job.error) : null;
    showMessage(message, "info", h("p", {}, "No results yet: the session is ", h("strong", {}, session.status), `${job ? ` (${stageText(job)})` : ""}. This page updates by itself when they arrive.`), note);
  } else if (session.role === "reference" && session.status === "succeeded") {
    showMessage(message, "info", "This is the reference session: it defines the hub frame and the zero of flap, so it has no flap modes, time laws or lead-lag. Its points and counts are below.");
  } else {
    clearMessage(message);
  }
}

async function fetchResults(session) {
  const base = `${API}/sessions/${enc(session.id)}`;
  const fits = hasFits(session);
  const tables = hasTables(session);
  // Only a layout with torsion stations has the torsion kind: no request for one without.
  const torsion = fits && hasTorsionStations(state.campaign && state.campaign.spec.markers);
  const [flap, points, summary, modes, laws, leadlag, cyclic, hub, twist, rotor] = await Promise.all([
    getJSON(`${base}/flap`),
    tables ? getJSON(`${base}/points`) : null,
    tables ? getJSON(`${base}/summary`) : null,
    fits ? getJSON(`${base}/modes`) : null,
    fits ? getJSON(`${base}/laws`) : null,
    fits ? getJSON(`${base}/leadlag`) : null,
    session.role === "measurement" && fits
      ? getJSON(`${API}/campaigns/${enc(session.campaign_id)}/cyclic`).catch((err) => ({ error: err.message }))
      : null,
    tables ? getJSON(`${API}/campaigns/${enc(session.campaign_id)}/hub_residuals`).catch(() => null) : null,
    torsion ? getJSON(`${base}/torsion`).catch((err) => ({ error: err.message })) : null,
    // Fitted before the blades were compared: no rotor section (reprocess the session for one).
    fits ? getJSON(`${base}/rotor`).catch(() => null) : null,
  ]);
  return {
    torsion: twist && !twist.error ? normTorsion(twist) : null,
    torsionError: twist && twist.error ? twist.error : null,
    flap,
    points: normPoints(points),
    summary,
    modes: normModes(modes),
    laws: normLaws(laws),
    leadlag: normLeadlag(leadlag),
    cyclic: cyclic && cyclic.error ? [] : normCyclic(cyclic),
    cyclicError: cyclic && cyclic.error ? cyclic.error : null,
    hub,
    rotor,
    fits,
  };
}

function hingeOf(campaign) {
  const rotor = (campaign && campaign.spec.rotor) || {};
  return rotor.tip_radius_mm ? rotor.hinge_offset_mm / rotor.tip_radius_mm : 0;
}

async function renderCyclic(session, entries, error) {
  const message = document.getElementById("cyclic-message");
  if (error) {
    document.getElementById("cyclic-plot").hidden = true;
    document.getElementById("cyclic-table").replaceChildren();
    showMessage(message, "error", `The campaign's cyclic-pitch deltas could not be read: ${error}`);
    return;
  }
  const mine = entries.filter((e) => e.label === session.label || e.base_label === session.label);
  const tableHolder = document.getElementById("cyclic-table");
  if (!mine.length) {
    document.getElementById("cyclic-plot").hidden = true;
    tableHolder.replaceChildren();
    const others = entries.length
      ? h("span", {}, " The campaign's cyclic sessions are on ", h("a", { href: `/campaigns/${enc(session.campaign_id)}` }, "its page"), ".")
      : " This campaign has no cyclic-pitch sessions.";
    showMessage(message, "info", `No cyclic-pitch deltas involve this session (cyclic ${fmt(session.cyclic_deg, 1)} deg).`, others);
    return;
  }
  const where = mine.find((e) => e.r_over_R !== null);
  const notes = [];
  if (where) notes.push(`Flap minus the flap at 0 cyclic (same speed, collective and approach), at r/R = ${fmt(where.r_over_R, 2)} through each session's mode fits.`);
  for (const e of mine.filter((x) => x.failure)) notes.push(`${e.label}: ${e.failure}`);
  showMessage(message, mine.some((e) => e.failure) ? "warn" : "info", notes.join(" "));
  document.getElementById("cyclic-plot").hidden = false;
  await drawCyclic("cyclic-plot", mine, session.cyclic_deg !== 0 ? session.label : null);
  const verdict = (f) => (f.significant === null ? "unknown" : f.significant ? "above the noise" : "within the noise");
  const rows = mine.map((e) => [
    e.label,
    e.base_label ?? "\u2013",
    fmt(e.cyclic_deg, 1),
    e.fit ? pm(e.fit.amplitude_mm, e.fit.amplitude_u95_mm) : "\u2013",
    e.fit ? pm(e.fit.phase_deg, e.fit.phase_u95_deg, 1) : "\u2013",
    e.fit ? pm(e.fit.offset_mm, e.fit.offset_u95_mm) : "\u2013",
    e.fit ? fmt(e.fit.rms_mm, 3) : "\u2013",
    e.fit ? verdict(e.fit) : "\u2013",
  ]);
  const head = ["Session", "Base (0 cyclic)", "Cyclic (deg)", "Amplitude d0 (mm \u00b1 U95)", "Phase d2 (deg \u00b1 U95)", "Offset d3 (mm \u00b1 U95)", "Fit RMS (mm)", "d0"];
  tableHolder.replaceChildren(
    h(
      "table",
      { class: "data" },
      h("caption", {}, "Sine fit d0 sin(\u03c8 + d2) + d3 of the deltas"),
      h("thead", {}, h("tr", {}, head.map((t, i) => h("th", { scope: "col", class: i > 1 ? "num" : null }, t)))),
      h("tbody", {}, rows.map((r) => h("tr", {}, r.map((c, i) => h("td", { class: i > 1 ? "num" : null }, c))))),
    ),
  );
}

async function renderTorsion(results) {
  const section = document.getElementById("torsion-section");
  const message = document.getElementById("torsion-message");
  section.hidden = !results.torsion && !results.torsionError;
  if (results.torsionError) {
    showMessage(message, "error", `The session's torsion could not be read: ${results.torsionError}`);
    return;
  }
  if (!results.torsion) return;
  clearMessage(message);
  await torsionView.render(results.torsion);
}

async function renderResults() {
  const { session, campaign, results } = state;
  const container = document.getElementById("results");
  if (!results || (!results.flap.length && !results.points.length)) {
    container.hidden = true;
    return;
  }
  container.hidden = false;
  const measurement = session.role === "measurement" && results.fits;
  for (const id of ["modes-section", "law-section", "cyclic-section", "leadlag-section"]) document.getElementById(id).hidden = !measurement;
  if (!measurement) {
    document.getElementById("torsion-section").hidden = true;
    document.getElementById("rotor-section").hidden = true;
  }
  const hinge = hingeOf(campaign);
  if (measurement) {
    await modesView.render({ rows: results.flap, modes: results.modes, hinge, provisional: session.provisional });
    await lawView.render({ rows: results.flap, laws: results.laws, modes: results.modes, azimuthsPerRev: session.azimuths_per_rev, azimuth0: (campaign && campaign.spec.azimuth0_deg) || 0 });
    await renderCyclic(session, results.cyclic, results.cyclicError);
    await renderTorsion(results);
    await rotorView.render({ rotor: results.rotor, campaign });
    const llMessage = document.getElementById("leadlag-message");
    if (results.leadlag.length) {
      clearMessage(llMessage);
      await drawLeadlag("leadlag-plot", results.leadlag);
    } else {
      showMessage(llMessage, "info", "No lead-lag in this result.");
    }
  }
  const pMessage = document.getElementById("points-message");
  if (results.points.length) {
    clearMessage(pMessage);
    await drawPoints("points-plot", results.points, session.azimuths_per_rev);
  } else {
    showMessage(pMessage, "info", "No marker points in this result.");
  }
  renderQuality(document.getElementById("quality-card"), {
    calibration: campaign ? campaign.calibration : null,
    hub: results.hub,
    summary: results.summary,
    points: results.points,
  });
  renderCounts(document.getElementById("counts-table"), session, results);
  renderCsvLinks(document.getElementById("csv-links"), session, results);
  renderFlapTable(document.getElementById("flap-table"), results.flap);
}

// Results change when the status or the job's stage does and, for a stream, each time a
// revolution is fitted provisionally: then the (small) summary changes, so it is part of
// the signature while results are provisional; a measured frame alone changes nothing.
async function signature(session) {
  const job = session.job || {};
  const parts = [session.status, session.provisional, job.id, job.status, job.stage];
  if (session.provisional && running(session)) {
    parts.push(JSON.stringify(await getJSON(`${API}/sessions/${enc(session.id)}/summary`)));
  }
  return parts.join("|");
}

async function update() {
  const session = await getJSON(`${API}/sessions/${enc(sessionId)}`);
  if (!state.campaign) {
    try {
      state.campaign = await getJSON(`${API}/campaigns/${enc(session.campaign_id)}`);
    } catch {
      state.campaign = null;
    }
  }
  state.session = session;
  renderState(session, state.campaign);
  if (session.streaming && session.role === "measurement") liveView.follow();
  const sig = await signature(session);
  if (sig !== state.signature) {
    state.signature = sig;
    state.results = await fetchResults(session);
    await renderResults();
  }
  document.body.dataset.sessionStatus = session.status;
  document.body.dataset.jobId = (session.job && session.job.id) || "";
  return session;
}

async function reprocess() {
  const state = document.getElementById("reprocess-state");
  if (!getToken()) {
    state.textContent = " Reprocessing needs an API token: paste one into the API token field at the top of the page.";
    return;
  }
  try {
    await postEmpty(`${API}/sessions/${enc(sessionId)}/reprocess`);
  } catch (err) {
    state.textContent = ` Refused: ${err.message}`;
    return;
  }
  follow();
}

/** Poll the session while it is pending or processing, redrawing as results arrive. */
async function follow() {
  for (;;) {
    let session;
    try {
      session = await update();
    } catch (err) {
      showMessage(document.getElementById("session-message"), "error", `This session could not be read: ${err.message}`);
      document.body.dataset.sessionStatus = "error";
      return;
    }
    if (!running(session)) return;
    await sleep(POLL_MS);
  }
}

function main() {
  mountHeader("");
  modesView.bind();
  lawView.bind();
  torsionView.bind();
  rotorView.bind();
  follow();
}

main();
