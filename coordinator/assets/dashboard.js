// i2s-sweep dashboard: live figures over Server-Sent Events. No framework, no build
// step; every value from the server is set as textContent (never parsed as HTML),
// except the report fragment, which the server renders with every string escaped.
"use strict";
(function () {
  const body = document.body;
  const live = document.getElementById("live");
  let updates = 0;

  function fmtSecs(s) {
    if (s < 120) return s.toFixed(0) + " s";
    if (s < 7200) return (s / 60).toFixed(1) + " min";
    return (s / 3600).toFixed(1) + " h";
  }
  function eta(s) {
    if (s.state !== "active") return "—";
    return s.eta_seconds === null || s.eta_seconds === undefined ? "unknown" : fmtSecs(s.eta_seconds);
  }
  function finished(s) {
    const c = s.counts || {};
    return (c.done || 0) + (c.failed || 0) + (c.cancelled || 0);
  }
  function setText(id, v) {
    const e = document.getElementById(id);
    if (e) e.textContent = String(v);
  }
  function ago(t) {
    if (t === null || t === undefined) return "—";
    const a = Date.now() / 1000 - t;
    return a < 0.5 ? "now" : fmtSecs(a) + " ago";
  }
  function row(cells) {
    const tr = document.createElement("tr");
    for (const c of cells) {
      const td = document.createElement("td");
      if (c && c.href) {
        const a = document.createElement("a");
        a.href = c.href;
        a.textContent = c.text;
        td.appendChild(a);
      } else {
        td.textContent = String(c);
      }
      tr.appendChild(td);
    }
    return tr;
  }
  function fill(id, rows, empty, ncol) {
    const tb = document.getElementById(id);
    if (!tb) return;
    tb.replaceChildren();
    if (rows.length === 0) {
      const tr = row([empty]);
      tr.firstChild.colSpan = ncol;
      tb.appendChild(tr);
    }
    for (const r of rows) tb.appendChild(row(r));
  }
  function ticked() {
    updates += 1;
    if (live) {
      live.dataset.updates = String(updates);
      live.textContent = "live · " + updates + " updates";
      live.className = "live on";
    }
  }
  function connect(url, event, onData) {
    if (!url || !window.EventSource) return;
    const es = new EventSource(url);
    es.addEventListener(event, (ev) => onData(JSON.parse(ev.data)));
    es.onerror = () => {
      if (live) { live.textContent = "reconnecting…"; live.className = "live off"; }
    };
    window.addEventListener("pagehide", () => es.close());
  }

  // The report is recomputed by the server at most every few seconds; fetch it when
  // the finished count moved, at most every 5 s.
  let reportAt = 0, reportFinished = -1, reportTimer = null;
  function refreshReport(fin) {
    const url = body.dataset.report;
    if (!url || fin === reportFinished) return;
    const wait = Math.max(0, reportAt + 5000 - Date.now());
    if (reportTimer) return;
    reportTimer = setTimeout(() => {
      reportTimer = null;
      reportAt = Date.now();
      reportFinished = fin;
      fetch(url).then((r) => (r.ok ? r.text() : null)).then((html) => {
        const e = document.getElementById("report");
        if (html !== null && e) e.innerHTML = html;
      }).catch(() => {});
    }, wait);
  }

  function studyUpdate(d) {
    ticked();
    const fin = finished(d);
    const frac = d.fraction_finished;
    setText("state", d.state);
    setText("finished", fin);
    setText("job-count", d.job_count);
    setText("rate", d.jobs_per_second.toFixed(1));
    setText("eta", eta(d));
    const p = document.getElementById("progress");
    if (p) p.value = Math.round(frac * 1000);
    setText("pct", (frac * 100).toFixed(1) + " %");
    for (const st of ["waiting", "pending", "leased", "done", "failed", "cancelled"]) {
      setText("count-" + st, (d.counts || {})[st] || 0);
    }
    body.dataset.finished = String(fin);
    fill("failures", (d.failure_groups || []).map((g) => [
      g.count,
      g.first_index === g.last_index ? String(g.first_index) : g.first_index + " … " + g.last_index,
      g.message,
    ]), "none", 3);
    fill("workers", (d.workers || []).map((w) => [
      { href: "/workers/" + encodeURIComponent(w.worker), text: w.worker },
      w.name, w.done, w.failures, w.leases, w.leased_now, ago(w.last_lease_at),
    ]), "none yet", 7);
    const log = document.getElementById("update-log");
    if (log) {
      const li = document.createElement("li");
      li.dataset.finished = String(fin);
      li.textContent = new Date().toISOString() + " finished " + fin;
      log.appendChild(li);
      while (log.children.length > 50) log.removeChild(log.firstChild);
    }
    refreshReport(fin);
  }

  function listUpdate(list) {
    ticked();
    const rows = document.querySelectorAll("tr[data-study]");
    for (const tr of rows) {
      const s = list.find((x) => x.name === tr.dataset.study);
      if (!s) continue;
      const cell = (f) => tr.querySelector('[data-f="' + f + '"]');
      cell("state").textContent = s.state;
      const prog = cell("progress");
      prog.querySelector("progress").value = Math.round(s.fraction_finished * 1000);
      prog.querySelector(".pct").textContent = (s.fraction_finished * 100).toFixed(1) + " %";
      cell("finished").textContent = finished(s) + " / " + s.job_count;
      cell("failed").textContent = String((s.counts || {}).failed || 0);
      cell("rate").textContent = s.jobs_per_second.toFixed(1);
      cell("eta").textContent = eta(s);
    }
    if (list.length !== rows.length && !document.hidden) {
      // A study was added: the table's rows are the server's to render.
      setTimeout(() => location.reload(), 1000);
    }
  }

  if (body.dataset.page === "study") {
    connect(body.dataset.events, "study", studyUpdate);
    refreshReport(Number(body.dataset.finished));
  } else if (body.dataset.page === "index") {
    connect(body.dataset.events, "studies", listUpdate);
  }

  const form = document.getElementById("cancel-form");
  if (form) {
    form.addEventListener("submit", (ev) => {
      const name = form.dataset.study;
      if (!window.confirm("Cancel study " + name + "? Unfinished jobs become cancelled.")) {
        ev.preventDefault();
      }
    });
  }
})();
