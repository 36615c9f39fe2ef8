// The live view of a streamed session: polls GET /sessions/{id}/live (with its ETag and the
// `since` cursor, so that a poll with nothing new is a 304 and a new fit brings only itself),
// and draws each revolution fitted alone: tip flap against azimuth for the last revolutions,
// and the cone and tip-path-plane tilt per revolution.

import { API, getToken, sleep } from "./api.js";
import { fmt } from "./dom.js";
import { COLOURS, axis, draw } from "./plots.js";

const LIVE_POLL_MS = 500;
const SHOWN = 6; // revolutions drawn in the tip-flap plot
const KEPT = 200; // revolutions kept for the cone and tilt plots

export class LiveView {
  constructor(sessionId) {
    this.sessionId = sessionId;
    this.tag = "";
    this.cursor = 0;
    this.revolutions = new Map();
    this.running = false;
    this.last = null;
  }

  /** One poll: true when something new was drawn. */
  async poll() {
    const headers = { Accept: "application/json" };
    const token = getToken();
    if (token) headers.Authorization = `Bearer ${token}`;
    if (this.tag) headers["If-None-Match"] = this.tag;
    const url = `${API}/sessions/${encodeURIComponent(this.sessionId)}/live?since=${this.cursor}`;
    const response = await fetch(url, { headers });
    if (response.status === 304) return false;
    if (!response.ok) throw new Error(`${response.status} ${response.statusText}`);
    this.tag = response.headers.get("ETag") || "";
    const view = await response.json();
    this.cursor = view.cursor;
    this.last = view;
    for (const rev of view.revolutions) this.revolutions.set(rev.revolution, rev);
    const keys = [...this.revolutions.keys()].sort((a, b) => a - b);
    for (const k of keys.slice(0, Math.max(0, keys.length - KEPT))) this.revolutions.delete(k);
    await this.render(view);
    return true;
  }

  async render(view) {
    const revs = [...this.revolutions.values()].sort((a, b) => a.revolution - b.revolution);
    const fitted = revs.filter((r) => !r.error);
    const status = document.getElementById("live-status");
    const newest = revs[revs.length - 1];
    let text = view.waiting || "";
    if (newest) {
      text = newest.error
        ? `Revolution ${newest.revolution} could not be fitted: ${newest.error}`
        : `Revolution ${newest.revolution}: cone ${fmt(newest.cone_deg, 3)} deg, tilt ${fmt(newest.tilt_deg, 3)} deg towards ${fmt(newest.tilt_azimuth_deg, 0)} deg; fitted ${fmt(newest.fit_latency_s, 2)} s after its last pair`;
    } else if (!text) {
      text = view.open ? "Waiting for a complete revolution." : "No revolution was fitted live.";
    }
    status.textContent = `${text}${view.open ? "" : " (the stream is closed)"}`;
    document.getElementById("live-section").dataset.revolutions = String(fitted.length);

    const shown = fitted.slice(-SHOWN);
    const tip = shown.map((r, i) => {
      // The first marked blade, at its own azimuths (each blade is in the cone and tilt plot).
      const blade = Math.min(...r.azimuths.map((a) => a.blade));
      const az = r.azimuths.filter((a) => a.blade === blade).sort((a, b) => a.psi_deg - b.psi_deg);
      const newestTrace = i === shown.length - 1;
      return {
        x: az.map((a) => ((a.psi_deg % 360) + 360) % 360),
        y: az.map((a) => a.tip_flap_mm),
        mode: "lines+markers",
        name: `revolution ${r.revolution}`,
        meta: `revolution ${r.revolution}`,
        line: { color: COLOURS[r.revolution % COLOURS.length], width: newestTrace ? 3 : 1.5 },
        opacity: newestTrace ? 1 : 0.55,
        hovertemplate: "azimuth %{x:.1f} deg<br>tip flap %{y:.2f} mm<extra>" + `revolution ${r.revolution}</extra>`,
      };
    });
    await draw("live-tip-plot", tip, {
      xaxis: axis("Azimuth (deg)", { range: [0, 360], dtick: 45 }),
      yaxis: axis("Tip flap (mm)"),
    }, "Tip flap, the last revolutions");

    const x = fitted.map((r) => r.revolution);
    await draw("live-tpp-plot", [
      { x, y: fitted.map((r) => r.cone_deg), mode: "lines+markers", name: "cone", meta: "cone", line: { color: COLOURS[0] } },
      { x, y: fitted.map((r) => r.tilt_1c_deg), mode: "lines+markers", name: "tilt 1c", line: { color: COLOURS[1] } },
      { x, y: fitted.map((r) => r.tilt_1s_deg), mode: "lines+markers", name: "tilt 1s", line: { color: COLOURS[2] } },
    ], {
      xaxis: axis("Revolution", { dtick: Math.max(1, Math.ceil(x.length / 10)) }),
      yaxis: axis("Angle (deg)"),
    }, "Cone and tip-path-plane tilt per revolution");
  }

  /** Poll while the session streams; once more after it closes, then stop. */
  async follow() {
    if (this.running) return;
    this.running = true;
    document.getElementById("live-section").hidden = false;
    try {
      for (;;) {
        try {
          await this.poll();
        } catch (err) {
          document.getElementById("live-status").textContent = `The live view could not be read: ${err.message}`;
        }
        if (this.last && !this.last.open) break;
        await sleep(LIVE_POLL_MS);
      }
    } finally {
      this.running = false;
    }
  }
}
