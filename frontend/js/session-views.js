// The session page's two interactive figures: the flap mode per azimuth (one azimuth, chosen
// with a select, previous/next buttons or the arrow keys; or the map of flap over azimuth and
// r/R with flap at chosen stations against azimuth) and the time law at a marker or at an r/R
// (with the spectrum and its noise floor, and the paper's fit on request). Every value is
// shown with its expanded uncertainty U95.

import { fmt, h, table } from "./dom.js";
import { drawLaw, drawModeMap, drawModeOne, drawSpectrum, drawStations } from "./figures.js";
import { bandAt, pm, polyval } from "./shapes.js";

function azimuthsOf(rows) {
  const seen = new Map();
  for (const r of rows) if (!seen.has(r.azimuth_index)) seen.set(r.azimuth_index, r.azimuth_deg);
  return [...seen.entries()].map(([index, deg]) => ({ index, deg })).sort((a, b) => a.index - b.index);
}

function markersOf(rows) {
  const seen = new Map();
  for (const r of rows) {
    const m = seen.get(r.marker_id) || { id: r.marker_id, sum: 0, n: 0 };
    m.sum += r.r_over_R;
    m.n += 1;
    seen.set(r.marker_id, m);
  }
  return [...seen.values()].map((m) => ({ id: m.id, r_over_R: m.sum / m.n })).sort((a, b) => a.r_over_R - b.r_over_R);
}

function fillSelect(select, options, current) {
  const wanted = options.map((o) => `${o.value}:${o.label}`).join("|");
  if (select.dataset.options !== wanted) {
    select.replaceChildren(...options.map((o) => h("option", { value: String(o.value) }, o.label)));
    select.dataset.options = wanted;
  }
  select.value = String(current);
}

/** Stations (r/R) from text such as "0.3, 0.5, 0.7": the valid numbers in (0, 1.2], in order. */
export function parseStations(text) {
  const out = [];
  for (const part of String(text).split(/[,\s;]+/)) {
    const v = Number.parseFloat(part);
    if (Number.isFinite(v) && v > 0 && v <= 1.2 && !out.includes(v)) out.push(v);
  }
  return out;
}

export class ModesView {
  constructor() {
    this.data = null;
    this.view = "one";
    this.azimuth = null;
    this.stations = null;
  }

  bind() {
    this.stationsInput = document.getElementById("stations-input");
    const applyStations = () => {
      const s = parseStations(this.stationsInput.value);
      if (s.length) {
        this.stations = s;
        this.draw();
      }
    };
    document.getElementById("stations-apply").addEventListener("click", applyStations);
    this.stationsInput.addEventListener("keydown", (ev) => {
      if (ev.key === "Enter") {
        ev.preventDefault();
        applyStations();
      }
    });
    this.select = document.getElementById("azimuth-select");
    this.prev = document.getElementById("azimuth-prev");
    this.next = document.getElementById("azimuth-next");
    this.select.addEventListener("change", () => {
      this.azimuth = Number(this.select.value);
      this.draw();
    });
    this.prev.addEventListener("click", () => this.step(-1));
    this.next.addEventListener("click", () => this.step(1));
    for (const radio of document.querySelectorAll('input[name="modes-view"]')) {
      radio.addEventListener("change", () => {
        this.view = radio.value;
        this.draw();
      });
    }
    const plot = document.getElementById("modes-plot");
    plot.tabIndex = 0;
    plot.addEventListener("keydown", (ev) => {
      if (ev.key === "ArrowRight" || ev.key === "ArrowLeft") {
        ev.preventDefault();
        this.step(ev.key === "ArrowRight" ? 1 : -1);
      }
    });
  }

  step(delta) {
    if (!this.data) return;
    const az = this.data.azimuths;
    const i = az.findIndex((a) => a.index === this.azimuth);
    this.azimuth = az[(i + delta + az.length) % az.length].index;
    if (this.view !== "one") {
      this.view = "one";
      document.querySelector('input[name="modes-view"][value="one"]').checked = true;
    }
    this.draw();
  }

