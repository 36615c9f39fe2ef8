// The results' JSON as the plots use it, and the fitted curves evaluated from their coefficients.
//
// The API serves the pipeline's results as stored (flapscope/pipeline.py); these functions
// accept the shapes it gives (lists of objects, or columns of equal length) and return one
// shape each, so that the pages depend on the results' meaning, not their layout.

/** Rows from a list of objects, or from an object of equal-length columns. */
export function rowsOf(value) {
  if (Array.isArray(value)) return value.filter((r) => r && typeof r === "object");
  if (value && typeof value === "object") {
    const cols = Object.entries(value).filter(([, v]) => Array.isArray(v) && v.every((x) => x === null || typeof x !== "object"));
    if (!cols.length) return [];
    const n = Math.max(...cols.map(([, v]) => v.length));
    return Array.from({ length: n }, (_, i) => Object.fromEntries(cols.map(([k, v]) => [k, v[i]])));
  }
  return [];
}

function num(...values) {
  for (const v of values) if (typeof v === "number" && Number.isFinite(v)) return v;
  return null;
}

/** h(x) = sum_k c[k] x^k. */
export function polyval(coefficients, x) {
  let y = 0;
  for (let k = coefficients.length - 1; k >= 0; k -= 1) y = y * x + coefficients[k];
  return y;
}

/**
 * Mode fits per azimuth: {fits: [{azimuth_index, azimuth_deg, order, coefficients (mm, in
 * powers of r/R), hinge_r_over_R, rms_mm, dof}], failures: [{azimuth_index, reason}]}.
 */
export function normModes(raw) {
  const list = Array.isArray(raw) ? raw : raw && Array.isArray(raw.fits) ? raw.fits : [];
  const failures = raw && !Array.isArray(raw) && Array.isArray(raw.failures) ? raw.failures : [];
  const fits = [];
  for (const m of list) {
    if (!m || typeof m !== "object") continue;
    if (typeof m.reason === "string" || m.failed) {
      failures.push({ azimuth_index: m.azimuth_index, reason: m.reason || m.error || "no fit" });
      continue;
    }
    const coefficients = Array.isArray(m.coefficients) ? m.coefficients : Array.isArray(m.coefficients_mm) ? m.coefficients_mm : null;
    if (!coefficients) continue;
    fits.push({
      azimuth_index: m.azimuth_index,
      azimuth_deg: num(m.azimuth_deg),
      order: num(m.order) ?? coefficients.length - 1,
      coefficients,
      hinge_r_over_R: num(m.hinge_r_over_R),
      rms_mm: num(m.rms_mm, m.rms),
      dof: num(m.dof),
    });
  }
  fits.sort((a, b) => a.azimuth_index - b.azimuth_index);
  return { fits, failures };
}

function harmonicsOf(raw) {
  return rowsOf(raw).map((h) => {
    const amplitude = num(h.amplitude_mm, h.amplitude);
    const phase = num(h.phase_deg, h.phase);
    let a = num(h.a_cos_mm);
    let b = num(h.b_sin_mm);
    if ((a === null || b === null) && amplitude !== null && phase !== null) {
      // A sin(k psi + phi) = A sin(phi) cos(k psi) + A cos(phi) sin(k psi)
      a = amplitude * Math.sin((phase * Math.PI) / 180);
      b = amplitude * Math.cos((phase * Math.PI) / 180);
    }
    return {
      k: h.k,
      a_cos_mm: a ?? 0,
      b_sin_mm: b ?? 0,
      amplitude_mm: amplitude ?? Math.hypot(a ?? 0, b ?? 0),
      phase_deg: phase,
      amplitude_se_mm: num(h.amplitude_se_mm, h.stderr_mm, h.amplitude_stderr_mm),
      phase_se_deg: num(h.phase_se_deg),
    };
  });
}

/** A harmonic law {offset_mm, harmonics} at rotor azimuth psi (deg): a0 + sum a cos k psi + b sin k psi. */
export function lawAt(law, psiDeg) {
  const p = (psiDeg * Math.PI) / 180;
  let y = law.offset_mm ?? 0;
  for (const h of law.harmonics) y += h.a_cos_mm * Math.cos(h.k * p) + h.b_sin_mm * Math.sin(h.k * p);
  return y;
}

function spectrumOf(raw) {
  if (!raw || typeof raw !== "object") return null;
  const freq = raw.per_rev || raw.frequency_per_rev || raw.frequencies_per_rev;
  const amp = raw.amplitude_mm || raw.amplitudes_mm;
  if (!Array.isArray(freq) || !Array.isArray(amp)) return null;
  return { per_rev: freq, amplitude_mm: amp };
}

/**
 * Per-revolution samples [{revolution, azimuth_index, flap_mm, used}] from a list of samples,
 * or from a series of whole revolutions ({flap_mm (revolution-major), revolutions,
 * azimuths_per_rev}): sample n is azimuth n mod M of the (n div M)-th revolution listed.
 */
function samplesOf(raw) {
  if (raw && !Array.isArray(raw) && Array.isArray(raw.flap_mm) && Array.isArray(raw.revolutions) && raw.azimuths_per_rev) {
    const m = raw.azimuths_per_rev;
    return raw.flap_mm.map((v, n) => ({ revolution: raw.revolutions[Math.floor(n / m)], azimuth_index: n % m, flap_mm: v, used: true, n }));
  }
  const rows = rowsOf(raw).filter((s) => num(s.flap_mm) !== null && s.azimuth_index !== undefined);
  return rows.length ? rows.map((s) => ({ revolution: s.revolution ?? 0, azimuth_index: s.azimuth_index, flap_mm: s.flap_mm, used: s.used !== false })) : null;
}

