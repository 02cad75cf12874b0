//! `report.html`: one self-contained page (inline SVG and CSS, no script, no network)
//! with the verdict, the tables, a latency timeline and a histogram per stage, and per
//! path a stacked bar of where a frame's end-to-end time goes, worst frames marked.

use std::fmt::Write;

use hdrhistogram::Histogram;

use crate::profile::{FrameBreakdown, PathProfile, ProfileReport, StageProfile};
use crate::recorder::FrameRecord;

/// Most points a timeline draws per series; longer runs are binned (each bin shows its
/// slowest frame, so no spike disappears).
const TIMELINE_POINTS: usize = 1200;

/// Histogram bars per stage.
const HISTOGRAM_BARS: usize = 48;

/// Colours of consecutive stages in the stacked bars (colour-blind safe palette).
const PALETTE: &[&str] = &[
    "#0072b2", "#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00", "#f0e442", "#000000",
];

/// What the page draws for one stage besides its report row.
pub struct Series<'a> {
    /// Per-frame records, in any order.
    pub records: &'a [FrameRecord],
    /// Processing time histogram, ns.
    pub processing: &'a Histogram<u64>,
}

/// The whole page. `series` is parallel to `report.stages`.
pub fn render(report: &ProfileReport, series: &[Series<'_>]) -> String {
    let mut out = String::with_capacity(256 * 1024);
    let title = format!("lidarflow profile: {}", esc(&report.run.graph));
    let _ = write!(
        out,
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\n<style>{CSS}</style></head><body>\n<h1>{title}</h1>\n"
    );
    verdict(&mut out, report);
    run_info(&mut out, report);
    stage_table(&mut out, report);
    path_table(&mut out, report);
    for (i, path) in report.paths.iter().enumerate() {
        let _ = write!(
            out,
            "<h2>Where a frame's time goes: {}</h2>\n<p class=\"note\">Each bar is one frame from the source's publish to the leaf's output; per stage the light part is waiting (queueing), the solid part processing. The worst frames are marked.</p>\n",
            esc(&path.nodes.join(" → "))
        );
        out.push_str(&stacked(path, i));
    }
    let t0 = series
        .iter()
        .flat_map(|s| s.records.iter().map(|r| r.done_ns))
        .min()
        .unwrap_or(0);
    let t1 = series
        .iter()
        .flat_map(|s| s.records.iter().map(|r| r.done_ns))
        .max()
        .unwrap_or(t0);
    for (stage, s) in report.stages.iter().zip(series) {
        let _ = write!(
            out,
            "<h2>{} <span class=\"kind\">({})</span></h2>\n<div class=\"row\">",
            esc(&stage.name),
            esc(&stage.kind)
        );
        out.push_str(&timeline(stage, s.records, t0, t1));
        out.push_str(&histogram(stage, s.processing));
        out.push_str("</div>\n");
        for line in &stage.diagnosis {
            let _ = writeln!(out, "<p class=\"diag\">{}</p>", esc(line));
        }
    }
    out.push_str("</body></html>\n");
    out
}

const CSS: &str = "body{font:14px/1.4 system-ui,sans-serif;margin:2em;color:#222;max-width:1200px}\
table{border-collapse:collapse;margin:1em 0}td,th{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right}\
td:first-child,th:first-child{text-align:left}.pass{background:#e6f4ea;border-left:6px solid #1e8e3e;padding:.6em 1em}\
.fail{background:#fce8e6;border-left:6px solid #d93025;padding:.6em 1em}.kind{color:#777;font-weight:normal}\
.row{display:flex;flex-wrap:wrap;gap:1em}.note{color:#555}.diag{color:#a50;margin:.2em 0}svg text{font:11px sans-serif}";

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn verdict(out: &mut String, r: &ProfileReport) {
    let v = &r.verdict;
    if v.passed {
        let _ = writeln!(
            out,
            "<div class=\"pass\"><b>Every budget held</b> (allowed miss fraction {:.2} %).</div>",
            v.allow_miss * 100.0
        );
    } else {
        let _ = write!(
            out,
            "<div class=\"fail\"><b>Budgets missed</b> (allowed miss fraction {:.2} %):<ul>",
            v.allow_miss * 100.0
        );
        for f in &v.failures {
            let _ = write!(out, "<li>{}</li>", esc(f));
        }
        out.push_str("</ul></div>\n");
    }
}

fn run_info(out: &mut String, r: &ProfileReport) {
    let m = &r.run.machine;
    let multiple = r
        .real_time_multiple
        .map_or(String::new(), |x| format!(" ({x:.1}x real time)"));
    let _ = writeln!(
        out,
        "<p>Graph <code>{}</code>, input <code>{}</code> at speed {}; {:.1} s, {} source frames, {:.1} frames/s{multiple}; stopped: {}.<br>\
         Machine: {} cores, {}, {} MB, kernel {}, cpuidle {}, CPU wake-up limit {}, SIMD {}; load {:.2} / {:.2} / {:.2} at start, {:.2} / {:.2} / {:.2} at end. lidarflow {}.</p>",
        esc(&r.run.graph_file),
        esc(&r.run.input),
        esc(&r.run.speed),
        r.run.duration_s,
        r.source_frames,
        r.frames_per_second,
        esc(&r.run.stopped),
        m.cores,
        esc(&m.cpu_model),
        m.memory_mb,
        esc(&m.kernel),
        esc(if m.cpuidle_driver.is_empty() {
            "unknown"
        } else {
            &m.cpuidle_driver
        }),
        m.cpu_latency_us
            .map_or_else(|| "none held".to_string(), |us| format!("{us} us")),
        esc(if m.simd.is_empty() { "unknown" } else { &m.simd }),
        m.load_at_start[0],
        m.load_at_start[1],
        m.load_at_start[2],
        m.load_at_end[0],
        m.load_at_end[1],
        m.load_at_end[2],
        esc(&r.run.version)
    );
}

fn ms(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.2}"))
}