  async render({ rows, modes, hinge, provisional }) {
    const azimuths = azimuthsOf(rows);
    this.data = { rows, modes, hinge, provisional, azimuths };
    if (!azimuths.length) return;
    if (this.azimuth === null || !azimuths.some((a) => a.index === this.azimuth)) this.azimuth = azimuths[0].index;
    if (this.stations === null) {
      this.stations = modes.stations.length ? modes.stations : [0.3, 0.5, 0.7, 0.9];
      this.stationsInput.value = this.stations.join(", ");
    }
    document.getElementById("modes-table").replaceChildren(this.fitTable());
    await this.draw();
  }

  /** Per azimuth: the fit's RMS, the flap at the stations \u00b1 U95, then the coefficients \u00b1 U95. */
  fitTable() {
    const { modes, azimuths } = this.data;
    const stations = this.stations;
    const order = Math.max(0, ...modes.fits.map((f) => f.coefficients.length - 1));
    const rows = azimuths.map((a) => {
      const fit = modes.fits.find((f) => f.azimuth_index === a.index);
      const failure = modes.failures.find((f) => f.azimuth_index === a.index);
      const row = { azimuth_deg: a.deg, rms_mm: fit ? fit.rms_mm : null, dof: fit ? fit.dof : null, note: failure ? failure.reason : fit ? "" : "no fit" };
      stations.forEach((x, j) => {
        row[`s${j}`] = fit ? pm(polyval(fit.coefficients, x), bandAt(fit, x)) : null;
      });
      for (let k = 0; k <= order; k += 1) row[`a${k}`] = fit ? pm(fit.coefficients[k], fit.coef_u95 ? fit.coef_u95[k] : null) : null;
      return row;
    });
    const cols = [
      { key: "azimuth_deg", label: "\u03c8 (deg)", numeric: true, format: (v) => fmt(v, 1) },
      { key: "rms_mm", label: "fit RMS (mm)", numeric: true, format: (v) => fmt(v, 3) },
      { key: "dof", label: "dof", numeric: true },
    ];
    stations.forEach((x, j) => cols.push({ key: `s${j}`, label: `flap at r/R ${x} (mm \u00b1 U95)`, numeric: true, format: (v) => v ?? "\u2013" }));
    for (let k = 0; k <= order; k += 1) cols.push({ key: `a${k}`, label: `a${k} (mm \u00b1 U95)`, numeric: true, format: (v) => v ?? "\u2013" });
    cols.push({ key: "note", label: "note" });
    const t = table(cols, rows, { caption: "h(r/R) = \u03a3 a_k (r/R)^k, through flap 0 at the hinge: the flap at the stations, then the coefficients, each \u00b1 its U95" });
    t.id = "modes-fit-table";
    return t;
  }

