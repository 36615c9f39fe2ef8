// The REST API as the pages use it: JSON reads, zip uploads with progress, job polling.
// Every request carries the token kept in localStorage (writes need it; reads may).

const TOKEN_KEY = "flapscope.token";

/** The API token saved in this browser, or "". */
export function getToken() {
  try {
    return window.localStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

/** Save (or, with "", forget) the API token in this browser. */
export function setToken(token) {
  try {
    if (token) window.localStorage.setItem(TOKEN_KEY, token);
    else window.localStorage.removeItem(TOKEN_KEY);
  } catch {
    // Storage refused (private mode): the token lasts for this page only.
  }
}

function authHeaders() {
  const token = getToken();
  return token ? { Authorization: `Bearer ${token}` } : {};
}

/** An API answer with a 4xx/5xx status: `status` and the API's `detail`. */
export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
    this.detail = detail;
  }
}

function explain(status, detail) {
  if (status === 401) return `${detail} Paste a token into the API token field at the top of the page.`;
  return detail;
}

async function errorOf(response) {
  let detail = `${response.status} ${response.statusText}`;
  try {
    const body = await response.json();
    if (body && typeof body.detail === "string") detail = body.detail;
  } catch {
    // Not JSON: keep the status line.
  }
  return new ApiError(response.status, explain(response.status, detail));
}

/** GET a JSON resource; throws ApiError with the API's detail on a 4xx/5xx. */
export async function getJSON(path) {
  const response = await fetch(path, { headers: { Accept: "application/json", ...authHeaders() } });
  if (!response.ok) throw await errorOf(response);
  return response.json();
}

/** POST without a body (close, reprocess, retry); the JSON answer. */
export async function postEmpty(path) {
  const response = await fetch(path, { method: "POST", headers: { Accept: "application/json", ...authHeaders() } });
  if (!response.ok) throw await errorOf(response);
  return response.json();
}

/**
 * Upload a zip file as the raw body of a POST, reporting progress.
 * onProgress(loaded, total) is called as the browser sends; resolves with the JSON answer.
 */
export function uploadZip(path, file, { onProgress } = {}) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", path);
    xhr.setRequestHeader("Content-Type", "application/zip");
    xhr.setRequestHeader("Accept", "application/json");
    const token = getToken();
    if (token) xhr.setRequestHeader("Authorization", `Bearer ${token}`);
    xhr.upload.addEventListener("progress", (ev) => {
      if (onProgress) onProgress(ev.loaded, ev.lengthComputable ? ev.total : file.size);
    });
    xhr.addEventListener("load", () => {
      let body = null;
      try {
        body = JSON.parse(xhr.responseText);
      } catch {
        body = null;
      }
      if (xhr.status >= 200 && xhr.status < 300) {
        resolve(body);
      } else {
        const detail = body && typeof body.detail === "string" ? body.detail : `${xhr.status} ${xhr.statusText}`;
        reject(new ApiError(xhr.status, explain(xhr.status, detail)));
      }
    });
    xhr.addEventListener("error", () => reject(new ApiError(0, "the upload failed: the server could not be reached")));
    xhr.addEventListener("abort", () => reject(new ApiError(0, "the upload was cancelled")));
    xhr.send(file);
  });
}

/** Resolve after `ms` milliseconds. */
export function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}

/** The file name of a Content-Disposition header (`attachment; filename="..."`), or null. */
export function attachmentName(header) {
  const match = /filename="([^"]+)"/.exec(header || "");
  return match ? match[1] : null;
}

/**
 * Download an API CSV (or zip) route as a file, named as the API's Content-Disposition says.
 * Plain links work when reads are open; with a token saved, the file is fetched with it so
 * that a read-protected API serves it too.
 */
export async function downloadWithToken(href) {
  const response = await fetch(href, { headers: authHeaders() });
  if (!response.ok) throw await errorOf(response);
  const filename = attachmentName(response.headers.get("Content-Disposition")) || href.split("/").pop();
  const blob = await response.blob();
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

export const API = "/api/v1";
