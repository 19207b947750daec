//! The point backbone: 2D3D-MATR's KPConv-FPN (`point_backbone.py: PointBackbone`) on the
//! 4-stage graph pyramid. For base width `c` (64) and stage radius / sigma `r_i`, `s_i`
//! (6.25 / 12.5 / 25 / 50 cm and 5 / 10 / 20 / 40 cm):
//!
//! | block | points | width |
//! |---|---|---|
//! | `encoder1_1` KPConvBlock(in -> c), `encoder1_2` Res(c -> 2c) at r_0 | N0 | 2c |
//! | `encoder2_1` Res strided (subsampling 0) at r_0, `encoder2_2` (-> 4c), `encoder2_3` at r_1 | N1 | 4c |
//! | `encoder3_*` likewise, r_1 then r_2 | N2 | 8c |
//! | `encoder4_*` likewise, r_2 then r_3 | N3 | 16c: coarse |
//! | `decoder3` interp(N3 -> N2) ++ enc3 -> Unary(24c -> 8c) | N2 | 8c |
//! | `decoder2` interp ++ enc2 -> Unary(12c -> 4c) | N1 | 4c |
//! | `decoder1` interp ++ enc1 -> Unary(6c -> 2c), `out_proj` Linear(2c -> out) | N0 | out: fine |

use glass_geometry::knn::KdTree3;
use glass_geometry::normals::{estimate_normals_with_tree, NeighbourhoodSize, NormalsConfig};
use glass_geometry::pyramid::{GraphPyramid, NeighbourTable};
use tch::nn::Path;
use tch::{Device, Kind, Tensor};

use crate::config::{LgeConfig, PointBackboneConfig};
use crate::error::{input_err, Result};
use crate::layers::kpconv::{knn_interpolate, KpBlockSpec, KpConvBlock, KpResidualBlock};
use crate::layers::linear::{Linear, UnaryBlock};

/// Number of graph-pyramid stages the backbone is built for.
pub const NUM_STAGES: usize = 4;

/// The graph pyramid as tensors: the stage points and the three kinds of index tables.
#[derive(Debug)]
pub struct PointPyramid {
    /// `points[i]`: `(N_i, 3)` float, stage `i` (stage 0 = the input cloud), m.
    pub points: Vec<Tensor>,
    /// `neighbours[i]`: `(N_i, H)` int64, stage `i` among stage `i`, pad `N_i`.
    pub neighbours: Vec<Tensor>,
    /// `subsampling[i]`: `(N_{i+1}, H)` int64, stage `i + 1` among stage `i`, pad `N_i`.
    pub subsampling: Vec<Tensor>,
    /// `upsampling[i]`: `(N_i, H)` int64, stage `i` among stage `i + 1`, pad `N_{i+1}`.
    pub upsampling: Vec<Tensor>,
    /// `(N_3, 3)` float unit normals of the coarse nodes (GLASS's LGE; see
    /// [`coarse_node_normals`]), `None` for 2D3D-MATR.
    pub coarse_normals: Option<Tensor>,
}

/// Estimated bytes the point backbone's KPConv layers need on `pyramid`: each layer of `M`
/// queries with `H` neighbours, `K` kernel points and `C` input channels holds about
/// `4 M H (5 K + C)` bytes of transient tensors (kernel offsets, distances, influences, gathered
/// features). Inference needs the largest layer at a time; training keeps every layer's for the
/// backward pass, so the sum. An estimate for guarding allocations, not an exact figure.
pub fn kpconv_memory_estimate_bytes(
    config: &PointBackboneConfig,
    pyramid: &PointPyramid,
    training: bool,
) -> u64 {
    let c = config.init_dim as u64;
    let k = config.kernel_size as u64;
    let width = |t: &Tensor| t.size().get(1).copied().unwrap_or(0) as u64;
    let n = |i: usize| pyramid.len(i) as u64;
    // (queries, neighbour-table width, input channels) per KPConv, in the order of the encoder:
    // encoder1_1 and the three blocks of every later stage (bottlenecks are out / 4 wide).
    let mut layers = vec![
        (n(0), width(&pyramid.neighbours[0]), config.input_dim as u64),
        (n(0), width(&pyramid.neighbours[0]), c / 2),
    ];
    for stage in 1..NUM_STAGES {
        let bottleneck = (c << stage) / 2; // (2c * 2^stage) / 4 of the stage's output width
        layers.push((
            n(stage),
            width(&pyramid.subsampling[stage - 1]),
            bottleneck / 2,
        ));
        layers.push((n(stage), width(&pyramid.neighbours[stage]), bottleneck));
        layers.push((n(stage), width(&pyramid.neighbours[stage]), bottleneck));
    }
    let bytes = layers
        .iter()
        .map(|&(m, h, c_in)| 4 * m * h * (5 * k + c_in));
    if training {
        bytes.sum()
    } else {
        bytes.max().unwrap_or(0)
    }
}

