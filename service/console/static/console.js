// The console's few scripts: the API key kept for this tab, charts, feedback, commissioning.
const graspd = {
  key() { return sessionStorage.getItem("graspd-api-key") || ""; },
  headers(extra) {
    const h = Object.assign({}, extra || {});
    if (graspd.key()) h["X-API-Key"] = graspd.key();
    return h;
  },
  plot(id, figure) {
    Plotly.newPlot(id, figure.data, figure.layout, {responsive: true, displaylogo: false});
  },
  async plotUrl(id, url) {
    const answer = await fetch(url);
    const el = document.getElementById(id);
    if (!answer.ok) { el.textContent = "cloud not available: " + (await answer.text()); return; }
    graspd.plot(id, await answer.json());
    el.dataset.ready = "1";
  },
  async problem(answer) {
    try { const body = await answer.json(); return body.error.kind + ": " + body.error.message; }
    catch (e) { return "HTTP " + answer.status; }
  },
  async feedback(button) {
    const row = button.closest("tr");
    const rank = Number(row.dataset.rank);
    const report = {request_id: button.closest("table").dataset.request, rank: rank,
                    outcome: row.querySelector("select").value,
                    note: row.querySelector("input[name=note]").value};
    const status = document.getElementById("feedback-status");
    status.dataset.result = "";
    const answer = await fetch("/v1/feedback", {method: "POST",
      headers: graspd.headers({"Content-Type": "application/json"}), body: JSON.stringify(report)});
    status.dataset.result = answer.ok ? "ok" : "refused";
    if (answer.ok) {
      const stored = await answer.json();
      row.querySelector(".reported").textContent = stored.outcome;
      status.textContent = "rank " + rank + ": " + stored.outcome + (stored.replaced ? " (replaced the earlier report)" : "") + " stored";
    } else {
      status.textContent = "not stored: " + await graspd.problem(answer);
    }
  },
  async commission(form) {
    const status = document.getElementById("commission-status");
    status.textContent = "localizing...";
    const answer = await fetch(form.action, {method: "POST", headers: graspd.headers(), body: new FormData(form)});
    if (!answer.ok) { status.textContent = "refused: " + await graspd.problem(answer); return false; }
    const fit = await answer.json();
    document.getElementById("fit-picture").src = "data:image/png;base64," + fit.picture_png;
    document.getElementById("fit-profile").value = JSON.stringify(fit.profile, null, 2);
    document.getElementById("fit-result").hidden = false;
    status.textContent = fit.summary;
    return false;
  },
  async saveCell() {
    const status = document.getElementById("save-status");
    status.dataset.result = "";
    const body = {name: document.getElementById("cell-name").value,
                  profile: JSON.parse(document.getElementById("fit-profile").value),
                  overwrite: document.getElementById("overwrite").checked};
    const answer = await fetch(document.getElementById("save-url").value, {method: "POST",
      headers: graspd.headers({"Content-Type": "application/json"}), body: JSON.stringify(body)});
    status.dataset.result = answer.ok ? "ok" : "refused";
    status.textContent = answer.ok ? "saved: " + (await answer.json()).path : "not saved: " + await graspd.problem(answer);
  },
};
document.addEventListener("DOMContentLoaded", () => {
  const input = document.getElementById("api-key");
  input.value = graspd.key();
  input.addEventListener("change", () => sessionStorage.setItem("graspd-api-key", input.value));
});
