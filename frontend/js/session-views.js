// The session page's two interactive figures: the flap mode per azimuth (one azimuth or all,
// chosen with a select, previous/next buttons or the arrow keys) and the time law at a marker
// or at an r/R (with the spectrum, and the paper's fit on request).

import { fmt, h, table } from "./dom.js";
import { drawLaw, drawModeAll, drawModeOne, drawSpectrum } from "./figures.js";
import { polyval } from "./shapes.js";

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

export class ModesView {
  constructor() {
    this.data = null;
    this.view = "one";
    this.azimuth = null;
  }

  bind() {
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
    document.getElementById("modes-table").replaceChildren(this.fitTable());
    await this.draw();
  }

  fitTable() {
    const { modes, azimuths } = this.data;
    const order = Math.max(0, ...modes.fits.map((f) => f.coefficients.length - 1));
    const rows = azimuths.map((a) => {
      const fit = modes.fits.find((f) => f.azimuth_index === a.index);
      const failure = modes.failures.find((f) => f.azimuth_index === a.index);
      const row = { azimuth_deg: a.deg, rms_mm: fit ? fit.rms_mm : null, dof: fit ? fit.dof : null, note: failure ? failure.reason : fit ? "" : "no fit" };
      for (let k = 0; k <= order; k += 1) row[`a${k}`] = fit ? fit.coefficients[k] : null;
      return row;
    });
    const cols = [
      { key: "azimuth_deg", label: "\u03c8 (deg)", numeric: true, format: (v) => fmt(v, 1) },
      { key: "rms_mm", label: "fit RMS (mm)", numeric: true, format: (v) => fmt(v, 3) },
      { key: "dof", label: "dof", numeric: true },
    ];
    for (let k = 0; k <= order; k += 1) cols.push({ key: `a${k}`, label: `a${k} (mm)`, numeric: true, format: (v) => fmt(v, 2) });
    cols.push({ key: "note", label: "note" });
    return table(cols, rows, { caption: "h(r/R) = \u03a3 a_k (r/R)^k, through flap 0 at the hinge" });
  }

  async draw() {
    if (!this.data || !this.data.azimuths.length) return;
    const { rows, modes, hinge, provisional, azimuths } = this.data;
    fillSelect(
      this.select,
      azimuths.map((a) => ({ value: a.index, label: `\u03c8 = ${a.deg.toFixed(1)} deg (index ${a.index})` })),
      this.azimuth,
    );
    const all = this.view === "all";
    this.select.disabled = all;
    const rms = document.getElementById("modes-rms");
    const note = document.getElementById("modes-note");
    if (all) {
      const byAz = new Map(azimuths.map((a) => [a.index, rows.filter((r) => r.azimuth_index === a.index)]));
      const values = modes.fits.map((f) => f.rms_mm).filter((v) => v !== null);
      rms.textContent = values.length ? `Fit RMS ${fmt(Math.min(...values), 3)} to ${fmt(Math.max(...values), 3)} mm over ${values.length} azimuths` : "No mode fit";
      note.textContent = "Fitted modes of every azimuth, coloured around the rotor; dots are the measured means.";
      await drawModeAll("modes-plot", { rowsByAzimuth: byAz, fits: modes.fits, hinge, azimuths });
      return;
    }
    const az = azimuths.find((a) => a.index === this.azimuth);
    const here = rows.filter((r) => r.azimuth_index === this.azimuth).sort((a, b) => a.r_over_R - b.r_over_R);
    const fit = modes.fits.find((f) => f.azimuth_index === this.azimuth) || null;
    const failure = modes.failures.find((f) => f.azimuth_index === this.azimuth);
    rms.textContent = fit ? `Fit RMS ${fmt(fit.rms_mm, 3)} mm (order ${fit.order}${fit.dof !== null ? `, ${fit.dof} dof` : ""})` : `No fit at this azimuth${failure ? `: ${failure.reason}` : ""}`;
    note.textContent = `Error bars: one standard deviation of the flap over the revolutions used. The fit passes through flap 0 at the hinge, r/R = ${fmt(hinge, 3)}. Arrow keys on the plot step through the azimuths.`;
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
      await drawSpectrum("spectrum-plot", { title: "Spectrum: choose a marker", spectrum: null });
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
    notes.push("Error bars: one standard deviation over the revolutions used.");
    note.textContent = notes.join(" ");
    rms.textContent = law && law.rms_mm !== null ? `Harmonic fit RMS ${fmt(law.rms_mm, 3)} mm${paper && paper.fit.rms_mm !== null ? `; the paper's fit ${fmt(paper.fit.rms_mm, 3)} mm (to the smoothed series)` : ""}` : "";
    harmonics.replaceChildren(
      law && law.harmonics.length
        ? table(
            [
              { key: "k", label: "k (per rev)", numeric: true },
              { key: "amplitude_mm", label: "amplitude (mm)", numeric: true, format: (v) => fmt(v, 3) },
              { key: "amplitude_se_mm", label: "\u00b1 se (mm)", numeric: true, format: (v) => fmt(v, 3) },
              { key: "phase_deg", label: "phase (deg)", numeric: true, format: (v) => fmt(v, 1) },
              { key: "phase_se_deg", label: "\u00b1 se (deg)", numeric: true, format: (v) => fmt(v, 1) },
            ],
            law.harmonics,
            { caption: `h(\u03c8) = ${fmt(law.offset_mm, 2)} mm + \u03a3 A_k sin(k\u03c8 + \u03c6_k)` },
          )
        : h("p", { class: "figure-note" }, "No harmonics."),
    );
    const title = `marker ${marker.id}, r/R ${marker.r_over_R.toFixed(3)}`;
    await drawLaw("law-plot", { title, samples, means, law, paper });
    await drawSpectrum("spectrum-plot", { title: `Spectrum, ${title}`, spectrum: law ? law.spectrum : null });
  }
}