/// GLASS's Point Normal Estimation Unit at the coarse nodes: PCA normals of the stage-0 points
/// over their `normal_k` nearest neighbours (or the paper's adaptive k), oriented towards the
/// cloud frame's origin (the sensor of a fragment fused in its first camera's frame); each
/// stage-3 node takes the normal of its nearest stage-0 point. `(N_3,)` unit normals.
pub fn coarse_node_normals(pyramid: &GraphPyramid, config: &LgeConfig) -> Result<Vec<[f32; 3]>> {
    let geometry = |e: glass_geometry::GeometryError| input_err(format!("point normals: {e}"));
    let (stage0, nodes) = match (pyramid.points.first(), pyramid.points.last()) {
        (Some(s0), Some(s3)) if pyramid.points.len() == NUM_STAGES => (s0, s3),
        _ => {
            return Err(input_err(format!(
                "point normals need a {NUM_STAGES}-stage pyramid, found {} stages",
                pyramid.points.len()
            )))
        }
    };
    let neighbours = if config.adaptive_k {
        NeighbourhoodSize::GLASS_ADAPTIVE
    } else {
        NeighbourhoodSize::Fixed(config.normal_k)
    };
    let normals_config = NormalsConfig {
        neighbours,
        viewpoint_m: Some([0.0; 3]),
    };
    let tree = KdTree3::new(stage0).map_err(geometry)?;
    let normals = estimate_normals_with_tree(&tree, &normals_config).map_err(geometry)?;
    let nearest = tree.knn_batch(nodes, 1).map_err(geometry)?;
    Ok(nearest
        .indices
        .iter()
        .map(|&i| normals.normals[i as usize])
        .collect())
}

fn table_tensor(table: &NeighbourTable, device: Device) -> Tensor {
    Tensor::from_slice(&table.indices)
        .view([table.n_queries as i64, table.width as i64])
        .to_device(device)
}

impl PointPyramid {
    /// From glass-geometry's pyramid. Errors unless it has [`NUM_STAGES`] stages.
    pub fn from_graph(pyramid: &GraphPyramid, device: Device) -> Result<Self> {
        let points = pyramid
            .points
            .iter()
            .map(|stage| {
                let flat: Vec<f32> = stage.iter().flatten().copied().collect();
                Tensor::from_slice(&flat)
                    .view([stage.len() as i64, 3])
                    .to_device(device)
            })
            .collect();
        let tables = |t: &[NeighbourTable]| t.iter().map(|t| table_tensor(t, device)).collect();
        Self::new(
            points,
            tables(&pyramid.neighbours),
            tables(&pyramid.subsampling),
            tables(&pyramid.upsampling),
        )
    }

    /// From tensors (e.g. the reference's own tables), after checking every shape, kind and
    /// index range, so that a bad table is an error here and not a libtorch abort later.
    pub fn new(
        points: Vec<Tensor>,
        neighbours: Vec<Tensor>,
        subsampling: Vec<Tensor>,
        upsampling: Vec<Tensor>,
    ) -> Result<Self> {
        let pyramid = Self {
            points,
            neighbours,
            subsampling,
            upsampling,
            coarse_normals: None,
        };
        pyramid.validate()?;
        Ok(pyramid)
    }

