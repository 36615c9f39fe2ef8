// plotly.js (the global Plotly, from /vendor/plotly.min.js) with the dashboard's defaults:
// readable fonts, units in every axis title, a legend under the plot, no logo.

const CONFIG = {
  responsive: true,
  displaylogo: false,
  modeBarButtonsToRemove: ["select2d", "lasso2d"],
  toImageButtonOptions: { format: "png", scale: 2 },
};

// Colour-blind safe (Okabe-Ito), then plotly's defaults.
export const COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000"];

/** An axis with a title that carries its unit. */
export function axis(title, extra = {}) {
  return { title: { text: title }, automargin: true, zeroline: true, zerolinecolor: "#bbb", gridcolor: "#e5e5e5", ...extra };
}

function baseLayout(title) {
  return {
    title: title ? { text: title, x: 0, xanchor: "left", font: { size: 15 } } : undefined,
    margin: { l: 64, r: 20, t: title ? 40 : 16, b: 56 },
    font: { family: "system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif", size: 13, color: "#1f2328" },
    // Under the plot, at the bottom of the figure: the axis title stays clear of it.
    legend: { orientation: "h", x: 0, xanchor: "left", yref: "container", y: 0, yanchor: "bottom" },
    hovermode: "closest",
    paper_bgcolor: "#fff",
    plot_bgcolor: "#fff",
  };
}

/**
 * Draw (or redraw in place) `traces` in the element with id `id`, with the layout `layout`.
 * The element's data-state becomes "plotted" and data-revision counts the draws, so that
 * tests and scripts can wait for a particular draw.
 */
export async function draw(id, traces, layout = {}, title = "") {
  const el = document.getElementById(id);
  if (!el) return null;
  const merged = { ...baseLayout(title), ...layout };
  await window.Plotly.react(el, traces, merged, CONFIG);
  el.dataset.state = "plotted";
  el.dataset.revision = String(Number(el.dataset.revision || 0) + 1);
  return el;
}

/** Remove any plot from the element `id` and mark it empty. */
export function clear(id) {
  const el = document.getElementById(id);
  if (!el) return;
  if (el.data) window.Plotly.purge(el);
  el.dataset.state = "empty";
}

/** A range from a to b in n steps (n + 1 values). */
export function linspace(a, b, n) {
  return Array.from({ length: n + 1 }, (_, i) => a + ((b - a) * i) / n);
}
