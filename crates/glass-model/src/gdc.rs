//! GLASS's Graph Distribution Consistency (paper §"Graph Distribution Consistency Module").
//!
//! The fine matches are keypoints with known partners. Per modality a k-NN graph joins every
//! match to its k nearest matches (2D on pixel coordinates, 3D on point coordinates; the node
//! itself included), LightGAT aggregates the graph neighbours' features, and a gated MLP mixes
//! the aggregate with the original feature. L_C compares the self-similarity matrices of the
//! normalised refined features of the two modalities ([`consistency_loss`]).
//!
//! At inference the refined features re-score the matches (cosine of the refined pair), which
//! is how GDC "refines the confidence ranking among candidate matches". With `gat` off the
//! features pass unchanged (ablation rows M4, M7: L_C on the original features).
//!
//! Weight names: `gdc.{img,pcd}_gat.{query,key,value}`, `gdc.{img,pcd}_gate`.

use glass_geometry::knn::{KdTree2, KdTree3};
use tch::nn::Path;
use tch::{Kind, Tensor};

use crate::config::{ConsistencyReduction, GdcConfig};
use crate::error::{input_err, Result};
use crate::layers::linear::Linear;
use crate::layers::{gather_rows, l2_normalize};

/// LightGAT: scaled dot-product attention of every node over its graph neighbours.
#[derive(Debug)]
pub struct LightGat {
    query: Linear,
    key: Linear,
    value: Linear,
}

impl LightGat {
    /// Features of width `dim`.
    pub fn new(p: &Path, dim: i64) -> Self {
        Self {
            query: Linear::new(&(p / "query"), dim, dim),
            key: Linear::new(&(p / "key"), dim, dim),
            value: Linear::new(&(p / "value"), dim, dim),
        }
    }

    /// `feats (m, d)`, `neighbours (m, k)` int64 -> (aggregate `(m, d)`, attention `(m, k)`;
    /// every attention row sums to 1).
    pub fn forward(&self, feats: &Tensor, neighbours: &Tensor) -> (Tensor, Tensor) {
        let d = feats.size()[1];
        let q = self.query.forward(feats); // (m, d)
        let k = gather_rows(&self.key.forward(feats), neighbours); // (m, k, d)
        let v = gather_rows(&self.value.forward(feats), neighbours); // (m, k, d)
        let logits =
            (k * q.unsqueeze(1)).sum_dim_intlist(2, false, Kind::Float) / (d as f64).sqrt();
        let attention = logits.softmax(1, Kind::Float); // (m, k)
        let aggregate = (v * attention.unsqueeze(2)).sum_dim_intlist(1, false, Kind::Float);
        (aggregate, attention)
    }
}

/// Gated fusion: `g = sigmoid(W [f, a] + b)`, output `g * a + (1 - g) * f`.
#[derive(Debug)]
pub struct GatedFusion {
    gate: Linear,
}

impl GatedFusion {
    /// Features of width `dim`.
    pub fn new(p: &Path, dim: i64) -> Self {
        Self {
            gate: Linear::new(p, 2 * dim, dim),
        }
    }

    /// `original (m, d)`, `aggregate (m, d)` -> `(m, d)`.
    pub fn forward(&self, original: &Tensor, aggregate: &Tensor) -> Tensor {
        let g = self
            .gate
            .forward(&Tensor::cat(&[original, aggregate], 1))
            .sigmoid();
        &g * aggregate + (1.0 - &g) * original
    }
}

/// The matched keypoints of both modalities, row `i` of each being one match.
#[derive(Debug)]
pub struct MatchedKeypoints<'a> {
    /// `(m, d)` image features of the matched pixels.
    pub img_feats: &'a Tensor,
    /// `(m, d)` point features of the matched points.
    pub pcd_feats: &'a Tensor,
    /// `m` pixel coordinates `(u, v)` = (column, row).
    pub pixels_uv: &'a [[f32; 2]],
    /// `m` point coordinates, m.
    pub points_m: &'a [[f32; 3]],
}

/// Refined features of the matches.
#[derive(Debug)]
pub struct RefinedKeypoints {
    /// `(m, d)` refined image features.
    pub img_feats: Tensor,
    /// `(m, d)` refined point features.
    pub pcd_feats: Tensor,
}

/// The GDC module.
#[derive(Debug)]
pub struct Gdc {
    k: usize,
    refine: Option<[(LightGat, GatedFusion); 2]>,
}

impl Gdc {
    /// Weights under `p` (`gdc` in the model) for fine features of width `dim`.
    pub fn new(p: &Path, config: &GdcConfig, dim: i64) -> Self {
        let refine = config.gat.then(|| {
            [
                (
                    LightGat::new(&(p / "img_gat"), dim),
                    GatedFusion::new(&(p / "img_gate"), dim),
                ),
                (
                    LightGat::new(&(p / "pcd_gat"), dim),
                    GatedFusion::new(&(p / "pcd_gate"), dim),
                ),
            ]
        });
        Self {
            k: config.k,
            refine,
        }
    }

