// The results' JSON as the plots use it, and the fitted curves evaluated from their coefficients.
//
// Each function reads one result kind exactly as the API documents it (its OpenAPI models,
// backend/result_schemas.py; the kinds in docs/results.md) and returns the rows the pages
// draw: no other field names are tried, so a change of the contract shows here at once.

/** Rows from an object of equal-length columns: {a: [..], b: [..]} -> [{a, b}, ...]. */
function columnsToRows(columns, names) {
  const n = columns[names[0]].length;
  return Array.from({ length: n }, (_, i) => Object.fromEntries(names.map((k) => [k, columns[k][i]])));
}

/** h(x) = sum_k c[k] x^k. */
export function polyval(coefficients, x) {
  let y = 0;
  for (let k = coefficients.length - 1; k >= 0; k -= 1) y = y * x + coefficients[k];
  return y;
}

/**
 * modes (ModeSetOut) -> {fits: [{azimuth_index, azimuth_deg, order, coefficients (mm, in
 * powers of r/R), hinge_r_over_R, rms_mm, dof, coef_u95, u_cov, u_k95}], failures:
 * [{azimuth_index, reason}], stations: [r/R]}. u_cov (the coefficients' combined covariance)
 * and u_k95 give the fitted curve's U95 at any r/R (bandAt); null when not known.
 */
export function normModes(modes) {
  if (!modes) return { fits: [], failures: [], stations: [] };
  const fits = modes.fits.map((m) => ({
    azimuth_index: m.azimuth_index,
    azimuth_deg: m.azimuth_deg,
    order: m.order,
    coefficients: m.coefficients,
    hinge_r_over_R: m.hinge_r_over_R,
    rms_mm: m.rms_mm,
    dof: m.dof,
    coef_u95: m.coef_u95 ?? null,
    u_cov: m.u_cov ?? null,
    u_k95: m.u_k95 ?? null,
  }));
  fits.sort((a, b) => a.azimuth_index - b.azimuth_index);
  return {
    fits,
    failures: modes.failures.map((f) => ({ azimuth_index: f.azimuth_index, reason: f.reason })),
    stations: modes.stations ?? [0.3, 0.5, 0.7, 0.9],
  };
}

/** A mode fit's U95 (mm) at r/R = x: u_k95 sqrt(v' u_cov v), v = (1, x, .., x^P); null when unknown. */
export function bandAt(fit, x) {
  if (!fit || !fit.u_cov || fit.u_k95 === null || fit.u_k95 === undefined) return null;
  const v = fit.u_cov.map((_, k) => x ** k);
  let s = 0;
  for (let i = 0; i < v.length; i += 1) for (let j = 0; j < v.length; j += 1) s += v[i] * fit.u_cov[i][j] * v[j];
  return fit.u_k95 * Math.sqrt(Math.max(s, 0));
}

/** A value and its U95 as text: "2.35 ± 0.12", or "2.35 ± ?" when the uncertainty is unknown. */
export function pm(value, u95, digits = 2) {
  if (value === null || value === undefined) return "–";
  const u = u95 === null || u95 === undefined || Number.isNaN(u95) ? "?" : u95.toFixed(digits);
  return `${value.toFixed(digits)} ± ${u}`;
}

/**
 * A harmonic time law {offset_mm, harmonics} at rotor azimuth psi (deg): a0 + sum a cos k psi +
 * b sin k psi, over the harmonics up to `order` (null or undefined: all of them).
 */
export function lawAt(law, psiDeg, order = null) {
  const p = (psiDeg * Math.PI) / 180;
  let y = law.offset_mm ?? 0;
  for (const h of law.harmonics) {
    if (order !== null && order !== undefined && h.k > order) continue;
    y += h.a_cos_mm * Math.cos(h.k * p) + h.b_sin_mm * Math.sin(h.k * p);
  }
  return y;
}