fn stage_table(out: &mut String, r: &ProfileReport) {
    out.push_str("<h2>Stages</h2><table><tr><th>stage</th><th>kind</th><th>frames</th><th>p50 ms</th><th>p90</th><th>p99</th><th>p99.9</th><th>max</th><th>budget</th><th>misses</th><th>dropped</th><th>queue p50</th><th>queue p99</th><th>CPU s</th><th>CPU ms/frame</th><th>peak RSS MB</th></tr>\n");
    for s in &r.stages {
        let p = &s.processing;
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2}</td><td>{:.2}</td><td>{:.1}</td></tr>",
            esc(&s.name),
            esc(&s.kind),
            s.frames_out,
            p.p50_ms,
            p.p90_ms,
            p.p99_ms,
            p.p999_ms,
            p.max_ms,
            ms(s.budget_ms),
            s.misses,
            s.dropped,
            ms(s.queueing.as_ref().map(|q| q.p50_ms)),
            ms(s.queueing.as_ref().map(|q| q.p99_ms)),
            s.cpu_s,
            s.cpu_ms_per_frame,
            s.max_rss_mb
        );
    }
    out.push_str("</table>\n");
}

fn path_table(out: &mut String, r: &ProfileReport) {
    if r.paths.is_empty() {
        return;
    }
    out.push_str("<h2>End to end</h2><table><tr><th>path</th><th>frames</th><th>p50 ms</th><th>p90</th><th>p99</th><th>p99.9</th><th>max</th><th>budget</th><th>misses</th><th>never finished</th></tr>\n");
    for p in &r.paths {
        let e = &p.end_to_end;
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{:.2}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&p.nodes.join(" → ")),
            e.count,
            e.p50_ms,
            e.p90_ms,
            e.p99_ms,
            e.p999_ms,
            e.max_ms,
            ms(p.budget_ms),
            p.misses,
            p.lost
        );
    }
    out.push_str("</table>\n");
}

/// A "nice" axis maximum at or above `v`: 1, 2 or 5 times a power of ten.
fn nice_max(v: f64) -> f64 {
    if v.is_nan() || v <= 0.0 || !v.is_finite() {
        return 1.0;
    }
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|&m| m >= v)
        .unwrap_or(10.0 * p)
}

