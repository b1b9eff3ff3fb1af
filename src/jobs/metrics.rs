//! Prometheus histograms kept in memory: cumulative buckets per label set, rendered as text exposition.
//! Small and lock-based: observations are per request or per stage, never in a hot loop.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;

pub struct Histogram {
    bounds: Vec<f64>,
    series: Mutex<BTreeMap<String, Series>>,
}

#[derive(Clone)]
struct Series {
    counts: Vec<u64>,
    sum: f64,
    count: u64,
}

impl Histogram {
    /// `bounds` are the upper bucket bounds, ascending; `+Inf` is implied.
    pub fn new(bounds: &[f64]) -> Histogram {
        Histogram {
            bounds: bounds.to_vec(),
            series: Mutex::new(BTreeMap::new()),
        }
    }

    /// `labels` is the label set as Prometheus writes it, e.g. `stage="pose"`.
    pub fn observe(&self, labels: &str, value: f64) {
        let Ok(mut series) = self.series.lock() else {
            return;
        };
        let s = series.entry(labels.to_string()).or_insert_with(|| Series {
            counts: vec![0; self.bounds.len()],
            sum: 0.0,
            count: 0,
        });
        for (c, b) in s.counts.iter_mut().zip(&self.bounds) {
            if value <= *b {
                *c += 1;
            }
        }
        s.sum += value;
        s.count += 1;
    }

    pub fn render(&self, name: &str, help: &str, out: &mut String) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        let Ok(series) = self.series.lock() else {
            return;
        };
        for (labels, s) in series.iter() {
            let sep = if labels.is_empty() { "" } else { "," };
            for (c, b) in s.counts.iter().zip(&self.bounds) {
                let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"{b}\"}} {c}");
            }
            let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {}", s.count);
            let _ = writeln!(out, "{name}_sum{{{labels}}} {}", s.sum);
            let _ = writeln!(out, "{name}_count{{{labels}}} {}", s.count);
        }
    }
}

/// A label value escaped as the text format requires.
pub fn label_value(v: &str) -> String {
    v.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_cumulative() {
        let h = Histogram::new(&[0.1, 1.0]);
        h.observe("stage=\"pose\"", 0.05);
        h.observe("stage=\"pose\"", 0.5);
        h.observe("stage=\"pose\"", 5.0);
        let mut out = String::new();
        h.render("x_seconds", "test", &mut out);
        assert!(out.contains("x_seconds_bucket{stage=\"pose\",le=\"0.1\"} 1\n"));
        assert!(out.contains("x_seconds_bucket{stage=\"pose\",le=\"1\"} 2\n"));
        assert!(out.contains("x_seconds_bucket{stage=\"pose\",le=\"+Inf\"} 3\n"));
        assert!(out.contains("x_seconds_sum{stage=\"pose\"} 5.55\n"));
        assert!(out.contains("x_seconds_count{stage=\"pose\"} 3\n"));
        assert_eq!(label_value("a\"b"), "a\\\"b");
    }
}