/**
 * The paper's free-frequency sum of sines, h(n) = mean + sum b sin(w n + phi), n the sample
 * number from the series' first sample: {terms: [{per_rev, amplitude_mm, phase_deg}], mean_mm, rms_mm}.
 */
function paperOf(raw) {
  if (!raw || typeof raw !== "object") return null;
  const terms = rowsOf(raw.terms)
    .map((t) => ({
      per_rev: num(t.per_rev, t.frequency_per_rev),
      amplitude_mm: num(t.amplitude_mm, t.amplitude),
      phase_deg: num(t.phase_deg, t.phase),
    }))
    .filter((t) => t.per_rev !== null && t.amplitude_mm !== null && t.phase_deg !== null);
  if (!terms.length) return null;
  return { terms, mean_mm: num(raw.mean_mm, raw.offset_mm) ?? 0, rms_mm: num(raw.rms_mm), n_samples: num(raw.n_samples) };
}

/**
 * The paper's law at `turns` revolutions from the series' first sample (turns = n / M):
 * mean + sum b sin(2 pi per_rev turns + phi).
 */
export function paperAt(paper, turns) {
  let y = paper.mean_mm;
  for (const t of paper.terms) y += t.amplitude_mm * Math.sin(2 * Math.PI * t.per_rev * turns + (t.phase_deg * Math.PI) / 180);
  return y;
}

/**
 * Time laws per marker: [{marker_id, r_mm, r_over_R, offset_mm, harmonics, rms_mm, spectrum,
 * samples, paper, error}], sorted by marker.
 */
export function normLaws(raw) {
  const list = Array.isArray(raw) ? raw : raw && Array.isArray(raw.laws) ? raw.laws : [];
  const out = [];
  for (const l of list) {
    if (!l || typeof l !== "object" || l.marker_id === undefined) continue;
    const fit = [l.harmonic_fit, l.fit].find((f) => f && typeof f === "object") || (Array.isArray(l.harmonics) ? l : null);
    out.push({
      marker_id: l.marker_id,
      r_mm: num(l.r_mm),
      r_over_R: num(l.r_over_R),
      offset_mm: fit ? num(fit.offset_mm, fit.mean_mm, fit.a0_mm) ?? 0 : 0,
      harmonics: fit ? harmonicsOf(fit.harmonics) : [],
      rms_mm: fit ? num(fit.rms_mm) : null,
      n_samples: fit ? num(fit.n_samples) : null,
      spectrum: spectrumOf(l.spectrum),
      samples: samplesOf(l.series || l.samples),
      paper: paperOf(l.paper_fit || l.paper),
      error: typeof l.harmonic_failure === "string" ? l.harmonic_failure : typeof l.error === "string" ? l.error : null,
      paper_error: typeof l.paper_failure === "string" ? l.paper_failure : null,
    });
  }
  out.sort((a, b) => a.marker_id - b.marker_id);
  return out;
}

/** Lead-lag per azimuth: [{azimuth_index, azimuth_deg, lag_deg, lag_std_deg, n_used, n_rejected}]. */
export function normLeadlag(raw) {
  const source = raw && !Array.isArray(raw) && raw.table ? raw.table : raw;
  return rowsOf(source)
    .map((r) => ({
      azimuth_index: r.azimuth_index,
      azimuth_deg: num(r.azimuth_deg),
      lag_deg: num(r.lag_deg, r.leadlag_deg, r.lead_lag_deg),
      lag_std_deg: num(r.lag_std_deg, r.leadlag_std_deg, r.std_deg),
      n_used: num(r.n_used),
      n_rejected: num(r.n_rejected),
    }))
    .filter((r) => r.lag_deg !== null)
    .sort((a, b) => a.azimuth_index - b.azimuth_index);
}

/**
 * Cyclic deltas: [{label, session_id, base_label, cyclic_deg, deltas: [{azimuth_index,
 * azimuth_deg, delta_mm}], fit: {amplitude_mm, phase_deg, offset_mm, rms_mm, a_cos_mm, b_sin_mm}}].
 */
export function normCyclic(raw, azimuthDeg) {
  return rowsOf(raw).map((c) => {
    const fit = c.fit && typeof c.fit === "object" ? c.fit : c.sine_fit && typeof c.sine_fit === "object" ? c.sine_fit : c;
    const deltas = rowsOf(c.deltas)
      .map((d) => ({
        azimuth_index: d.azimuth_index,
        azimuth_deg: num(d.azimuth_deg) ?? azimuthDeg(d.azimuth_index),
        delta_mm: num(d.delta_mm, d.flap_delta_mm),
        marker_id: d.marker_id,
      }))
      .filter((d) => d.delta_mm !== null);
    const amplitude = num(fit.amplitude_mm, fit.d0_mm);
    const phase = num(fit.phase_deg, fit.d2_deg);
    return {
      label: c.label ?? c.session_label ?? "",
      session_id: c.session_id ?? null,
      base_label: c.base_label ?? c.base ?? null,
      cyclic_deg: num(c.cyclic_deg),
      marker_id: c.marker_id ?? null,
      r_over_R: num(c.r_over_R),
      failure: typeof c.failure === "string" ? c.failure : null,
      deltas,
      fit:
        amplitude !== null && phase !== null
          ? { amplitude_mm: amplitude, phase_deg: phase, offset_mm: num(fit.offset_mm, fit.d3_mm) ?? 0, rms_mm: num(fit.rms_mm) }
          : null,
    };
  });
}

/** The cyclic sine fit at azimuth psi (deg): d0 sin(psi + d2) + d3 (d1 is 1/rev). */
export function cyclicAt(fit, psiDeg) {
  return fit.amplitude_mm * Math.sin(((psiDeg + fit.phase_deg) * Math.PI) / 180) + fit.offset_mm;
}