/// Processing (and queueing) per frame across the run, the budget as a red line.
fn timeline(stage: &StageProfile, records: &[FrameRecord], t0: u64, t1: u64) -> String {
    let (w, h, left, bottom) = (640.0, 220.0, 48.0, 28.0);
    let (pw, ph) = (w - left - 10.0, h - bottom - 10.0);
    let span_s = ((t1.saturating_sub(t0)) as f64 / 1e9).max(1e-3);
    let mut sorted: Vec<&FrameRecord> = records.iter().collect();
    sorted.sort_by_key(|r| r.done_ns);
    let bins = sorted.len().clamp(1, TIMELINE_POINTS);
    // Per bin: the slowest frame's processing and queueing.
    let mut points: Vec<(f64, f64, f64)> = Vec::with_capacity(bins);
    for b in 0..bins {
        let chunk = &sorted[b * sorted.len() / bins..(b + 1) * sorted.len() / bins];
        let Some(last) = chunk.last() else { continue };
        let proc_ms = chunk.iter().map(|r| r.processing_ns).max().unwrap_or(0) as f64 / 1e6;
        let queue_ms = chunk.iter().map(|r| r.queue_ns).max().unwrap_or(0) as f64 / 1e6;
        let t = last.done_ns.saturating_sub(t0) as f64 / 1e9;
        points.push((t, proc_ms, queue_ms));
    }
    let top = points
        .iter()
        .map(|p| p.1.max(p.2))
        .fold(stage.budget_ms.unwrap_or(0.0) * 1.1, f64::max);
    let y_max = nice_max(top);
    let x = |t: f64| left + t / span_s * pw;
    let y = |v: f64| 10.0 + ph - (v / y_max).min(1.0) * ph;
    let mut svg = format!(
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\"><title>{} latency timeline</title>\
         <rect x=\"{left}\" y=\"10\" width=\"{pw}\" height=\"{ph}\" fill=\"#fafafa\" stroke=\"#ccc\"/>",
        esc(&stage.name)
    );
    for i in 0..=4 {
        let v = y_max * f64::from(i) / 4.0;
        let _ = write!(
            svg,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            left - 4.0,
            y(v) + 4.0,
            trim(v)
        );
    }
    // Round seconds on the time axis: about five ticks at 1, 2 or 5 times a power of ten.
    let step = nice_max(span_s / 5.0);
    let mut t = 0.0;
    while t <= span_s + 1e-9 {
        let _ = write!(
            svg,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            x(t),
            h - 12.0,
            trim(t)
        );
        t += step;
    }
    let _ = write!(
        svg,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">s</text><text x=\"4\" y=\"20\">ms</text>",
        w - 10.0,
        h - 2.0
    );
    if stage.queueing.is_some() {
        svg.push_str(&polyline(points.iter().map(|p| (x(p.0), y(p.2))), "#aaa"));
    }
    svg.push_str(&polyline(
        points.iter().map(|p| (x(p.0), y(p.1))),
        "#0072b2",
    ));
    if let Some(b) = stage.budget_ms {
        let _ = write!(
            svg,
            "<line x1=\"{left}\" x2=\"{}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#d93025\" stroke-dasharray=\"6 3\"/>\
             <text x=\"{}\" y=\"{:.1}\" fill=\"#d93025\" text-anchor=\"end\">budget {b} ms</text>",
            left + pw,
            y(b),
            y(b),
            left + pw - 4.0,
            y(b) - 4.0
        );
    }
    let _ = write!(
        svg,
        "<text x=\"{}\" y=\"22\" fill=\"#0072b2\">processing</text>{}</svg>",
        left + 6.0,
        if stage.queueing.is_some() {
            format!(
                "<text x=\"{}\" y=\"22\" fill=\"#888\">queueing</text>",
                left + 80.0
            )
        } else {
            String::new()
        }
    );
    svg
}

