//! Per-scene means and the macro average over scenes, rendered as the GLASS paper's per-scene
//! tables (markdown), JSON and CSV.
//!
//! Aggregation as eval.py: per scene, the mean of PIR / IR / FMR / RR over its pairs and the
//! mean and median of RRE / RTE over its registered pairs; the overall row is the mean over
//! scenes of those per-scene values (so the overall "median RRE" is a mean of medians).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::{PairMetrics, RegistrationErrors};

/// The aggregated metrics of one scene (or of the macro average). Ratios are in [0, 1];
/// `None` where nothing was measured (no pair with patch data, no registered pair).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneMetrics {
    pub scene: String,
    pub pairs: usize,
    pub registered_pairs: usize,
    /// PIR, eval.py definition (ground-truth list membership, both overlaps > 0).
    pub pir_gt_membership: Option<f64>,
    /// PIR, paper definition (min overlap > 0.3).
    pub pir_min_overlap_0p3: Option<f64>,
    /// IR (5 cm).
    pub inlier_ratio: f64,
    /// FMR (IR >= 0.1).
    pub feature_matching_recall: f64,
    /// RR (RMSE < 0.1 m).
    pub registration_recall: f64,
    /// Geodesic RRE over the registered pairs, degrees.
    pub rre_mean_deg: Option<f64>,
    pub rre_median_deg: Option<f64>,
    /// GLASS paper RRE (sum of |Euler xzy angles|) over the registered pairs, degrees.
    pub rre_euler_sum_mean_deg: Option<f64>,
    pub rre_euler_sum_median_deg: Option<f64>,
    /// RTE over the registered pairs, metres.
    pub rte_mean_m: Option<f64>,
    pub rte_median_m: Option<f64>,
}

impl SceneMetrics {
    /// Aggregates the pairs of one scene (pairs of other scenes are not filtered out).
    pub fn from_pairs(scene: &str, pairs: &[&PairMetrics]) -> Self {
        let mean_of = |values: Vec<f64>| mean(&values);
        let registered: Vec<_> = pairs
            .iter()
            .filter(|p| p.registered())
            .filter_map(|p| p.registration)
            .collect();
        let fraction = |flag: fn(&PairMetrics) -> bool| {
            mean_of(
                pairs
                    .iter()
                    .map(|p| if flag(p) { 1.0 } else { 0.0 })
                    .collect(),
            )
            .unwrap_or(0.0)
        };
        Self {
            scene: scene.to_owned(),
            pairs: pairs.len(),
            registered_pairs: registered.len(),
            pir_gt_membership: mean_of(
                pairs
                    .iter()
                    .filter_map(|p| p.pir.map(|r| r.gt_membership))
                    .collect(),
            ),
            pir_min_overlap_0p3: mean_of(
                pairs
                    .iter()
                    .filter_map(|p| p.pir.map(|r| r.min_overlap_0p3))
                    .collect(),
            ),
            inlier_ratio: mean_of(pairs.iter().map(|p| p.inlier_ratio).collect()).unwrap_or(0.0),
            feature_matching_recall: fraction(PairMetrics::feature_matched),
            registration_recall: fraction(PairMetrics::registered),
            rre_mean_deg: mean_of(registered.iter().map(|r| r.rre_deg).collect()),
            rre_median_deg: median(registered.iter().map(|r| r.rre_deg).collect()),
            rre_euler_sum_mean_deg: mean_of(
                registered.iter().map(|r| r.rre_euler_sum_deg).collect(),
            ),
            rre_euler_sum_median_deg: median(
                registered.iter().map(|r| r.rre_euler_sum_deg).collect(),
            ),
            rte_mean_m: mean_of(registered.iter().map(|r| r.rte_m).collect()),
            rte_median_m: median(registered.iter().map(|r| r.rte_m).collect()),
        }
    }