    /// The refined features of the matches (unchanged copies without LightGAT).
    pub fn refine(&self, keypoints: &MatchedKeypoints) -> Result<RefinedKeypoints> {
        let m = keypoints.pixels_uv.len();
        let sizes = [keypoints.img_feats.size(), keypoints.pcd_feats.size()];
        if keypoints.points_m.len() != m || sizes.iter().any(|s| s.len() != 2 || s[0] != m as i64) {
            return Err(input_err(format!(
                "GDC needs as many pixels, points and feature rows: {m} pixels, {} points, \
                 features {:?} and {:?}",
                keypoints.points_m.len(),
                sizes[0],
                sizes[1]
            )));
        }
        let Some([(img_gat, img_gate), (pcd_gat, pcd_gate)]) = &self.refine else {
            return Ok(RefinedKeypoints {
                img_feats: keypoints.img_feats.shallow_clone(),
                pcd_feats: keypoints.pcd_feats.shallow_clone(),
            });
        };
        if m == 0 {
            return Ok(RefinedKeypoints {
                img_feats: keypoints.img_feats.shallow_clone(),
                pcd_feats: keypoints.pcd_feats.shallow_clone(),
            });
        }
        let device = keypoints.img_feats.device();
        let img_graph = knn_graph_2d(keypoints.pixels_uv, self.k)?.to_device(device);
        let pcd_graph = knn_graph_3d(keypoints.points_m, self.k)?.to_device(device);
        let (img_agg, _) = img_gat.forward(keypoints.img_feats, &img_graph);
        let (pcd_agg, _) = pcd_gat.forward(keypoints.pcd_feats, &pcd_graph);
        Ok(RefinedKeypoints {
            img_feats: img_gate.forward(keypoints.img_feats, &img_agg),
            pcd_feats: pcd_gate.forward(keypoints.pcd_feats, &pcd_agg),
        })
    }
}

fn graph_tensor(indices: Vec<u32>, m: usize, k: usize) -> Tensor {
    let flat: Vec<i64> = indices.into_iter().map(i64::from).collect();
    Tensor::from_slice(&flat).view([m as i64, k as i64])
}

/// `(m, min(k, m))` int64: the nearest matches of every match in pixel space, itself first.
pub fn knn_graph_2d(pixels_uv: &[[f32; 2]], k: usize) -> Result<Tensor> {
    let k = k.min(pixels_uv.len());
    let table = KdTree2::new(pixels_uv)
        .and_then(|tree| tree.knn_self(k))
        .map_err(|e| input_err(format!("GDC 2D graph: {e}")))?;
    Ok(graph_tensor(table.indices, pixels_uv.len(), k))
}

/// `(m, min(k, m))` int64: the nearest matches of every match in 3D, itself first.
pub fn knn_graph_3d(points_m: &[[f32; 3]], k: usize) -> Result<Tensor> {
    let k = k.min(points_m.len());
    let table = KdTree3::new(points_m)
        .and_then(|tree| tree.knn_self(k))
        .map_err(|e| input_err(format!("GDC 3D graph: {e}")))?;
    Ok(graph_tensor(table.indices, points_m.len(), k))
}

