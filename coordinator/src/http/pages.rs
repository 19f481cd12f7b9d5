//! The dashboard's HTML, rendered on the server with `format!`. Every string that comes
//! from a study, a worker or a job (names, parameters, error messages, reports) goes
//! through [`escape`]; the script (`assets/dashboard.js`) sets only `textContent`.

use std::fmt::Write;

use axum::http::StatusCode;

use super::{path_segment, ReportView, StudyDetail, WorkerDetail};
use crate::queue::{JobState, StudyState, WorkerInfo};

/// HTML-escapes text for element content and quoted attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

fn layout(title: &str, body_attrs: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{} — i2s-sweep</title><link rel=\"stylesheet\" href=\"/assets/dashboard.css\">\
         <script src=\"/assets/dashboard.js\" defer></script></head>\
         <body{body_attrs}><header><a href=\"/\">i2s-sweep</a> <span class=\"live\" id=\"live\" \
         data-updates=\"0\">static</span></header><main>{body}</main></body></html>\n",
        escape(title)
    )
}

fn fmt_time(t: Option<f64>) -> String {
    match t {
        Some(t) => {
            let ago = crate::queue::now() - t;
            if ago < 0.5 {
                "now".into()
            } else {
                format!("{} ago", crate::human::fmt_secs(ago))
            }
        }
        None => "—".into(),
    }
}

fn eta(info: &crate::queue::StudyInfo) -> String {
    match info.eta_seconds {
        Some(e) if info.state == StudyState::Active => crate::human::fmt_secs(e),
        Some(_) => "—".into(),
        None => "unknown".into(),
    }
}

fn progress_bar(fraction: f64, id: bool) -> String {
    let ids = if id { " id=\"progress\"" } else { "" };
    format!(
        "<progress{ids} max=\"1000\" value=\"{:.0}\"></progress> <span{}>{:.1} %</span>",
        fraction * 1000.0,
        if id { " id=\"pct\"" } else { " class=\"pct\"" },
        fraction * 100.0
    )
}

/// `/`: every study and worker.
pub(crate) fn index(studies: &[crate::queue::StudyInfo], workers: &[WorkerInfo]) -> String {
    let mut b = String::from(
        "<h1>Studies</h1><table id=\"studies\"><thead><tr><th>study</th><th>kind</th>\
         <th>state</th><th>progress</th><th>finished</th><th>failed</th><th>jobs/s</th>\
         <th>ETA</th></tr></thead><tbody>",
    );
    if studies.is_empty() {
        b.push_str("<tr><td colspan=\"8\">no studies yet</td></tr>");
    }
    for s in studies {
        let f = super::fraction_finished(s);
        let _ = write!(
            b,
            "<tr data-study=\"{n}\"><td><a href=\"/studies/{p}\">{n}</a></td><td>{k}</td>\
             <td data-f=\"state\">{st}</td><td data-f=\"progress\">{bar}</td>\
             <td data-f=\"finished\">{fin} / {jc}</td><td data-f=\"failed\">{failed}</td>\
             <td data-f=\"rate\">{rate:.1}</td><td data-f=\"eta\">{eta}</td></tr>",
            n = escape(&s.name),
            p = escape(&path_segment(&s.name)),
            k = escape(&s.kind),
            st = s.state,
            bar = progress_bar(f, false),
            fin = s.finished_jobs(),
            jc = s.job_count,
            failed = s.count(JobState::Failed),
            rate = s.jobs_per_second,
            eta = eta(s),
        );
    }
    b.push_str("</tbody></table>");
    b.push_str(&workers_table(workers));
    b.push_str(
        "<p class=\"links\"><a href=\"/api/studies\">/api/studies</a> · \
         <a href=\"/api/workers\">/api/workers</a> · <a href=\"/metrics\">/metrics</a></p>",
    );
    layout(
        "studies",
        " data-page=\"index\" data-events=\"/events\"",
        &b,
    )
}

fn workers_table(workers: &[WorkerInfo]) -> String {
    let mut b = String::from(
        "<h2>Workers</h2><table><thead><tr><th>worker</th><th>name</th><th>threads</th>\
         <th>kinds</th><th>holds</th><th>last seen</th></tr></thead><tbody>",
    );
    if workers.is_empty() {
        b.push_str("<tr><td colspan=\"6\">no worker registered</td></tr>");
    }
    for w in workers {
        let _ = write!(
            b,
            "<tr class=\"{cls}\"><td><a href=\"/workers/{p}\">{id}</a></td><td>{name}</td>\
             <td>{th}</td><td>{kinds}</td><td>{held}</td><td>{seen}</td></tr>",
            cls = if w.live { "live-worker" } else { "gone" },
            p = escape(&path_segment(&w.id)),
            id = escape(&w.id),
            name = escape(&w.name),
            th = w.threads,
            kinds = if w.kinds.is_empty() {
                "any".into()
            } else {
                escape(&w.kinds.join(", "))
            },
            held = w.leased_now,
            seen = fmt_time(Some(w.last_seen)),
        );
    }
    b.push_str("</tbody></table>");
    b
}

