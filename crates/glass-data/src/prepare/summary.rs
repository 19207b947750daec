//! Pair statistics of a prepared benchmark: pairs per split and scene, overlap min / median /
//! max.

use std::collections::BTreeMap;

use serde::Serialize;

use super::manifest::PairRecord;
use super::source::Split;

/// Min, median and max of a set of overlap ratios.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OverlapStats {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

impl OverlapStats {
    /// The statistics of `values`, `None` when empty. The median of an even count is the mean
    /// of the two middle values.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        Some(Self {
            min: sorted[0],
            median,
            max: sorted[n - 1],
        })
    }
}

/// The pairs of one split.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitSummary {
    pub split: Split,
    pub pairs: usize,
    /// Pairs per scene name.
    pub pairs_per_scene: BTreeMap<String, usize>,
    pub overlap: Option<OverlapStats>,
}

/// What a preparation produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub fragments: usize,
    pub images: usize,
    /// Image-fragment pairs whose overlap was evaluated (within the fragment-gap window).
    pub candidate_pairs: usize,
    pub pairs: usize,
    pub splits: Vec<SplitSummary>,
    pub overlap: Option<OverlapStats>,
}

impl Summary {
    pub fn new(
        fragments: usize,
        images: usize,
        candidate_pairs: usize,
        pairs: &[PairRecord],
    ) -> Self {
        let splits = Split::ALL
            .iter()
            .map(|&split| {
                let of_split: Vec<&PairRecord> =
                    pairs.iter().filter(|p| p.split == split).collect();
                let mut pairs_per_scene = BTreeMap::new();
                for p in &of_split {
                    *pairs_per_scene.entry(p.scene_name.clone()).or_insert(0) += 1;
                }
                let overlaps: Vec<f64> = of_split.iter().map(|p| p.overlap).collect();
                SplitSummary {
                    split,
                    pairs: of_split.len(),
                    pairs_per_scene,
                    overlap: OverlapStats::of(&overlaps),
                }
            })
            .collect();
        let overlaps: Vec<f64> = pairs.iter().map(|p| p.overlap).collect();
        Self {
            fragments,
            images,
            candidate_pairs,
            pairs: pairs.len(),
            splits,
            overlap: OverlapStats::of(&overlaps),
        }
    }

    /// A plain-text table for a person.
    pub fn to_text(&self) -> String {
        let stats = |s: &Option<OverlapStats>| match s {
            Some(s) => format!(
                "overlap min {:.3} / median {:.3} / max {:.3}",
                s.min, s.median, s.max
            ),
            None => "no pairs".to_owned(),
        };
        let mut out = format!(
            "{} fragments, {} images, {} candidate pairs evaluated, {} pairs kept ({})\n",
            self.fragments,
            self.images,
            self.candidate_pairs,
            self.pairs,
            stats(&self.overlap)
        );
        for split in &self.splits {
            out.push_str(&format!(
                "{:<5} {:>6} pairs  {}\n",
                split.split.as_str(),
                split.pairs,
                stats(&split.overlap)
            ));
            for (scene, n) in &split.pairs_per_scene {
                out.push_str(&format!("      {n:>6}  {scene}\n"));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        let s = OverlapStats::of(&[0.9, 0.3, 0.5]).unwrap();
        assert_eq!((s.min, s.median, s.max), (0.3, 0.5, 0.9));
        assert_eq!(OverlapStats::of(&[0.4, 0.6]).unwrap().median, 0.5);
        assert!(OverlapStats::of(&[]).is_none());
    }
}