/// `L_C = ||S_I - S_P||_F^2` with `S = f f^T` of the L2-normalised `(m, d)` features of the
/// two modalities (divided by `m^2` with [`ConsistencyReduction::Mean`]). 0 for identical
/// features; 0 for fewer than 2 matches.
pub fn consistency_loss(
    img_feats: &Tensor,
    pcd_feats: &Tensor,
    reduction: ConsistencyReduction,
) -> Tensor {
    let m = img_feats.size()[0];
    if m < 2 {
        return (img_feats.sum(Kind::Float) + pcd_feats.sum(Kind::Float)) * 0.0;
    }
    let fi = l2_normalize(img_feats, 1);
    let fp = l2_normalize(pcd_feats, 1);
    let diff = fi.matmul(&fi.transpose(0, 1)) - fp.matmul(&fp.transpose(0, 1));
    let sum = diff.square().sum(Kind::Float);
    match reduction {
        ConsistencyReduction::Sum => sum,
        ConsistencyReduction::Mean => sum / ((m * m) as f64),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn cpu() -> (Kind, Device) {
        (Kind::Float, Device::Cpu)
    }

    #[test]
    fn consistency_loss_is_zero_for_identical_features_and_positive_otherwise() {
        let f = Tensor::randn([10, 8], cpu());
        let same = consistency_loss(&f, &f, ConsistencyReduction::Sum).double_value(&[]);
        assert!(same.abs() < 1e-9, "{same}");
        // Scale does not matter (the features are normalised).
        let scaled = consistency_loss(&f, &(&f * 3.0), ConsistencyReduction::Mean);
        assert!(scaled.double_value(&[]).abs() < 1e-9);
        let g = Tensor::randn([10, 8], cpu());
        let sum = consistency_loss(&f, &g, ConsistencyReduction::Sum).double_value(&[]);
        let mean = consistency_loss(&f, &g, ConsistencyReduction::Mean).double_value(&[]);
        assert!(sum > 0.0);
        assert!((sum / 100.0 - mean).abs() < 1e-6);
        let one = consistency_loss(
            &f.narrow(0, 0, 1),
            &g.narrow(0, 0, 1),
            ConsistencyReduction::Sum,
        );
        assert_eq!(one.double_value(&[]), 0.0);
    }

    #[test]
    fn consistency_loss_by_hand() {
        // Two matches: image features orthogonal (S_I = I), point features equal (S_P = 1).
        let fi = Tensor::from_slice(&[1.0f32, 0.0, 0.0, 1.0]).view([2, 2]);
        let fp = Tensor::from_slice(&[1.0f32, 0.0, 1.0, 0.0]).view([2, 2]);
        let sum = consistency_loss(&fi, &fp, ConsistencyReduction::Sum).double_value(&[]);
        assert!((sum - 2.0).abs() < 1e-6, "{sum}");
    }

    #[test]
    fn light_gat_attention_sums_to_one_over_the_neighbours() {
        crate::layers::init::seed(5);
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let gat = LightGat::new(&(vs.root() / "gat"), 8);
        let feats = Tensor::randn([20, 8], cpu());
        let points: Vec<[f32; 3]> = (0..20)
            .map(|i| [i as f32 * 0.1, (i % 3) as f32, 0.0])
            .collect();
        let graph = knn_graph_3d(&points, 8).unwrap();
        assert_eq!(graph.size(), [20, 8]);
        // The node itself is its first neighbour.
        let first: Vec<i64> = Vec::try_from(graph.select(1, 0)).unwrap();
        assert_eq!(first, (0..20).collect::<Vec<i64>>());
        let (agg, attention) = gat.forward(&feats, &graph);
        assert_eq!(agg.size(), [20, 8]);
        let sums = attention.sum_dim_intlist(1, false, Kind::Float);
        assert!((sums - 1.0).abs().max().double_value(&[]) < 1e-6);
        assert!(attention.min().double_value(&[]) >= 0.0);
    }

    #[test]
    fn refine_keeps_shapes_handles_small_sets_and_is_identity_without_gat() {
        crate::layers::init::seed(6);
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let config = GdcConfig {
            enabled: true,
            ..GdcConfig::default()
        };
        let gdc = Gdc::new(&(vs.root() / "gdc"), &config, 4);
        let pixels = [[0.0f32, 0.0], [5.0, 1.0], [9.0, 3.0]];
        let points = [[0.0f32, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.1, 1.0]];
        let fi = Tensor::randn([3, 4], cpu());
        let fp = Tensor::randn([3, 4], cpu());
        let keypoints = MatchedKeypoints {
            img_feats: &fi,
            pcd_feats: &fp,
            pixels_uv: &pixels,
            points_m: &points,
        };
        let refined = gdc.refine(&keypoints).unwrap();
        assert_eq!(refined.img_feats.size(), [3, 4]);
        assert_eq!(refined.pcd_feats.size(), [3, 4]);
        let no_gat = Gdc::new(
            &(vs.root() / "gdc2"),
            &GdcConfig {
                gat: false,
                ..config.clone()
            },
            4,
        );
        let same = no_gat.refine(&keypoints).unwrap();
        assert_eq!(same.img_feats, fi);
        let bad = MatchedKeypoints {
            pixels_uv: &pixels[..2],
            ..keypoints
        };
        assert!(gdc.refine(&bad).is_err());
    }

    #[test]
    fn warmup_is_off_then_ramps_then_full() {
        let c = GdcConfig::default();
        assert_eq!(c.warmup_factor(0.0), 0.0);
        assert_eq!(c.warmup_factor(9.99), 0.0);
        assert_eq!(c.warmup_factor(10.0), 0.0);
        assert!((c.warmup_factor(15.0) - 0.5).abs() < 1e-12);
        assert_eq!(c.warmup_factor(20.0), 1.0);
        assert_eq!(c.warmup_factor(100.0), 1.0);
        let instant = GdcConfig {
            warmup_start_epoch: 5.0,
            warmup_end_epoch: 5.0,
            ..c
        };
        assert_eq!(instant.warmup_factor(4.9), 0.0);
        assert_eq!(instant.warmup_factor(5.0), 1.0);
    }
}
