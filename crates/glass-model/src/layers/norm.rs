//! GroupNorm with vision3d's automatic group rule, for image maps `(B, C, *)` and for packed
//! point features `(N, C)`, and LayerNorm.

use tch::nn::{Init, Path};
use tch::Tensor;

use crate::error::{config_err, Result};

/// vision3d `_find_optimal_num_groups`: the largest power of two <= 32 that divides `channels`
/// with at least 8 channels per group (128 -> 16, 256 -> 32, 64 -> 8, 16 -> 2). One group is
/// refused, as in the reference (it asserts).
pub fn group_norm_groups(channels: i64) -> std::result::Result<i64, String> {
    let mut groups = 32;
    while groups > 1 {
        if channels % groups == 0 && channels / groups >= 8 {
            return Ok(groups);
        }
        groups /= 2;
    }
    Err(format!(
        "GroupNorm cannot split {channels} channels into >= 2 groups of >= 8 channels"
    ))
}

/// `nn.GroupNorm(groups, C)` with eps 1e-5 and affine weight / bias (`weight`, `bias`).
#[derive(Debug)]
pub struct GroupNorm {
    weight: Tensor,
    bias: Tensor,
    groups: i64,
}

impl GroupNorm {
    /// Weight 1, bias 0; groups by [`group_norm_groups`]. Errors when the rule finds no split
    /// (a validated config never asks for such a width).
    pub fn new(p: &Path, channels: i64) -> Result<Self> {
        let groups = group_norm_groups(channels)
            .map_err(|reason| config_err(&p.path("weight"), channels, reason))?;
        Ok(Self {
            weight: p.var("weight", &[channels], Init::Const(1.0)),
            bias: p.var("bias", &[channels], Init::Const(0.0)),
            groups,
        })
    }

    /// `(B, C, *)` -> same.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        x.group_norm(
            self.groups,
            Some(&self.weight),
            Some(&self.bias),
            1e-5,
            true,
        )
    }

    /// [`GroupNorm::forward`] of a map the caller gives up, `(B, C, *)`: in place when nothing
    /// records its graph (inference) and the map is NCHW-contiguous, so that no second map of
    /// its size is allocated. Two passes for the statistics, as reductions over each group's
    /// contiguous run that vectorise (the mean, then the norm of the centred group), then the
    /// affine per channel: `(x - mean_g) * gamma_c / sqrt(var_g + eps) + beta_c`, equal to
    /// libtorch's kernel up to rounding. Channels-last maps go to libtorch's kernel: the same
    /// reductions over their strided groups round worse than the parity tests allow.
    pub fn forward_owned(&self, x: Tensor) -> Tensor {
        if x.requires_grad() || !x.is_contiguous() {
            return self.forward(&x);
        }
        let size = x.size();
        let (batch, channels) = (size[0], size[1]);
        let per_group = channels / self.groups;
        let mut grouped = x.view([batch, self.groups, -1]);
        let count = grouped.size()[2] as f64;
        let mean = grouped.mean_dim(-1, true, None); // (B, G, 1)
        let _ = grouped.g_sub_(&mean);
        let norm = grouped.norm_scalaropt_dim(2.0, [-1], true); // (B, G, 1)
        let rstd = (norm.square() / count + 1e-5).rsqrt();
        let scale = self.weight.view([1, self.groups, per_group]) * &rstd; // (B, G, C/G)
        let mut per_channel = x.view([batch, channels, -1]);
        let _ = per_channel.g_mul_(&scale.view([batch, channels, 1]));
        let _ = per_channel.g_add_(&self.bias.view([1, channels, 1]));
        x
    }

    /// vision3d `GroupNormPackMode`: `(N, C)` seen as one `(1, C, N)` sample -> `(N, C)`.
    pub fn forward_packed(&self, x: &Tensor) -> Tensor {
        let y = self.forward(&x.transpose(0, 1).unsqueeze(0));
        y.squeeze_dim(0).transpose(0, 1)
    }
}

/// `nn.LayerNorm(d)` (eps 1e-5, `weight`, `bias`).
#[derive(Debug)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    dim: i64,
}

impl LayerNorm {
    /// Weight 1, bias 0.
    pub fn new(p: &Path, dim: i64) -> Self {
        Self {
            weight: p.var("weight", &[dim], Init::Const(1.0)),
            bias: p.var("bias", &[dim], Init::Const(0.0)),
            dim,
        }
    }

    /// `(*, d)` -> same.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        x.layer_norm([self.dim], Some(&self.weight), Some(&self.bias), 1e-5, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_rule_matches_vision3d() {
        for (c, g) in [
            (16, 2),
            (32, 4),
            (64, 8),
            (128, 16),
            (256, 32),
            (512, 32),
            (1024, 32),
            (24, 2),
            (48, 4),
        ] {
            assert_eq!(group_norm_groups(c).unwrap(), g, "{c}");
        }
        assert!(group_norm_groups(8).is_err());
        assert!(group_norm_groups(15).is_err());
    }
}