/** A series of whole revolutions -> per-revolution samples [{revolution, azimuth_index, flap_mm, used, n}]. */
function samplesOf(series) {
  if (!series) return null;
  const m = series.azimuths_per_rev;
  return series.flap_mm.map((v, n) => ({ revolution: series.revolutions[Math.floor(n / m)], azimuth_index: n % m, flap_mm: v, used: true, n }));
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
 * laws (TimeLawsOut, laws.json) -> [{marker_id, r_mm, r_over_R, offset_mm, harmonics, rms_mm,
 * n_samples, spectrum, samples, paper, error, paper_error}], sorted by marker.
 */
export function normLaws(laws) {
  if (!laws) return [];
  const out = laws.laws.map((l) => {
    const fit = l.harmonic_fit;
    return {
      marker_id: l.marker_id,
      r_mm: l.r_mm,
      r_over_R: l.r_over_R,
      offset_mm: fit ? fit.offset_mm : 0,
      harmonics: fit
        ? fit.harmonics.map((h) => ({
            k: h.k,
            a_cos_mm: h.a_cos_mm,
            b_sin_mm: h.b_sin_mm,
            amplitude_mm: h.amplitude_mm,
            phase_deg: h.phase_deg,
            amplitude_se_mm: h.amplitude_se_mm,
            phase_se_deg: h.phase_se_deg,
            a_cos_u95_mm: h.a_cos_u95_mm ?? null,
            b_sin_u95_mm: h.b_sin_u95_mm ?? null,
            amplitude_u95_mm: h.amplitude_u95_mm ?? null,
            phase_u95_deg: h.phase_u95_deg ?? null,
            noise_floor_mm: h.noise_floor_mm ?? null,
            significant: h.significant ?? null,
            dominant: h.dominant ?? null,
          }))
        : [],
      order: fit ? (fit.order ?? null) : null,
      order_rule: fit ? (fit.order_rule ?? null) : null,
      offset_u95_mm: fit ? (fit.offset_u95_mm ?? null) : null,
      rms_mm: fit ? fit.rms_mm : null,
      n_samples: fit ? fit.n_samples : null,
      spectrum: l.spectrum ? { per_rev: l.spectrum.per_rev, amplitude_mm: l.spectrum.amplitude_mm } : null,
      samples: samplesOf(l.series),
      paper: l.paper_fit
        ? {
            terms: l.paper_fit.terms.map((t) => ({ per_rev: t.per_rev, amplitude_mm: t.amplitude_mm, phase_deg: t.phase_deg })),
            mean_mm: l.paper_fit.mean_mm,
            rms_mm: l.paper_fit.rms_mm,
            n_samples: l.paper_fit.n_samples,
          }
        : null,
      error: l.harmonic_failure ?? null,
      paper_error: l.paper_failure ?? null,
    };
  });
  out.sort((a, b) => a.marker_id - b.marker_id);
  return out;
}

/** leadlag (LeadLagOut, one entry per azimuth in each list) -> [{azimuth_index, azimuth_deg, lag_deg, lag_std_deg, n_used, n_rejected, lag_u95_deg}]. */
export function normLeadlag(leadlag) {
  if (!leadlag) return [];
  const names = ["azimuth_index", "azimuth_deg", "lag_deg", "lag_std_deg", "n_used", "n_rejected"];
  const rows = columnsToRows(leadlag, names);
  const u95 = leadlag.lag_u95_deg || [];
  rows.forEach((r, i) => {
    r.lag_u95_deg = u95[i] ?? null;
  });
  return rows.sort((a, b) => a.azimuth_index - b.azimuth_index);
}

/** points (PointsOut) -> [{revolution, azimuth_index, marker_id, x_mm, y_mm, z_mm, residual_px}]: hub frame, mm. */
export function normPoints(points) {
  if (!points) return [];
  return points.revolution.map((revolution, i) => ({
    revolution,
    azimuth_index: points.azimuth_index[i],
    marker_id: points.marker_id[i],
    x_mm: points.xyz_hub_mm[i][0],
    y_mm: points.xyz_hub_mm[i][1],
    z_mm: points.xyz_hub_mm[i][2],
    residual_px: points.residual_px[i],
  }));
}

/**
 * cyclic (CyclicResultsOut, cyclic.json) -> [{label, base_label, cyclic_deg, r_over_R, failure,
 * deltas: [{azimuth_index, azimuth_deg, delta_mm, delta_se_mm}], fit: {amplitude_mm, phase_deg,
 * offset_mm, rms_mm} or null}].
 */
export function normCyclic(cyclic) {
  if (!cyclic) return [];
  return cyclic.cyclic.map((c) => ({
    label: c.label,
    base_label: c.base_label,
    cyclic_deg: c.cyclic_deg ?? null,
    r_over_R: c.r_over_R ?? null,
    failure: c.failure ?? null,
    deltas: c.deltas.map((d) => ({ azimuth_index: d.azimuth_index, azimuth_deg: d.azimuth_deg, delta_mm: d.delta_mm, delta_se_mm: d.delta_se_mm, delta_u95_mm: d.delta_u95_mm ?? null })),
    fit: c.fit
      ? {
          amplitude_mm: c.fit.amplitude_mm,
          phase_deg: c.fit.phase_deg,
          offset_mm: c.fit.offset_mm,
          rms_mm: c.fit.rms_mm,
          amplitude_u95_mm: c.fit.amplitude_u95_mm ?? null,
          phase_u95_deg: c.fit.phase_u95_deg ?? null,
          offset_u95_mm: c.fit.offset_u95_mm ?? null,
          significant: c.fit.significant ?? null,
          noise_floor_mm: c.fit.noise_floor_mm ?? null,
        }
      : null,
  }));
}

/** The cyclic sine fit at azimuth psi (deg): d0 sin(psi + d2) + d3 (d1 is 1/rev). */
export function cyclicAt(fit, psiDeg) {
  return fit.amplitude_mm * Math.sin(((psiDeg + fit.phase_deg) * Math.PI) / 180) + fit.offset_mm;
}
