// Upload of a campaign or session zip with a progress bar, and the live progress of jobs.

import { API, ApiError, getJSON, getToken, sleep, uploadZip } from "./api.js";
import { fmt, h, showMessage, stageText, statusBadge } from "./dom.js";

const JOB_POLL_MS = 1000;

function mb(bytes) {
  return `${fmt(bytes / 1e6, 1)} MB`;
}

/**
 * Mount an upload form in `container`. `campaignId` given: the form offers a session into
 * that campaign (default) or a new campaign; otherwise a new campaign only.
 * `onUploaded({kind, created})` runs after the API accepts the upload.
 */
export function mountUpload(container, { campaignId = null, onUploaded } = {}) {
  const fileInput = h("input", { type: "file", id: "upload-file", accept: ".zip,application/zip", required: true });
  const kindSelect = campaignId
    ? h(
        "select",
        { id: "upload-kind" },
        h("option", { value: "session" }, "a session bundle, into this campaign"),
        h("option", { value: "campaign" }, "a campaign folder, as a new campaign"),
      )
    : null;
  const button = h("button", { type: "submit", id: "upload-button" }, "Upload");
  const bar = h("progress", { id: "upload-progress", max: "1", value: "0", "aria-label": "Upload progress" });
  const text = h("span", { id: "upload-status", "aria-live": "polite" });
  const message = h("div", { id: "upload-message", hidden: true });
  const form = h(
    "form",
    { class: "upload-form", id: "upload-form" },
    kindSelect ? h("label", { for: "upload-kind" }, "What") : null,
    kindSelect,
    h("label", { for: "upload-file" }, "Zip file"),
    fileInput,
    h("div", { class: "actions" }, button, bar, text),
  );
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const file = fileInput.files && fileInput.files[0];
    message.hidden = true;
    if (!file) {
      showMessage(message, "warn", "Choose a zip file first.");
      fileInput.focus();
      return;
    }
    if (!getToken()) {
      showMessage(message, "warn", "Uploads need an API token: paste one into the API token field at the top of the page (create one with ", h("code", {}, "flapscope token create NAME"), ").");
      document.getElementById("token-input")?.focus();
      return;
    }
    const kind = kindSelect ? kindSelect.value : "campaign";
    const path = kind === "session" ? `${API}/campaigns/${encodeURIComponent(campaignId)}/sessions` : `${API}/campaigns`;
    button.disabled = true;
    bar.value = 0;
    text.textContent = `sending ${file.name} (${mb(file.size)})`;
    try {
      const created = await uploadZip(path, file, {
        onProgress: (loaded, total) => {
          bar.value = total ? loaded / total : 0;
          text.textContent = `sent ${mb(loaded)} of ${mb(total)}`;
          if (total && loaded >= total) text.textContent = "sent; the server is checking the archive";
        },
      });
      bar.value = 1;
      text.textContent = kind === "session" ? `accepted: session ${created.label}` : `accepted: campaign ${created.name}`;
      if (onUploaded) onUploaded({ kind, created });
    } catch (err) {
      text.textContent = "refused";
      showMessage(message, "error", h("p", {}, `The upload was refused${err instanceof ApiError && err.status ? ` (${err.status})` : ""}:`), h("pre", {}, err.message));
    } finally {
      button.disabled = false;
    }
  });
  container.replaceChildren(form, message);
}

/**
 * Follow jobs in `container`: one row each with a progress bar, stage and status, polled
 * from /api/v1/jobs/{id} until every job has succeeded or failed. `jobs`: [{id, label}].
 * `onChange()` runs whenever a job's status changes.
 */
export async function followJobs(container, jobs, { onChange } = {}) {
  const rows = new Map();
  for (const job of jobs) {
    const bar = h("progress", { max: "1", value: "0", "aria-label": `Progress of ${job.label}` });
    const status = h("span", {}, statusBadge("queued"));
    const stage = h("span", { class: "figure-note" });
    const row = h("div", { class: "progress-row", dataset: { jobId: job.id } }, h("span", { class: "label" }, job.label), bar, status, stage);
    rows.set(job.id, { bar, status, stage, last: "", done: false });
    container.append(row);
  }
  while ([...rows.values()].some((r) => !r.done)) {
    for (const [id, r] of rows) {
      if (r.done) continue;
      let job;
      try {
        job = await getJSON(`${API}/jobs/${encodeURIComponent(id)}`);
      } catch (err) {
        r.stage.textContent = err.message;
        r.done = true;
        continue;
      }
      r.bar.value = job.progress;
      r.stage.textContent = `${stageText(job)} ${fmt(100 * job.progress, 0)} %${job.error ? ` \u2013 ${job.error}` : ""}`;
      if (job.status !== r.last) {
        r.status.replaceChildren(statusBadge(job.status));
        r.last = job.status;
        if (onChange) onChange(job);
      }
      r.done = job.status === "succeeded" || job.status === "failed";
    }
    await sleep(JOB_POLL_MS);
  }
}
