// Small DOM helpers shared by the pages: element building, numbers, tables, messages.

import { downloadWithToken, getToken, setToken } from "./api.js";

/** Build an element: h("a", {href: "/"}, "text", child, ...). Attributes starting "on" are listeners. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (key === "class") el.className = value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else if (value === true) el.setAttribute(key, "");
    else el.setAttribute(key, String(value));
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

/** A number with `digits` decimals, or an en dash when missing. */
export function fmt(value, digits = 2) {
  if (value === undefined || value === null || Number.isNaN(value)) return "\u2013";
  if (typeof value !== "number") return String(value);
  return value.toFixed(digits);
}

/** An ISO date-time as a short local date and time. */
export function fmtTime(iso) {
  if (!iso) return "\u2013";
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? iso : d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

/** The collective with its approach: "4.0 deg (down)". */
export function fmtCollective(session) {
  const approach = session.collective_approach ? ` (${session.collective_approach})` : "";
  return `${fmt(session.collective_deg, 1)} deg${approach}`;
}

/** The ?name= parameter of this page's address. */
export function queryParam(name) {
  return new URLSearchParams(window.location.search).get(name);
}

/** The last path segment of this page's address: the id of /campaigns/{id} or /sessions/{id}. */
export function pathId() {
  const parts = window.location.pathname.split("/").filter(Boolean);
  return decodeURIComponent(parts[parts.length - 1] || "");
}

/** A status as a coloured badge with its word (colour is never the only cue). */
/**
 * A job's stage as a person reads it: the API's `stage_label` ("waiting for reference
 * session"), not its `stage` code ("waiting_reference"), which is for scripts.
 */
export function stageText(job) {
  return job.stage_label || job.stage || job.status;
}

export function statusBadge(status) {
  return h("span", { class: `badge badge-${status}` }, status);
}

/** Replace the content of `el` with a message box of `kind` (info, warn, error). */
export function showMessage(el, kind, ...content) {
  el.replaceChildren(h("div", { class: `message message-${kind}`, role: kind === "error" ? "alert" : "status" }, ...content));
  el.hidden = false;
}

export function clearMessage(el) {
  el.replaceChildren();
  el.hidden = true;
}

/**
 * A table: columns [{key, label, format?(value,row), numeric?}], rows of objects.
 * `caption` names it for screen readers.
 */
export function table(columns, rows, { caption, className = "data" } = {}) {
  const head = h("thead", {}, h("tr", {}, columns.map((c) => h("th", { scope: "col", class: c.numeric ? "num" : null }, c.label))));
  const body = h(
    "tbody",
    {},
    rows.map((row) =>
      h(
        "tr",
        {},
        columns.map((c) => {
          const value = row[c.key];
          const shown = c.format ? c.format(value, row) : value;
          return h("td", { class: c.numeric ? "num" : null }, shown instanceof Node ? shown : shown ?? "\u2013");
        }),
      ),
    ),
  );
  return h("table", { class: className }, caption ? h("caption", {}, caption) : null, head, body);
}

/** A link to an API CSV route; with a saved token the file is fetched with it. */
export function csvLink(href, label) {
  // `download` without a name: the file is named as the API's Content-Disposition says
  // (<campaign>_<session>_<kind>.csv), not after the route.
  return h(
    "a",
    {
      href,
      class: "csv-link",
      download: "",
      onclick: (ev) => {
        if (!getToken()) return;
        ev.preventDefault();
        downloadWithToken(href).catch((err) => window.alert(`Download failed: ${err.message}`));
      },
    },
    label,
  );
}

/** The page header: site name, navigation, and the API token field (kept in localStorage). */
export function mountHeader(current) {
  const header = document.getElementById("site-header");
  if (!header) return;
  const input = h("input", {
    id: "token-input",
    type: "password",
    autocomplete: "off",
    spellcheck: "false",
    placeholder: "needed to upload",
    "aria-describedby": "token-state",
  });
  input.value = getToken();
  const state = h("span", { id: "token-state", class: "token-state", "aria-live": "polite" }, getToken() ? "saved" : "none saved");
  const form = h(
    "form",
    {
      class: "token-form",
      onsubmit: (ev) => {
        ev.preventDefault();
        setToken(input.value.trim());
        state.textContent = input.value.trim() ? "saved" : "forgotten";
      },
    },
    h("label", { for: "token-input" }, "API token"),
    input,
    h("button", { type: "submit" }, "Save token"),
    state,
  );
  const link = (href, label, key) => h("a", { href, "aria-current": current === key ? "page" : null }, label);
  header.replaceChildren(
    h("a", { href: "/", class: "brand" }, "Flapscope"),
    h("nav", { "aria-label": "Main" }, link("/", "Campaigns", "campaigns"), link("/compare", "Compare", "compare")),
    form,
  );
}

/** Set the page's breadcrumb trail: [[label, href], ..., [label]]. */
export function breadcrumbs(items) {
  const nav = document.getElementById("breadcrumbs");
  if (!nav) return;
  const list = h(
    "ol",
    {},
    items.map(([label, href], i) =>
      h("li", {}, href && i < items.length - 1 ? h("a", { href }, label) : h("span", { "aria-current": "page" }, label)),
    ),
  );
  nav.replaceChildren(list);
}