    /// This pyramid with the coarse-node normals `(N_3,)` (see [`coarse_node_normals`]).
    pub fn with_coarse_normals(mut self, normals: &[[f32; 3]]) -> Result<Self> {
        if normals.len() as i64 != self.len(NUM_STAGES - 1) {
            return Err(input_err(format!(
                "{} coarse-node normals for {} coarse nodes",
                normals.len(),
                self.len(NUM_STAGES - 1)
            )));
        }
        let flat: Vec<f32> = normals.iter().flatten().copied().collect();
        let device = self.points[0].device();
        self.coarse_normals = Some(
            Tensor::from_slice(&flat)
                .view([normals.len() as i64, 3])
                .to_device(device),
        );
        Ok(self)
    }

    /// Number of points of stage `stage`.
    pub fn len(&self, stage: usize) -> i64 {
        self.points[stage].size()[0]
    }

    fn validate(&self) -> Result<()> {
        if self.points.len() != NUM_STAGES
            || self.neighbours.len() != NUM_STAGES
            || self.subsampling.len() != NUM_STAGES - 1
            || self.upsampling.len() != NUM_STAGES - 1
        {
            return Err(input_err(format!(
                "the point backbone needs a {NUM_STAGES}-stage pyramid, found {} stages, {} / {} / {} tables",
                self.points.len(),
                self.neighbours.len(),
                self.subsampling.len(),
                self.upsampling.len()
            )));
        }
        for (i, p) in self.points.iter().enumerate() {
            let s = p.size();
            if s.len() != 2 || s[1] != 3 || s[0] == 0 || p.kind() != Kind::Float {
                return Err(input_err(format!(
                    "stage {i} points must be non-empty (N, 3) float, found {s:?} {:?}",
                    p.kind()
                )));
            }
        }
        let check = |name: &str, i: usize, t: &Tensor, rows: i64, support: i64| -> Result<()> {
            let s = t.size();
            let ok = s.len() == 2 && s[0] == rows && t.kind() == Kind::Int64;
            if !ok {
                return Err(input_err(format!(
                    "{name}[{i}] must be ({rows}, H) int64, found {s:?} {:?}",
                    t.kind()
                )));
            }
            if t.numel() > 0 {
                let (lo, hi) = (t.min().int64_value(&[]), t.max().int64_value(&[]));
                if lo < 0 || hi > support {
                    return Err(input_err(format!(
                        "{name}[{i}] holds index {} outside 0..={support} (pad = {support})",
                        if lo < 0 { lo } else { hi }
                    )));
                }
            }
            Ok(())
        };
        for i in 0..NUM_STAGES {
            check(
                "neighbours",
                i,
                &self.neighbours[i],
                self.len(i),
                self.len(i),
            )?;
        }
        for i in 0..NUM_STAGES - 1 {
            check(
                "subsampling",
                i,
                &self.subsampling[i],
                self.len(i + 1),
                self.len(i),
            )?;
            check(
                "upsampling",
                i,
                &self.upsampling[i],
                self.len(i),
                self.len(i + 1),
            )?;
        }
        Ok(())
    }
}

/// The backbone's outputs.
#[derive(Debug)]
pub struct PointFeatures {
    /// `(N3, 16c)`: `encoder4_3`, the input of the point tokens.
    pub coarse: Tensor,
    /// `(N2, 8c)`: `decoder3`.
    pub latent_s3: Tensor,
    /// `(N1, 4c)`: `decoder2`.
    pub latent_s2: Tensor,
    /// `(N0, out)`: `out_proj`, the fine features (before L2 normalisation).
    pub fine: Tensor,
}

/// The KPConv-FPN point backbone.
#[derive(Debug)]
pub struct PointBackbone {
    encoder1_1: KpConvBlock,
    /// `[encoder1_2]`, `[encoder2_1..3]`, `[encoder3_1..3]`, `[encoder4_1..3]`.
    encoders: Vec<Vec<KpResidualBlock>>,
    decoder3: UnaryBlock,
    decoder2: UnaryBlock,
    decoder1: UnaryBlock,
    out_proj: Linear,
    input_dim: i64,
}

