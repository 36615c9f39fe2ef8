// The session page's rotor section: every marked blade compared (rotor.json): a table a blade
// with each value's U95, the tip-path plane, the track split round the disk against the
// campaign's tolerance (campaign.json track.tolerance_mm, or the one set here for the
// campaign, kept in this browser), each blade's flap at the station, the plane in 3D.

import { clearMessage, fmt, h, showMessage, table } from "./dom.js";
import { drawTips, drawTpp, drawTrack } from "./rotor-figures.js";

const key = (campaignId) => `flapscope.track-tolerance.${campaignId}`;

/** The split tolerance (mm) of a campaign: set in this browser, else campaign.json's, else null. */
export function toleranceOf(campaign) {
  try {
    const saved = window.localStorage.getItem(key(campaign.id));
    if (saved !== null && saved !== "") return Number(saved);
  } catch {
    // no storage: campaign.json's
  }
  const track = (campaign.spec && campaign.spec.track) || {};
  return track.tolerance_mm ?? null;
}

function saveTolerance(campaignId, value) {
  try {
    if (value === null) window.localStorage.removeItem(key(campaignId));
    else window.localStorage.setItem(key(campaignId), String(value));
  } catch {
    // storage refused: the value lasts for this page
  }
}

const pm = (v, u, d) => (v === null || v === undefined ? "\u2013" : u === null || u === undefined ? fmt(v, d) : `${fmt(v, d)} \u00b1 ${fmt(u, d)}`);

export class RotorView {
  constructor() {
    this.data = null;
  }

  bind() {
    this.input = document.getElementById("tolerance-input");
    const apply = () => {
      if (!this.data) return;
      const text = this.input.value.trim();
      const v = Number.parseFloat(text);
      const note = document.getElementById("tolerance-note");
      if (text === "") {
        saveTolerance(this.data.campaign.id, null);
        note.textContent = "Cleared: the campaign's own tolerance (campaign.json track.tolerance_mm), if any.";
      } else if (!Number.isFinite(v) || v <= 0) {
        note.textContent = "A tolerance is a length in mm greater than 0.";
        return;
      } else {
        saveTolerance(this.data.campaign.id, v);
        note.textContent = `Set to ${fmt(v, 2)} mm for every session of this campaign (in this browser).`;
      }
      this.draw();
    };
    document.getElementById("tolerance-apply").addEventListener("click", apply);
    this.input.addEventListener("keydown", (ev) => {
      if (ev.key === "Enter") {
        ev.preventDefault();
        apply();
      }
    });
  }

  async render({ rotor, campaign }) {
    const section = document.getElementById("rotor-section");
    const message = document.getElementById("rotor-message");
    if (!rotor || !campaign) {
      section.hidden = true;
      return;
    }
    section.hidden = false;
    this.data = { rotor, campaign };
    if (rotor.blades.length < 2) showMessage(message, "info", "One blade is marked: its cone and flap angles are below; there is no other blade to compare it with.");
    else clearMessage(message);
    const t = rotor.tip_path_plane;
    document.getElementById("tpp-line").textContent =
      `Tip-path plane: cone ${pm(t.cone_deg, t.cone_u95_deg, 3)} deg, tilt 1c ${pm(t.tilt_1c_deg, t.tilt_1c_u95_deg, 3)} deg, ` +
      `1s ${pm(t.tilt_1s_deg, t.tilt_1s_u95_deg, 3)} deg (${fmt(t.tilt_deg, 3)} deg, highest at \u03c8 = ${fmt(t.tilt_azimuth_deg, 1)} deg); U95 over ${rotor.u95.revolutions} revolutions.`;
    const against = rotor.reference === "mean" ? "the blades' mean" : `blade ${rotor.reference}`;
    document.getElementById("rotor-table").replaceChildren(
      table(
        [
          { key: "blade", label: "Blade", numeric: true },
          { key: "cone_deg", label: "cone \u03b20 \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.cone_u95_deg, 3) },
          { key: "beta_1c_deg", label: "\u03b21c \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.beta_1c_u95_deg, 3) },
          { key: "beta_1s_deg", label: "\u03b21s \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.beta_1s_u95_deg, 3) },
          { key: "split_mm", label: `split \u00b1 U95 (mm, against ${against})`, numeric: true, format: (v, r) => pm(v, r.split_u95_mm, 2) },
          { key: "within_noise", label: "within the noise", format: (v) => (v === null ? "\u2013" : v ? "yes" : "no") },
          { key: "lag_split_deg", label: "lag split \u00b1 U95 (deg)", numeric: true, format: (v, r) => pm(v, r.lag_split_u95_deg, 3) },
          { key: "split_angle_paper_deg", label: "split angle, the paper's eq. 19 (deg)", numeric: true, format: (v) => fmt(v, 4) },
        ],
        rotor.blades,
        { caption: `At the station r = ${fmt(rotor.station_r_mm, 0)} mm (r/R ${fmt(rotor.station_r_over_R, 2)}); \u03b2(\u03c8) = atan2(h, r - e) = \u03b20 + \u03b21c cos \u03c8 + \u03b21s sin \u03c8 + ...` },
      ),
    );
    document.getElementById("rotor-table").querySelector("table").id = "rotor-blades";
    document.getElementById("rotor-note").textContent =
      "Each blade is compared where it is itself: at a disk azimuth \u03c8 a blade's value is its own there (read from its own azimuths' series when it is between triggers). U95: type A, each value computed again revolution by revolution (Student t).";
    await this.draw();
  }

  async draw() {
    if (!this.data) return;
    const { rotor, campaign } = this.data;
    const tol = toleranceOf(campaign);
    if (document.activeElement !== this.input) this.input.value = tol === null ? "" : String(tol);
    await drawTrack("track-plot", rotor.track, { tolerance: tol, reference: rotor.reference });
    await drawTips("tip-plot", rotor.track, rotor.station_r_mm);
    await drawTpp("tpp-plot", rotor, (campaign.spec.rotor || {}).rotation);
  }
}