  async draw() {
    if (!this.data || !this.data.azimuths.length) return;
    const { rows, modes, hinge, provisional, azimuths } = this.data;
    fillSelect(
      this.select,
      azimuths.map((a) => ({ value: a.index, label: `\u03c8 = ${a.deg.toFixed(1)} deg (index ${a.index})` })),
      this.azimuth,
    );
    const map = this.view === "map";
    this.select.disabled = map;
    const rms = document.getElementById("modes-rms");
    const note = document.getElementById("modes-note");
    const stationsPlot = document.getElementById("stations-plot");
    document.getElementById("stations-controls").hidden = !map;
    stationsPlot.hidden = !map;
    if (map) {
      const values = modes.fits.map((f) => f.rms_mm).filter((v) => v !== null);
      rms.textContent = values.length ? `Fit RMS ${fmt(Math.min(...values), 3)} to ${fmt(Math.max(...values), 3)} mm over ${values.length} azimuths` : "No mode fit";
      note.textContent = "The map: every azimuth's fitted mode from the hinge to the tip (colour: flap). Below it, the flap at each station against azimuth, with its U95 (error bars).";
      const xMax = Math.max(1, ...rows.map((r) => r.r_over_R));
      await drawModeMap("modes-plot", { fits: modes.fits, hinge, xMax, stations: this.stations });
      await drawStations("stations-plot", { fits: modes.fits, stations: this.stations });
      document.getElementById("modes-table").replaceChildren(this.fitTable());
      return;
    }
    const az = azimuths.find((a) => a.index === this.azimuth);
    const here = rows.filter((r) => r.azimuth_index === this.azimuth).sort((a, b) => a.r_over_R - b.r_over_R);
    const fit = modes.fits.find((f) => f.azimuth_index === this.azimuth) || null;
    const failure = modes.failures.find((f) => f.azimuth_index === this.azimuth);
    rms.textContent = fit ? `Fit RMS ${fmt(fit.rms_mm, 3)} mm (order ${fit.order}${fit.dof !== null ? `, ${fit.dof} dof` : ""})` : `No fit at this azimuth${failure ? `: ${failure.reason}` : ""}`;
    const unknown = here.filter((r) => r.flap_u95_mm == null).length;
    note.textContent = `Error bars: the flap's U95 (its scatter over the revolutions, the reference's and the calibration's); the band: the fit's U95.${unknown ? ` ${unknown} point${unknown === 1 ? "" : "s"} of one revolution: uncertainty unknown (open markers, no bar).` : ""} The fit passes through flap 0 at the hinge, r/R = ${fmt(hinge, 3)}. Arrow keys on the plot step through the azimuths.`;
    await drawModeOne("modes-plot", { rows: here, fit, hinge, azimuthDeg: az.deg, provisional });
  }
}

export class LawView {
  constructor() {
    this.data = null;
    this.marker = null;
    this.rOverR = null;
  }

  bind() {
    this.select = document.getElementById("marker-select");
    this.rorInput = document.getElementById("ror-input");
    this.paper = document.getElementById("paper-fit");
    this.select.addEventListener("change", () => {
      this.marker = Number(this.select.value);
      this.rOverR = null;
      this.rorInput.value = "";
      this.draw();
    });
    const applyRor = () => {
      const v = Number.parseFloat(this.rorInput.value);
      if (Number.isFinite(v) && v > 0) {
        this.rOverR = v;
        this.draw();
      }
    };
    document.getElementById("ror-apply").addEventListener("click", applyRor);
    this.rorInput.addEventListener("keydown", (ev) => {
      if (ev.key === "Enter") {
        ev.preventDefault();
        applyRor();
      }
    });
    this.paper.addEventListener("change", () => this.draw());
  }

  async render({ rows, laws, modes, azimuthsPerRev, azimuth0 }) {
    const markers = markersOf(rows);
    this.data = { rows, laws, modes, markers, step: 360 / azimuthsPerRev, azimuth0 };
    if (!markers.length) return;
    if (this.marker === null || !markers.some((m) => m.id === this.marker)) this.marker = markers[markers.length - 1].id;
    await this.draw();
  }