    /// The macro average: the mean over scenes of every per-scene value (optional values over
    /// the scenes that have them); `pairs` and `registered_pairs` are totals.
    pub fn macro_average(label: &str, scenes: &[SceneMetrics]) -> Self {
        let avg = |f: fn(&SceneMetrics) -> Option<f64>| {
            mean(&scenes.iter().filter_map(f).collect::<Vec<_>>())
        };
        Self {
            scene: label.to_owned(),
            pairs: scenes.iter().map(|s| s.pairs).sum(),
            registered_pairs: scenes.iter().map(|s| s.registered_pairs).sum(),
            pir_gt_membership: avg(|s| s.pir_gt_membership),
            pir_min_overlap_0p3: avg(|s| s.pir_min_overlap_0p3),
            inlier_ratio: avg(|s| Some(s.inlier_ratio)).unwrap_or(0.0),
            feature_matching_recall: avg(|s| Some(s.feature_matching_recall)).unwrap_or(0.0),
            registration_recall: avg(|s| Some(s.registration_recall)).unwrap_or(0.0),
            rre_mean_deg: avg(|s| s.rre_mean_deg),
            rre_median_deg: avg(|s| s.rre_median_deg),
            rre_euler_sum_mean_deg: avg(|s| s.rre_euler_sum_mean_deg),
            rre_euler_sum_median_deg: avg(|s| s.rre_euler_sum_median_deg),
            rte_mean_m: avg(|s| s.rte_mean_m),
            rte_median_m: avg(|s| s.rte_median_m),
        }
    }
}

fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// numpy's median: the middle value, or the mean of the two middle values.
fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// What one fixed pose scores over all pairs (for the identity: the fragment's frame taken as
/// the camera's, which benchmarks built from nearby RGB-D frames come close to): the bar a
/// matcher has to clear. Medians are over every pair, registered or not.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FixedPoseBaseline {
    pub pairs: usize,
    /// RR in [0, 1] (RMSE < 0.1 m).
    pub registration_recall: f64,
    pub rre_median_deg: f64,
    pub rte_median_m: f64,
}

impl FixedPoseBaseline {
    /// The baseline of the per-pair errors of the fixed pose, `None` without pairs.
    pub fn of(errors: &[RegistrationErrors]) -> Option<Self> {
        let rre = median(errors.iter().map(|e| e.rre_deg).collect())?;
        let rte = median(errors.iter().map(|e| e.rte_m).collect())?;
        let registered = errors.iter().filter(|e| e.is_registered()).count();
        Some(Self {
            pairs: errors.len(),
            registration_recall: registered as f64 / errors.len() as f64,
            rre_median_deg: rre,
            rte_median_m: rte,
        })
    }
}

/// Per-scene metrics (scenes in name order) and their macro average.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationReport {
    pub scenes: Vec<SceneMetrics>,
    /// The mean over scenes (labelled "Mean", as the paper's last column).
    pub mean: SceneMetrics,
}

/// One row of the rendered tables: label and how to format a scene's value.
struct Row {
    label: &'static str,
    csv: &'static str,
    value: fn(&SceneMetrics) -> Option<f64>,
    /// Multiplier for display (100 for percentages).
    scale: f64,
    decimals: usize,
}