/// `/studies/{name}`: progress, failures by message, workers, report, plots, exports.
pub(crate) fn study(d: &StudyDetail, report_html: Option<&str>, allow_cancel: bool) -> String {
    let s = &d.info;
    let name = escape(&s.name);
    let mut b = String::new();
    let _ = write!(
        b,
        "<h1>{name} <small>[{kind}]</small></h1>\
         <section class=\"summary\"><p><b id=\"state\">{state}</b> — \
         <span id=\"finished\">{fin}</span> of <span id=\"job-count\">{jc}</span> jobs finished · \
         <span id=\"rate\">{rate:.1}</span> jobs/s · ETA <span id=\"eta\">{eta}</span></p>\
         <p>{bar}</p><table class=\"counts\"><tr>",
        kind = escape(&s.kind),
        state = s.state,
        fin = s.finished_jobs(),
        jc = s.job_count,
        rate = s.jobs_per_second,
        eta = eta(s),
        bar = progress_bar(d.fraction_finished, true),
    );
    for st in JobState::ALL {
        let _ = write!(b, "<th>{st}</th>");
    }
    b.push_str("</tr><tr>");
    for st in JobState::ALL {
        let _ = write!(
            b,
            "<td id=\"count-{st}\" data-state=\"{st}\">{}</td>",
            s.count(st)
        );
    }
    b.push_str("</tr></table>");
    if let Some(why) = &s.held {
        let _ = write!(b, "<p class=\"warn\" id=\"held\">{}</p>", escape(why));
    }
    if s.live_workers_for_kind == Some(0) && s.state == StudyState::Active {
        let _ = write!(
            b,
            "<p class=\"warn\" id=\"no-worker\">no worker seen in the last {:.0} s runs `{}` studies</p>",
            crate::queue::WORKER_SEEN_S,
            escape(&s.kind)
        );
    }
    let _ = write!(
        b,
        "<p class=\"links\">export: <a href=\"{csv}\">CSV</a> · <a href=\"{json}\">JSON</a> · \
         <a href=\"/api/studies/{p}\">API</a></p></section>",
        csv = escape(&d.links.csv),
        json = escape(&d.links.json),
        p = escape(&path_segment(&s.name)),
    );
    b.push_str(
        "<section><h2>Failures by message</h2><table><thead><tr><th>jobs</th><th>indices</th>\
         <th>message</th></tr></thead><tbody id=\"failures\">",
    );
    b.push_str(&failure_rows(d));
    b.push_str("</tbody></table></section>");
    b.push_str(
        "<section><h2>Workers that ran its jobs</h2><table><thead><tr><th>worker</th>\
         <th>name</th><th>done</th><th>failed attempts</th><th>leases</th><th>holds</th>\
         <th>last lease</th></tr></thead><tbody id=\"workers\">",
    );
    b.push_str(&worker_rows(d));
    b.push_str("</tbody></table></section>");
    let _ = write!(
        b,
        "<section><h2>Report</h2><div id=\"report\">{}</div></section>",
        report_html.unwrap_or("<p class=\"pending\">computing the report…</p>")
    );
    if allow_cancel && s.state.is_open() {
        let _ = write!(
            b,
            "<section class=\"danger\"><h2>Cancel</h2><form method=\"post\" action=\"/studies/{p}/cancel\" \
             id=\"cancel-form\" data-study=\"{name}\"><p>Unfinished jobs become cancelled; done ones \
             are kept. Type the study's name to confirm: <input name=\"confirm\" autocomplete=\"off\" \
             required> <button type=\"submit\">cancel study</button></p></form></section>",
            p = escape(&path_segment(&s.name)),
        );
    }
    b.push_str("<ol id=\"update-log\" hidden></ol>");
    let attrs = format!(
        " data-page=\"study\" data-study=\"{name}\" data-events=\"{ev}\" \
         data-report=\"/studies/{p}/report\" data-finished=\"{fin}\"",
        ev = escape(&d.links.events),
        p = escape(&path_segment(&s.name)),
        fin = s.finished_jobs(),
    );
    layout(&s.name, &attrs, &b)
}

fn failure_rows(d: &StudyDetail) -> String {
    let mut b = String::new();
    if d.failure_groups.is_empty() {
        b.push_str("<tr><td colspan=\"3\">none</td></tr>");
    }
    for g in &d.failure_groups {
        let idx = if g.first_index == g.last_index {
            g.first_index.to_string()
        } else {
            format!("{} … {}", g.first_index, g.last_index)
        };
        let _ = write!(
            b,
            "<tr><td>{}</td><td>{idx}</td><td class=\"msg\">{}</td></tr>",
            g.count,
            escape(&g.message)
        );
    }
    b
}

fn worker_rows(d: &StudyDetail) -> String {
    let mut b = String::new();
    if d.workers.is_empty() {
        b.push_str("<tr><td colspan=\"7\">none yet</td></tr>");
    }
    for w in &d.workers {
        let _ = write!(
            b,
            "<tr><td><a href=\"/workers/{p}\">{id}</a></td><td>{name}</td><td>{done}</td>\
             <td>{fail}</td><td>{leases}</td><td>{now}</td><td>{last}</td></tr>",
            p = escape(&path_segment(&w.worker)),
            id = escape(&w.worker),
            name = escape(&w.name),
            done = w.done,
            fail = w.failures,
            leases = w.leases,
            now = w.leased_now,
            last = fmt_time(w.last_lease_at),
        );
    }
    b
}