impl PointBackbone {
    /// Weights under `p` (`pcd_backbone` in the model).
    pub fn new(p: &Path, config: &PointBackboneConfig) -> Result<Self> {
        let c = config.init_dim;
        let k = config.kernel_size;
        let spec = |stage: usize, in_dim: i64, out_dim: i64, strided: bool| KpBlockSpec {
            in_dim,
            out_dim,
            kernel_size: k,
            radius: config.radius_m(stage),
            sigma: config.sigma_m(stage),
            strided,
        };
        let res = |name: &str, s: KpBlockSpec| KpResidualBlock::new(&(p / name), s);
        let encoders = vec![
            vec![res("encoder1_2", spec(0, c, 2 * c, false))?],
            vec![
                res("encoder2_1", spec(0, 2 * c, 2 * c, true))?,
                res("encoder2_2", spec(1, 2 * c, 4 * c, false))?,
                res("encoder2_3", spec(1, 4 * c, 4 * c, false))?,
            ],
            vec![
                res("encoder3_1", spec(1, 4 * c, 4 * c, true))?,
                res("encoder3_2", spec(2, 4 * c, 8 * c, false))?,
                res("encoder3_3", spec(2, 8 * c, 8 * c, false))?,
            ],
            vec![
                res("encoder4_1", spec(2, 8 * c, 8 * c, true))?,
                res("encoder4_2", spec(3, 8 * c, 16 * c, false))?,
                res("encoder4_3", spec(3, 16 * c, 16 * c, false))?,
            ],
        ];
        Ok(Self {
            encoder1_1: KpConvBlock::new(
                &(p / "encoder1_1"),
                config.input_dim,
                c,
                k,
                config.radius_m(0),
                config.sigma_m(0),
            )?,
            encoders,
            decoder3: UnaryBlock::new(&(p / "decoder3"), 24 * c, 8 * c, true)?,
            decoder2: UnaryBlock::new(&(p / "decoder2"), 12 * c, 4 * c, true)?,
            decoder1: UnaryBlock::new(&(p / "decoder1"), 6 * c, 2 * c, true)?,
            out_proj: Linear::new(&(p / "out_proj"), 2 * c, config.output_dim),
            input_dim: config.input_dim,
        })
    }

    /// `feats (N0, in)` (all ones in 2D3D-MATR) on `pyramid` -> the four feature sets.
    pub fn forward(&self, feats: &Tensor, pyramid: &PointPyramid) -> Result<PointFeatures> {
        let s = feats.size();
        if s.len() != 2 || s[0] != pyramid.len(0) || s[1] != self.input_dim {
            return Err(input_err(format!(
                "point features must be ({}, {}), found {s:?}",
                pyramid.len(0),
                self.input_dim
            )));
        }
        let pts = &pyramid.points;
        let f1 = self
            .encoder1_1
            .forward(&pts[0], &pts[0], feats, &pyramid.neighbours[0]);
        let f1 = self.encoders[0][0].forward(&pts[0], &pts[0], &f1, &pyramid.neighbours[0]);
        let f2 = self.encode_stage(1, &f1, pyramid);
        let f3 = self.encode_stage(2, &f2, pyramid);
        let f4 = self.encode_stage(3, &f3, pyramid);

        // decoder_i(cat([interp(coarse), skip])), the interpolation (linear in the rows) taking
        // the decoder's product first: on the coarse rows, and fewer channels to move.
        let up = |i: usize| {
            move |x: &Tensor| knn_interpolate(&pts[i], &pts[i + 1], x, &pyramid.upsampling[i])
        };
        let latent_s3 = self.decoder3.forward_mapped_cat(&f4, &f3, up(2));
        let latent_s2 = self.decoder2.forward_mapped_cat(&latent_s3, &f2, up(1));
        let latent_s1 = self.decoder1.forward_mapped_cat(&latent_s2, &f1, up(0));
        Ok(PointFeatures {
            coarse: f4,
            latent_s3,
            latent_s2,
            fine: self.out_proj.forward(&latent_s1),
        })
    }

    /// Stage `stage >= 1`: the strided block from stage `stage - 1`, then two blocks at `stage`.
    fn encode_stage(&self, stage: usize, feats: &Tensor, pyramid: &PointPyramid) -> Tensor {
        let pts = &pyramid.points;
        let blocks = &self.encoders[stage];
        let x = blocks[0].forward(
            &pts[stage],
            &pts[stage - 1],
            feats,
            &pyramid.subsampling[stage - 1],
        );
        let x = blocks[1].forward(&pts[stage], &pts[stage], &x, &pyramid.neighbours[stage]);
        blocks[2].forward(&pts[stage], &pts[stage], &x, &pyramid.neighbours[stage])
    }
}
