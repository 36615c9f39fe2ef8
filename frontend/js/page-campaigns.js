// `/`: the campaigns, and upload of a new campaign.

import { API, getJSON } from "./api.js";
import { fmtTime, h, mountHeader, showMessage, table } from "./dom.js";
import { followJobs, mountUpload } from "./upload.js";

async function load() {
  const holder = document.getElementById("campaigns-table");
  const message = document.getElementById("campaigns-message");
  try {
    const campaigns = await getJSON(`${API}/campaigns`);
    if (!campaigns.length) {
      showMessage(message, "info", "No campaign yet: upload a campaign zip below (campaign.json, its calibration and sessions/).");
      holder.replaceChildren();
      return;
    }
    message.hidden = true;
    holder.replaceChildren(
      table(
        [
          { key: "name", label: "Campaign", format: (v, row) => h("a", { href: `/campaigns/${encodeURIComponent(row.id)}` }, v) },
          { key: "session_count", label: "Sessions", numeric: true },
          { key: "created_at", label: "Uploaded", format: fmtTime },
        ],
        campaigns,
        { caption: `${campaigns.length} campaign${campaigns.length === 1 ? "" : "s"}` },
      ),
    );
  } catch (err) {
    showMessage(message, "error", `The campaigns could not be read: ${err.message}`);
  }
}

mountHeader("campaigns");
mountUpload(document.getElementById("upload"), {
  onUploaded: ({ created }) => {
    load();
    const jobs = created.sessions.filter((s) => s.job_id).map((s) => ({ id: s.job_id, label: s.label }));
    const holder = document.getElementById("upload");
    const list = h("div", { id: "jobs", "aria-live": "polite" });
    holder.append(h("p", {}, "Campaign ", h("a", { href: `/campaigns/${encodeURIComponent(created.id)}` }, created.name), " uploaded; its sessions are processing:"), list);
    followJobs(list, jobs);
  },
});
load();
