//! `<out>/index.html`: the run on one page, to open in a browser (no network, no script but
//! the one that checks its own images): per scenario the summary table, the fixation line, the
//! requirement verdicts, the plots (the PNGs of its folder, by relative path), the failed trials
//! with their causes, and the provenance (cradle version, command line, every FMU's SHA-256 and
//! GUID from run.json).

use std::fmt::Write as _;
use std::path::Path;

use master::report::ScenarioResult;
use master::requirements::{Judgement, Requirements};

fn esc(s: &str) -> String {
    quick_xml::escape::escape(s).into_owned()
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "–".into()
    }
}

/// The plots a scenario folder may hold, with their captions.
const PLOTS: [(&str, &str); 3] = [
    (
        "fig7-3_boxplots.png",
        "3D errors per correction iteration (Fig. 7-3)",
    ),
    (
        "fig7-4_exceedance.png",
        "Probability of exceeding an error (Fig. 7-4)",
    ),
    (
        "fig7-8_clamping_force.png",
        "Mean clamping force per iteration (Fig. 7-8)",
    ),
];

/// Failed trials listed per scenario (the rest are counted).
const MAX_LISTED: usize = 50;

/// The page for `results`, written into `out` (the scenario folders are its subfolders).
pub fn page(
    results: &[ScenarioResult],
    verdicts: Option<(&Requirements, &[Judgement])>,
    command_line: &str,
    out: &Path,
) -> String {
    let mut h = String::new();
    h.push_str(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>cradle results</title>\n<style>\n\
         body { font-family: sans-serif; margin: 2em; max-width: 72em; color: #222; }\n\
         table { border-collapse: collapse; margin: 0.5em 0 1em; }\n\
         th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: right; }\n\
         th { background: #eee; }\n td.l, th.l { text-align: left; }\n\
         .pass { color: #070; font-weight: bold; } .fail { color: #b00; font-weight: bold; }\n\
         .na { color: #777; } img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }\n\
         code { font-size: 90%; } section { border-top: 2px solid #ccc; margin-top: 2em; }\n\
         </style>\n</head>\n<body data-images=\"pending\">\n",
    );
    let _ = writeln!(
        h,
        "<h1>cradle results</h1>\n<p>cradle {} &middot; <code>{}</code></p>",
        esc(master::report::VERSION),
        esc(command_line)
    );
    // The overview: one row per scenario.
    h.push_str("<table>\n<tr><th class=\"l\">scenario</th><th>trials</th><th>failed</th><th>rot. p95 [deg]</th><th>trans. p95 [mm]</th><th class=\"l\">requirements</th></tr>\n");
    for r in results {
        let last = r
            .summary
            .iter()
            .rfind(|x| x.iteration + 1 == r.scenario.iterations);
        let verdict = verdicts.map_or(String::new(), |(_, js)| {
            let of: Vec<&Judgement> = js
                .iter()
                .filter(|j| j.scenario == r.scenario.name)
                .collect();
            let failed = of
                .iter()
                .filter(|j| j.verdict == master::requirements::Verdict::Fail)
                .count();
            if failed > 0 {
                format!(
                    "<span class=\"fail\">FAIL</span> ({failed} of {})",
                    of.len()
                )
            } else {
                "<span class=\"pass\">PASS</span>".to_string()
            }
        });
        let _ = writeln!(
            h,
            "<tr><td class=\"l\"><a href=\"#{n}\">{n}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{verdict}</td></tr>",
            r.tally.total,
            r.tally.failed,
            last.map_or("–".into(), |x| num(x.rotation_p95_deg, 3)),
            last.map_or("–".into(), |x| num(x.translation_p95_mm, 3)),
            n = esc(&r.scenario.name),
        );
    }
    h.push_str("</table>\n<p>p95 after the last correction of the last fraction, over the successful trials and the ROIs.</p>\n");
    for r in results {
        scenario(&mut h, r, verdicts, out);
    }
    // Marks the page when every image has loaded (a check for tools that open it headless).
    h.push_str(
        "<script>\nwindow.addEventListener('load', function () {\n\
         var bad = Array.prototype.filter.call(document.images, function (i) { return !(i.complete && i.naturalWidth > 0); });\n\
         bad.forEach(function (i) { console.error('missing image: ' + i.getAttribute('src')); });\n\
         document.body.setAttribute('data-images', bad.length ? 'missing ' + bad.length : 'ok ' + document.images.length);\n\
         });\n</script>\n</body>\n</html>\n",
    );
    h
}

fn scenario(
    h: &mut String,
    r: &ScenarioResult,
    verdicts: Option<(&Requirements, &[Judgement])>,
    out: &Path,
) {
    let s = &r.scenario;
    let name = esc(&s.name);
    let _ = writeln!(
        h,
        "<section id=\"{name}\">\n<h2>{name}</h2>\n<p>{}</p>\n<p>{} trials, {} failed and excluded; {} iterations, {} fraction{}; row {} of <code>{}</code>; files in <a href=\"{name}/\"><code>{name}/</code></a>.</p>",
        esc(&s.description),
        r.tally.total,
        r.tally.failed,
        s.iterations,
        s.fractions,
        if s.fractions == 1 { "" } else { "s" },
        s.origin.line,
        esc(&s.origin.file.display().to_string()),
    );
    summary_table(h, r);
    if let Some(f) = &s.fixation {
        let (rot, tra, n) = r.tally.fixation();
        let _ = writeln!(
            h,
            "<p>Fixation test (Table 7-4): {} {:.2} N m, {n} trials: 1D RMS {} deg, {} mm.</p>",
            esc(f.moment.as_str()),
            f.magnitude,
            num(rot, 3),
            num(tra, 3)
        );
    }
    if let Some((reqs, js)) = verdicts {
        verdict_table(h, &s.name, reqs, js);
    }
    for (file, caption) in PLOTS {
        if out.join(&s.name).join(file).is_file() {
            let _ = writeln!(
                h,
                "<figure><img src=\"{name}/{file}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
                esc(caption),
                esc(caption)
            );
        }
    }
    failed_trials(h, r, &name);
    provenance(h, out, &s.name);
    h.push_str("</section>\n");
}

/// The scenario's summary.csv rows with trials, one per fraction and iteration.
fn summary_table(h: &mut String, r: &ScenarioResult) {
    h.push_str("<table>\n<tr><th>fraction</th><th>iteration</th><th>trials</th><th>rot. median</th><th>rms</th><th>p95 [deg]</th><th>trans. median</th><th>rms</th><th>p95 [mm]</th><th>aligned</th><th>force [N]</th><th>loop tries</th></tr>\n");
    for x in r.summary.iter().filter(|x| x.trials > 0) {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{} %</td><td>{}</td><td>{}</td></tr>",
            x.fraction,
            x.iteration,
            x.trials,
            num(x.rotation_median_deg, 3),
            num(x.rotation_rms_deg, 3),
            num(x.rotation_p95_deg, 3),
            num(x.translation_median_mm, 3),
            num(x.translation_rms_mm, 3),
            num(x.translation_p95_mm, 3),
            num(100.0 * x.success_share, 0),
            num(x.mean_force_n, 2),
            num(x.mean_loop_iterations, 1),
        );
    }
    h.push_str("</table>\n");
}

/// The requirements' verdicts on `scenario`.
fn verdict_table(h: &mut String, scenario: &str, reqs: &Requirements, js: &[Judgement]) {
    h.push_str("<table>\n<tr><th class=\"l\">requirement</th><th class=\"l\">text</th><th class=\"l\">at</th><th>value</th><th>threshold</th><th class=\"l\">verdict</th><th class=\"l\">source</th></tr>\n");
    for j in js.iter().filter(|j| j.scenario == scenario) {
        let Some(q) = reqs.rows.iter().find(|q| q.id == j.id) else {
            continue;
        };
        let class = match j.verdict {
            master::requirements::Verdict::Pass => "pass",
            master::requirements::Verdict::Fail => "fail",
            master::requirements::Verdict::NotApplicable => "na",
        };
        let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td class=\"l\">{} ({} {})</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td class=\"l {class}\">{}</td><td class=\"l\">{}</td></tr>",
                esc(&q.id),
                esc(&q.text),
                q.statistic.as_str(),
                q.quantity.as_str(),
                esc(&j.at),
                num(j.value, 3),
                q.threshold,
                j.verdict.as_str(),
                esc(&q.source)
            );
    }
    h.push_str("</table>\n");
}

/// The failed trials and their reasons, the first MAX_LISTED of them.
fn failed_trials(h: &mut String, r: &ScenarioResult, name: &str) {
    let failures = r.tally.failed_trials();
    if !failures.is_empty() {
        let _ = writeln!(h, "<h3>Failed trials ({})</h3>\n<ul>", failures.len());
        for f in failures.iter().take(MAX_LISTED) {
            let _ = writeln!(
                h,
                "<li>trial {}: {}</li>",
                f["trial"],
                esc(f["reason"].as_str().unwrap_or(""))
            );
        }
        if failures.len() > MAX_LISTED {
            let _ = writeln!(
                h,
                "<li>and {} more: see <code>{name}/run.json</code></li>",
                failures.len() - MAX_LISTED
            );
        }
        h.push_str("</ul>\n");
    }
}

/// Provenance, from run.json: the FMUs the scenario ran.
fn provenance(h: &mut String, out: &Path, scenario: &str) {
    let json: Option<serde_json::Value> =
        std::fs::read_to_string(out.join(scenario).join("run.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
    if let Some(fmus) = json.as_ref().and_then(|j| j["fmus"].as_array()) {
        h.push_str("<details><summary>FMUs (from run.json)</summary>\n<table>\n<tr><th class=\"l\">component</th><th class=\"l\">model</th><th class=\"l\">SHA-256</th><th class=\"l\">GUID</th></tr>\n");
        for f in fmus {
            let cell = |k: &str| esc(f[k].as_str().unwrap_or(""));
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\"><code>{}</code></td><td class=\"l\"><code>{}</code></td></tr>",
                cell("component"),
                cell("model_name"),
                cell("sha256"),
                cell("guid")
            );
        }
        h.push_str("</table>\n</details>\n");
    }
}

/// Writes `<out>/index.html` (atomically).
pub fn write(
    results: &[ScenarioResult],
    verdicts: Option<(&Requirements, &[Judgement])>,
    command_line: &str,
    out: &Path,
) -> std::io::Result<std::path::PathBuf> {
    let text = page(results, verdicts, command_line, out);
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".index.html.partial-{}-", std::process::id()))
        .tempfile_in(out)?;
    std::io::Write::write_all(&mut tmp, text.as_bytes())?;
    let path = out.join("index.html");
    fmi_import::csvio::persist_readable(tmp, &path)?;
    Ok(path)
}
