//! `glass bench <stage>`: timings of the real code paths, each next to its anchor (Open3D,
//! OpenCV, PyTorch) measured in the same run when that anchor is importable.
//!
//! Output: a human table, or with `--json` one object per line per measurement:
//! `{"name": "normals_k30_1M", "ours_ms": 2650.0, "anchor": "open3d", "anchor_ms": 5300.0, "speedup": 2.0}`
//! (speedup = anchor_ms / ours_ms; anchor fields null when the anchor is absent).

pub mod data;
pub mod geometry;
pub mod model;
pub mod pnp;
pub mod synth;
pub mod train;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

/// Options shared by every bench stage.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchOptions {
    /// Print one JSON object per measurement instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Skip the anchors (Open3D, OpenCV) even when they are importable.
    #[arg(long)]
    pub no_anchor: bool,
    /// Python interpreter used for anchors (default: $GLASS_PYTHON, then
    /// ~/.cache/glass/anchors/bin/python, then python3).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Run only the smaller sizes (quick check; the full run includes 1M-point clouds).
    #[arg(long)]
    pub quick: bool,
}

/// One line of bench output.
#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    pub name: String,
    pub ours_ms: f64,
    pub anchor: Option<String>,
    pub anchor_ms: Option<f64>,
    pub speedup: Option<f64>,
    /// Extra figures (errors, counts, peak memory ...), flattened into the JSON object.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl Measurement {
    pub fn new(name: impl Into<String>, ours_ms: f64) -> Self {
        Self {
            name: name.into(),
            ours_ms,
            anchor: None,
            anchor_ms: None,
            speedup: None,
            extra: Default::default(),
        }
    }

    /// Sets the anchor time; the speedup is anchor_ms / ours_ms.
    pub fn with_anchor(mut self, anchor: &str, anchor_ms: Option<f64>) -> Self {
        if let Some(ms) = anchor_ms {
            self.anchor = Some(anchor.to_owned());
            self.anchor_ms = Some(ms);
            self.speedup = Some(ms / self.ours_ms);
        }
        self
    }

    pub fn with_extra(mut self, key: &str, value: impl Into<serde_json::Value>) -> Self {
        self.extra.insert(key.to_owned(), value.into());
        self
    }
}

/// Prints measurements as a table (or JSON lines) as they come.
pub struct Reporter {
    json: bool,
    header_done: bool,
}

impl Reporter {
    pub fn new(json: bool) -> Self {
        Self {
            json,
            header_done: false,
        }
    }

    pub fn report(&mut self, m: &Measurement) -> Result<()> {
        let mut out = std::io::stdout().lock();
        if self.json {
            writeln!(out, "{}", serde_json::to_string(m)?)?;
        } else {
            if !self.header_done {
                writeln!(
                    out,
                    "{:<28} {:>12} {:>10} {:>12} {:>9}  extra",
                    "measurement", "ours ms", "anchor", "anchor ms", "speedup"
                )?;
                self.header_done = true;
            }
            let fmt = |x: Option<f64>, p: usize| x.map_or("-".to_owned(), |v| format!("{v:.p$}"));
            let extra: Vec<String> = m.extra.iter().map(|(k, v)| format!("{k}={v}")).collect();
            writeln!(
                out,
                "{:<28} {:>12.2} {:>10} {:>12} {:>9}  {}",
                m.name,
                m.ours_ms,
                m.anchor.as_deref().unwrap_or("-"),
                fmt(m.anchor_ms, 2),
                fmt(m.speedup, 2),
                extra.join(" ")
            )?;
        }
        out.flush()?;
        Ok(())
    }
}

/// Median wall time in ms of `runs` calls of `f` (after one untimed warm-up call).
/// Returns the median and the last result.
pub fn time_median<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut last = f();
    let mut times = Vec::with_capacity(runs.max(1));
    for _ in 0..runs.max(1) {
        let start = Instant::now();
        last = f();
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    (median(&mut times), last)
}

/// Median of a slice (sorted in place); NaN-free input expected.
pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

/// The Python interpreter for anchors: --python, $GLASS_PYTHON, ~/.cache/glass/anchors, python3.
pub fn python_for_anchors(opts: &BenchOptions) -> PathBuf {
    if let Some(p) = &opts.python {
        return p.clone();
    }
    if let Some(p) = std::env::var_os("GLASS_PYTHON") {
        return PathBuf::from(p);
    }
    if let Some(home) = std::env::var_os("HOME") {
        let p = Path::new(&home).join(".cache/glass/anchors/bin/python");
        if p.exists() {
            return p;
        }
    }
    PathBuf::from("python3")
}

/// Whether `python` can import every module in `modules`.
pub fn python_has(python: &Path, modules: &[&str]) -> bool {
    let code = modules
        .iter()
        .map(|m| format!("import {m}"))
        .collect::<Vec<_>>()
        .join("; ");
    Command::new(python)
        .args(["-c", &code])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// Runs an anchor script (its source text, usually `include_str!` of scripts/anchors/*.py) with
/// `args`; the script prints one JSON object on its last stdout line, which is returned.
pub fn run_python_anchor(
    python: &Path,
    script: &str,
    args: &[String],
) -> Result<serde_json::Value> {
    let mut file = tempfile::Builder::new()
        .prefix("glass-anchor-")
        .suffix(".py")
        .tempfile()
        .context("creating a temporary anchor script")?;
    file.write_all(script.as_bytes())?;
    let output = Command::new(python)
        .arg(file.path())
        .args(args)
        .output()
        .with_context(|| format!("running the anchor with {}", python.display()))?;
    if !output.status.success() {
        bail!(
            "anchor script failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let last = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .context("the anchor printed nothing")?;
    serde_json::from_str(last).with_context(|| format!("the anchor printed no JSON: {last}"))
}