fn polyline(points: impl Iterator<Item = (f64, f64)>, colour: &str) -> String {
    let mut d = String::new();
    for (x, y) in points {
        let _ = write!(d, "{x:.1},{y:.1} ");
    }
    format!("<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.2\" points=\"{d}\"/>")
}

/// A number for an axis label: no trailing zeros.
fn trim(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The processing-time distribution, linear bins up to the p99.9 (the rest in the
/// last bar), budget marked.
fn histogram(stage: &StageProfile, h: &Histogram<u64>) -> String {
    let (w, hh, left, bottom) = (420.0, 220.0, 40.0, 28.0);
    let (pw, ph) = (w - left - 10.0, hh - bottom - 10.0);
    let mut svg = format!(
        "<svg width=\"{w}\" height=\"{hh}\" viewBox=\"0 0 {w} {hh}\" role=\"img\"><title>{} processing histogram</title>\
         <rect x=\"{left}\" y=\"10\" width=\"{pw}\" height=\"{ph}\" fill=\"#fafafa\" stroke=\"#ccc\"/>",
        esc(&stage.name)
    );
    if h.is_empty() {
        svg.push_str("<text x=\"60\" y=\"100\">no frames</text></svg>");
        return svg;
    }
    let hi_ms = (h.value_at_quantile(0.999) as f64 / 1e6)
        .max(stage.budget_ms.unwrap_or(0.0) * 1.05)
        .max(1e-3);
    let x_max = nice_max(hi_ms);
    let bar_ns = (x_max * 1e6 / HISTOGRAM_BARS as f64).max(1.0);
    let mut counts = [0u64; HISTOGRAM_BARS];
    for v in h.iter_recorded() {
        let bin = ((v.value_iterated_to() as f64 / bar_ns) as usize).min(HISTOGRAM_BARS - 1);
        counts[bin] += v.count_at_value();
    }
    let most = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let bw = pw / HISTOGRAM_BARS as f64;
    for (i, &c) in counts.iter().enumerate() {
        if c == 0 {
            continue;
        }
        let bh = c as f64 / most * ph;
        let _ = write!(
            svg,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{bh:.1}\" fill=\"#0072b2\"><title>{c} frames</title></rect>",
            left + i as f64 * bw,
            10.0 + ph - bh,
            (bw - 0.5).max(0.5)
        );
    }
    for i in 0..=4 {
        let v = x_max * f64::from(i) / 4.0;
        let _ = write!(
            svg,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            left + v / x_max * pw,
            hh - 12.0,
            trim(v)
        );
    }
    let _ = write!(
        svg,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">ms</text><text x=\"4\" y=\"20\">frames</text>",
        w - 10.0,
        hh - 2.0
    );
    if let Some(b) = stage.budget_ms {
        let bx = left + (b / x_max).min(1.0) * pw;
        let _ = write!(
            svg,
            "<line x1=\"{bx:.1}\" x2=\"{bx:.1}\" y1=\"10\" y2=\"{}\" stroke=\"#d93025\" stroke-dasharray=\"6 3\"/>",
            10.0 + ph
        );
    }
    svg.push_str("</svg>");
    svg
}

/// One bar per breakdown row (mean, p50, p90, p99, worst 1-5).
fn stacked(path: &PathProfile, _index: usize) -> String {
    let rows = &path.breakdown;
    if rows.is_empty() {
        return "<p class=\"note\">No frame passed every stage of this path.</p>".to_string();
    }
    let (label_w, bar_h, gap) = (150.0, 18.0, 6.0);
    let width = 1000.0;
    let pw = width - label_w - 90.0;
    let total = |r: &FrameBreakdown| {
        r.parts
            .iter()
            .map(|p| p.queue_ms + p.processing_ms)
            .sum::<f64>()
            .max(r.age_ms)
    };
    let top = nice_max(
        rows.iter()
            .map(total)
            .fold(path.budget_ms.unwrap_or(0.0), f64::max),
    );
    let height = 30.0 + rows.len() as f64 * (bar_h + gap) + 30.0;
    let mut svg = format!(
        "<svg width=\"{width}\" height=\"{height}\" viewBox=\"0 0 {width} {height}\" role=\"img\"><title>end-to-end breakdown to {}</title>",
        esc(&path.leaf)
    );
    // Legend.
    let mut lx = label_w;
    for (k, part) in rows[0].parts.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let _ = write!(
            svg,
            "<rect x=\"{lx}\" y=\"4\" width=\"12\" height=\"12\" fill=\"{c}\"/><text x=\"{}\" y=\"14\">{}</text>",
            lx + 16.0,
            esc(&part.stage)
        );
        lx += 30.0 + 7.0 * part.stage.len() as f64;
    }
    for (i, r) in rows.iter().enumerate() {
        let y = 30.0 + i as f64 * (bar_h + gap);
        let worst = r.label.starts_with("worst");
        let label = if r.label == "mean" {
            "mean frame".to_string()
        } else {
            format!("{} (#{})", r.label, r.sequence)
        };
        let _ = write!(
            svg,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\"{}>{}</text>",
            label_w - 6.0,
            y + 13.0,
            if worst {
                " fill=\"#d93025\" font-weight=\"bold\""
            } else {
                ""
            },
            esc(&label)
        );
        let mut x = label_w;
        for (k, part) in r.parts.iter().enumerate() {
            let c = PALETTE[k % PALETTE.len()];
            let qw = part.queue_ms / top * pw;
            let ww = part.processing_ms / top * pw;
            let _ = write!(
                svg,
                "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{qw:.2}\" height=\"{bar_h}\" fill=\"{c}\" fill-opacity=\"0.3\"><title>{}: waited {:.3} ms</title></rect>\
                 <rect x=\"{:.1}\" y=\"{y:.1}\" width=\"{ww:.2}\" height=\"{bar_h}\" fill=\"{c}\"><title>{}: processing {:.3} ms</title></rect>",
                esc(&part.stage),
                part.queue_ms,
                x + qw,
                esc(&part.stage),
                part.processing_ms
            );
            x += qw + ww;
        }
        let _ = write!(
            svg,
            "<text x=\"{:.1}\" y=\"{:.1}\">{:.2} ms</text>",
            x + 4.0,
            y + 13.0,
            r.age_ms
        );
        if worst {
            let _ = write!(
                svg,
                "<rect x=\"{}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{}\" fill=\"none\" stroke=\"#d93025\"/>",
                label_w - 1.0,
                y - 1.0,
                x - label_w + 2.0,
                bar_h + 2.0
            );
        }
    }
    let axis_y = 30.0 + rows.len() as f64 * (bar_h + gap) + 12.0;
    for i in 0..=5 {
        let v = top * f64::from(i) / 5.0;
        let _ = write!(
            svg,
            "<text x=\"{:.1}\" y=\"{axis_y:.1}\" text-anchor=\"middle\">{} ms</text>",
            label_w + v / top * pw,
            trim(v)
        );
    }
    if let Some(b) = path.budget_ms {
        let bx = label_w + (b / top).min(1.0) * pw;
        let _ = write!(
            svg,
            "<line x1=\"{bx:.1}\" x2=\"{bx:.1}\" y1=\"24\" y2=\"{:.1}\" stroke=\"#d93025\" stroke-dasharray=\"6 3\"/><text x=\"{bx:.1}\" y=\"{:.1}\" fill=\"#d93025\" text-anchor=\"middle\">budget</text>",
            axis_y - 10.0,
            axis_y + 14.0
        );
    }
    svg.push_str("</svg>");
    svg
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn nice_axis_maxima() {
        assert_eq!(nice_max(0.0), 1.0);
        assert_eq!(nice_max(f64::NAN), 1.0);
        assert_eq!(nice_max(3.2), 5.0);
        assert_eq!(nice_max(2.2), 2.5);
        assert_eq!(nice_max(12.0), 20.0);
        assert!((nice_max(0.07) - 0.1).abs() < 1e-12);
        assert_eq!(trim(2.500), "2.5");
        assert_eq!(esc("<a&\"b\">"), "&lt;a&amp;&quot;b&quot;&gt;");
    }
}