  async draw() {
    if (!this.data || !this.data.markers.length) return;
    const { rows, laws, modes, markers, step, azimuth0 } = this.data;
    fillSelect(
      this.select,
      markers.map((m) => ({ value: m.id, label: `marker ${m.id}, r/R ${m.r_over_R.toFixed(3)}` })),
      this.marker,
    );
    const rms = document.getElementById("law-rms");
    const note = document.getElementById("law-note");
    const harmonics = document.getElementById("harmonics-table");
    if (this.rOverR !== null) {
      const x = this.rOverR;
      const values = modes.fits.map((f) => ({ azimuth_deg: f.azimuth_deg ?? azimuth0 + f.azimuth_index * step, flap_mm: polyval(f.coefficients, x) }));
      rms.textContent = "";
      note.textContent = `Flap at r/R = ${fmt(x, 3)} from each azimuth's mode fit (no samples are measured there).`;
      harmonics.replaceChildren(h("p", { class: "figure-note" }, "Harmonics are fitted per marker: choose a marker."));
      await drawLaw("law-plot", { title: `r/R = ${fmt(x, 3)} (from the mode fits)`, modeValues: values });
      await drawSpectrum("spectrum-plot", { title: "Spectrum: choose a marker", spectrum: null, harmonics: [] });
      return;
    }
    const marker = markers.find((m) => m.id === this.marker);
    const law = laws.find((l) => l.marker_id === this.marker) || null;
    const means = rows.filter((r) => r.marker_id === this.marker).sort((a, b) => a.azimuth_index - b.azimuth_index);
    const samples = law && law.samples ? law.samples.map((s) => ({ ...s, azimuth_deg: azimuth0 + s.azimuth_index * step })) : null;
    const revolutions = samples ? [...new Set(samples.map((s) => s.revolution))] : [];
    const paper = this.paper.checked && law && law.paper && revolutions.length ? { fit: law.paper, revolutions, azimuth0 } : null;
    const notes = [];
    if (!law) notes.push("No time-law fit for this marker.");
    else if (law.error) notes.push(`The fit failed: ${law.error}.`);
    if (!samples) notes.push("This result keeps no per-revolution samples for this marker: the means are shown.");
    if (this.paper.checked && !paper) notes.push(`The paper's free-frequency fit is not available for this marker${law && law.paper_error ? `: ${law.paper_error}` : ""}.`);
    if (paper) notes.push("The paper's fit is drawn once per revolution of the series: its free frequencies need not repeat each revolution.");
    notes.push("Error bars: U95 of the flap (means) and of each harmonic (spectrum).");
    if (law && law.order !== null) notes.push(`The law is drawn to ${law.order}/rev, the highest harmonic above its noise floor (all are fitted; the table lists them).`);
    note.textContent = notes.join(" ");
    rms.textContent = law && law.rms_mm !== null ? `Harmonic fit RMS ${fmt(law.rms_mm, 3)} mm${paper && paper.fit.rms_mm !== null ? `; the paper's fit ${fmt(paper.fit.rms_mm, 3)} mm (to the smoothed series)` : ""}` : "";
    harmonics.replaceChildren(
      law && law.harmonics.length
        ? table(
            [
              { key: "k", label: "k (per rev)", numeric: true },
              { key: "amp", label: "amplitude (mm \u00b1 U95)", numeric: true },
              { key: "phase", label: "phase (deg \u00b1 U95)", numeric: true },
              { key: "cos", label: "a_k cos (mm \u00b1 U95)", numeric: true },
              { key: "sin", label: "b_k sin (mm \u00b1 U95)", numeric: true },
              { key: "floor", label: "noise floor (mm)", numeric: true, format: (v) => fmt(v, 3) },
              { key: "verdict", label: "" },
            ],
            law.harmonics.map((x) => ({
              k: x.k,
              amp: pm(x.amplitude_mm, x.amplitude_u95_mm, 3),
              phase: pm(x.phase_deg, x.phase_u95_deg, 1),
              cos: pm(x.a_cos_mm, x.a_cos_u95_mm, 3),
              sin: pm(x.b_sin_mm, x.b_sin_u95_mm, 3),
              floor: x.noise_floor_mm,
              verdict: x.significant === null ? "unknown" : x.significant ? "significant" : "within the noise",
            })),
            {
              caption: `h(\u03c8) = ${pm(law.offset_mm, law.offset_u95_mm)} mm + \u03a3 A_k sin(k\u03c8 + \u03c6_k)${law.order !== null ? `; order from the data: ${law.order}` : ""}`,
            },
          )
        : h("p", { class: "figure-note" }, "No harmonics."),
    );
    const title = `marker ${marker.id}, r/R ${marker.r_over_R.toFixed(3)}`;
    await drawLaw("law-plot", { title, samples, means, law, paper });
    await drawSpectrum("spectrum-plot", { title: `Spectrum, ${title}`, spectrum: law ? law.spectrum : null, harmonics: law ? law.harmonics : [] });
  }
}