const ROWS: [Row; 12] = [
    Row {
        label: "Pairs",
        csv: "pairs",
        value: |s| Some(s.pairs as f64),
        scale: 1.0,
        decimals: 0,
    },
    Row {
        label: "PIR (%, in GT list: both overlaps > 0; eval.py)",
        csv: "pir_gt_membership",
        value: |s| s.pir_gt_membership,
        scale: 100.0,
        decimals: 1,
    },
    Row {
        label: "PIR (%, min overlap > 0.3; paper)",
        csv: "pir_min_overlap_0p3",
        value: |s| s.pir_min_overlap_0p3,
        scale: 100.0,
        decimals: 1,
    },
    Row {
        label: "Inlier Ratio (%, 5 cm)",
        csv: "inlier_ratio",
        value: |s| Some(s.inlier_ratio),
        scale: 100.0,
        decimals: 1,
    },
    Row {
        label: "Feature Matching Recall (%, IR >= 0.1)",
        csv: "feature_matching_recall",
        value: |s| Some(s.feature_matching_recall),
        scale: 100.0,
        decimals: 1,
    },
    Row {
        label: "Registration Recall (%, RMSE < 0.1 m)",
        csv: "registration_recall",
        value: |s| Some(s.registration_recall),
        scale: 100.0,
        decimals: 1,
    },
    Row {
        label: "RRE mean (deg, geodesic)",
        csv: "rre_mean_deg",
        value: |s| s.rre_mean_deg,
        scale: 1.0,
        decimals: 3,
    },
    Row {
        label: "RRE median (deg, geodesic)",
        csv: "rre_median_deg",
        value: |s| s.rre_median_deg,
        scale: 1.0,
        decimals: 3,
    },
    Row {
        label: "RRE mean (deg, sum of abs Euler xzy; GLASS paper)",
        csv: "rre_euler_sum_mean_deg",
        value: |s| s.rre_euler_sum_mean_deg,
        scale: 1.0,
        decimals: 3,
    },
    Row {
        label: "RRE median (deg, sum of abs Euler xzy; GLASS paper)",
        csv: "rre_euler_sum_median_deg",
        value: |s| s.rre_euler_sum_median_deg,
        scale: 1.0,
        decimals: 3,
    },
    Row {
        label: "RTE mean (m)",
        csv: "rte_mean_m",
        value: |s| s.rte_mean_m,
        scale: 1.0,
        decimals: 3,
    },
    Row {
        label: "RTE median (m)",
        csv: "rte_median_m",
        value: |s| s.rte_median_m,
        scale: 1.0,
        decimals: 3,
    },
];

impl EvaluationReport {
    /// Groups the pairs by scene and aggregates them.
    pub fn from_pairs(pairs: &[PairMetrics]) -> Self {
        let mut by_scene: BTreeMap<&str, Vec<&PairMetrics>> = BTreeMap::new();
        for pair in pairs {
            by_scene.entry(pair.scene.as_str()).or_default().push(pair);
        }
        let scenes: Vec<SceneMetrics> = by_scene
            .iter()
            .map(|(scene, pairs)| SceneMetrics::from_pairs(scene, pairs))
            .collect();
        let mean = SceneMetrics::macro_average("Mean", &scenes);
        Self { scenes, mean }
    }

    fn columns(&self) -> impl Iterator<Item = &SceneMetrics> {
        self.scenes.iter().chain(std::iter::once(&self.mean))
    }

    /// The paper's layout: one column per scene plus "Mean", one row per metric; "-" where a
    /// value is missing.
    pub fn to_markdown(&self) -> String {
        let mut out = String::new();
        let header: Vec<&str> = self.columns().map(|s| s.scene.as_str()).collect();
        let _ = writeln!(out, "| Metric | {} |", header.join(" | "));
        let _ = writeln!(out, "|---|{}", "---:|".repeat(header.len()));
        for row in &ROWS {
            let cells: Vec<String> = self
                .columns()
                .map(|s| match (row.value)(s) {
                    Some(v) if v.is_finite() => format!("{:.*}", row.decimals, v * row.scale),
                    _ => "-".to_owned(),
                })
                .collect();
            let _ = writeln!(out, "| {} | {} |", row.label, cells.join(" | "));
        }
        out
    }

    /// One line per scene plus "Mean"; ratios as fractions in [0, 1] (not percent), full
    /// precision, empty cells where a value is missing.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("scene,registered_pairs");
        for row in &ROWS {
            let _ = write!(out, ",{}", row.csv);
        }
        out.push('\n');
        for s in self.columns() {
            let _ = write!(out, "{},{}", csv_field(&s.scene), s.registered_pairs);
            for row in &ROWS {
                match (row.value)(s) {
                    Some(v) if v.is_finite() => {
                        let _ = write!(out, ",{v}");
                    }
                    _ => out.push(','),
                }
            }
            out.push('\n');
        }
        out
    }

    /// Pretty JSON of the whole report (the serde form: `scenes` and `mean`).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("the report holds only numbers and strings")
    }
}

/// Quotes a CSV field when it holds a separator, a quote or a line break.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}