/// The report fragment: the kind's table (marked partial while jobs are open) and plots.
pub(crate) fn report(name: &str, r: &ReportView) -> String {
    let mut b = String::new();
    let fraction = if r.job_count == 0 {
        1.0
    } else {
        r.finished as f64 / r.job_count as f64
    };
    if r.state == StudyState::Active {
        let _ = write!(
            b,
            "<p class=\"partial\" data-fraction=\"{fraction:.4}\">partial: {} of {} jobs finished \
             ({:.1} %); the table changes as jobs finish</p>",
            r.finished,
            r.job_count,
            fraction * 100.0
        );
    } else {
        let _ = write!(
            b,
            "<p class=\"final\" data-fraction=\"{fraction:.4}\">{} study: {} of {} jobs finished</p>",
            r.state, r.finished, r.job_count
        );
    }
    let _ = write!(b, "<pre class=\"report\">{}</pre>", escape(&r.text));
    if let Some(n) = &r.plots_note {
        let _ = write!(b, "<p class=\"note\">{}</p>", escape(n));
    }
    if !r.plots.is_empty() {
        b.push_str("<div class=\"plots\">");
        for p in &r.plots {
            let url = format!("/studies/{}/plots/{}", path_segment(name), path_segment(p));
            let _ = write!(
                b,
                "<figure><a href=\"{u}\"><img src=\"{u}\" alt=\"{a}\" loading=\"lazy\"></a>\
                 <figcaption>{a}</figcaption></figure>",
                u = escape(&url),
                a = escape(p)
            );
        }
        b.push_str("</div>");
    }
    b
}

/// `/workers/{id}`.
pub(crate) fn worker(w: &WorkerDetail) -> String {
    let i = &w.worker;
    let mut b = String::new();
    let _ = write!(
        b,
        "<h1>worker {id}</h1><p>name <b>{name}</b> · {th} threads · kinds {kinds} · \
         {state} (last seen {seen}) · holds {held} jobs · registered {reg}</p>",
        id = escape(&i.id),
        name = escape(&i.name),
        th = i.threads,
        kinds = if i.kinds.is_empty() {
            "any".into()
        } else {
            escape(&i.kinds.join(", "))
        },
        state = if i.live { "live" } else { "gone" },
        seen = fmt_time(Some(i.last_seen)),
        held = i.leased_now,
        reg = fmt_time(Some(i.registered_at)),
    );
    b.push_str(
        "<h2>Studies it ran jobs of</h2><table><thead><tr><th>study</th><th>done</th>\
         <th>failed attempts</th><th>leases</th><th>holds</th><th>last lease</th></tr></thead><tbody>",
    );
    if w.studies.is_empty() {
        b.push_str("<tr><td colspan=\"6\">none</td></tr>");
    }
    for s in &w.studies {
        let _ = write!(
            b,
            "<tr><td><a href=\"/studies/{p}\">{n}</a></td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td></tr>",
            s.done,
            s.failures,
            s.leases,
            s.leased_now,
            fmt_time(s.last_lease_at),
            p = escape(&path_segment(&s.study)),
            n = escape(&s.study),
        );
    }
    b.push_str("</tbody></table>");
    let _ = write!(
        b,
        "<p class=\"links\"><a href=\"/api/workers/{}\">API</a></p>",
        escape(&path_segment(&i.id))
    );
    layout(&format!("worker {}", i.id), " data-page=\"worker\"", &b)
}

/// After a cancel.
pub(crate) fn cancelled(name: &str, n: u64) -> String {
    layout(
        name,
        "",
        &format!(
            "<h1>cancelled {n}</h1><p>study <b>{n}</b>: {jobs} unfinished jobs cancelled; done \
             jobs are kept.</p><p><a href=\"/studies/{p}\">back to the study</a></p>",
            n = escape(name),
            jobs = n,
            p = escape(&path_segment(name)),
        ),
    )
}

/// An error page.
pub(crate) fn error_page(code: StatusCode, msg: &str) -> String {
    layout(
        code.as_str(),
        "",
        &format!(
            "<h1>{}</h1><p class=\"msg\">{}</p><p><a href=\"/\">all studies</a></p>",
            escape(&code.to_string()),
            escape(msg)
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_quotes() {
        assert_eq!(
            escape("<script>alert('x') & \"y\"</script>"),
            "&lt;script&gt;alert(&#39;x&#39;) &amp; &quot;y&quot;&lt;/script&gt;"
        );
    }

    #[test]
    fn path_segments_are_percent_encoded() {
        assert_eq!(path_segment("a b/<c>"), "a%20b%2F%3Cc%3E");
        assert_eq!(path_segment("my-study_1.x"), "my-study_1.x");
    }
}
