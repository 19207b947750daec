//! 2D convolution blocks of the image backbone and the image feature pyramid: vision3d's
//! `ConvBlock` (conv - GroupNorm - LeakyReLU(0.2), each optional) and 2D3D-MATR's `BasicBlock`.

use tch::nn::Path;
use tch::Tensor;

use super::init::fan_in_uniform;
use super::leaky_relu_owned;
use super::norm::GroupNorm;
use crate::error::Result;

/// Geometry of a square convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Kernel side.
    pub kernel: i64,
    /// Stride.
    pub stride: i64,
    /// Zero padding on each side.
    pub padding: i64,
    /// Dilation.
    pub dilation: i64,
}

impl ConvSpec {
    /// A `k x k` convolution, stride 1, no padding.
    pub fn k(kernel: i64) -> Self {
        Self {
            kernel,
            stride: 1,
            padding: 0,
            dilation: 1,
        }
    }

    /// 3x3 with padding 1, as the reference writes it (`padding=1` whatever the dilation).
    pub fn k3(stride: i64, dilation: i64) -> Self {
        Self {
            kernel: 3,
            stride,
            padding: 1,
            dilation,
        }
    }
}

/// `nn.Conv2d(in, out, k)` with bias (`weight (out, in, k, k)`, `bias (out)`).
#[derive(Debug)]
pub struct Conv2d {
    weight: Tensor,
    bias: Tensor,
    spec: ConvSpec,
}

impl Conv2d {
    /// PyTorch's default initialisation (fan-in = in * k * k).
    pub fn new(p: &Path, in_dim: i64, out_dim: i64, spec: ConvSpec) -> Self {
        let fan_in = in_dim * spec.kernel * spec.kernel;
        let dims = [out_dim, in_dim, spec.kernel, spec.kernel];
        Self {
            weight: fan_in_uniform(p, "weight", &dims, fan_in),
            bias: fan_in_uniform(p, "bias", &[out_dim], fan_in),
            spec,
        }
    }

    /// `weight (out, in, k, k)`, `bias (out)` and the geometry.
    pub fn parts(&self) -> (&Tensor, &Tensor, ConvSpec) {
        (&self.weight, &self.bias, self.spec)
    }

    /// `(B, in, H, W)` -> `(B, out, H', W')`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let s = self.spec;
        x.conv2d(
            &self.weight,
            Some(&self.bias),
            [s.stride, s.stride],
            [s.padding, s.padding],
            [s.dilation, s.dilation],
            1,
        )
    }
}

/// vision3d `ConvBlock` with `Conv2d`: `conv`, then `norm` (GroupNorm) and LeakyReLU(0.2) when
/// asked. The conv keeps its bias even before GroupNorm, as in the reference.
#[derive(Debug)]
pub struct ConvBlock {
    conv: Conv2d,
    norm: Option<GroupNorm>,
    act: bool,
}

impl ConvBlock {
    /// Weights under `p.conv.*` and `p.norm.*`.
    pub fn new(
        p: &Path,
        in_dim: i64,
        out_dim: i64,
        spec: ConvSpec,
        norm: bool,
        act: bool,
    ) -> Result<Self> {
        let norm = if norm {
            Some(GroupNorm::new(&(p / "norm"), out_dim)?)
        } else {
            None
        };
        Ok(Self {
            conv: Conv2d::new(&(p / "conv"), in_dim, out_dim, spec),
            norm,
            act,
        })
    }

    /// The convolution when the block is a bare one (no norm, no activation): what may be
    /// evaluated pixel by pixel.
    pub fn bare_conv(&self) -> Option<&Conv2d> {
        (self.norm.is_none() && !self.act).then_some(&self.conv)
    }

    /// `(B, in, H, W)` -> `(B, out, H', W')`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.finish(self.conv.forward(x))
    }

    /// [`ConvBlock::forward`] of an input the caller gives up: it is freed after the
    /// convolution (in inference, when nothing else holds it), before the norm runs.
    pub fn forward_owned(&self, x: Tensor) -> Tensor {
        let y = self.conv.forward(&x);
        drop(x);
        self.finish(y)
    }

    /// Norm and activation of the convolution's output.
    fn finish(&self, mut y: Tensor) -> Tensor {
        if let Some(norm) = &self.norm {
            y = norm.forward_owned(y);
        }
        if self.act {
            y = leaky_relu_owned(y);
        }
        y
    }
}

/// `a + b` for an `a` the caller gives up: into `a` when nothing records a graph (inference),
/// so that no third map of its size is allocated.
pub fn add_owned(a: Tensor, b: &Tensor) -> Tensor {
    if a.requires_grad() || b.requires_grad() || a.size() != b.size() {
        return a + b;
    }
    let mut a = a;
    let _ = a.g_add_(b);
    a
}

/// 2D3D-MATR's `BasicBlock`: `conv1` 3x3 (stride) - GN - LReLU, `conv2` 3x3 - GN; the shortcut is
/// the identity at stride 1 and `identity` = 3x3 (stride) - GN otherwise; output
/// LReLU(shortcut + residual). As in the reference, only the stride decides the projection (every
/// stride-1 block of the network keeps its width).
#[derive(Debug)]
pub struct BasicBlock {
    conv1: ConvBlock,
    conv2: ConvBlock,
    identity: Option<ConvBlock>,
}

impl BasicBlock {
    /// Weights under `p.conv1`, `p.conv2`, `p.identity`.
    pub fn new(p: &Path, in_dim: i64, out_dim: i64, stride: i64, dilation: i64) -> Result<Self> {
        if stride == 1 && in_dim != out_dim {
            return Err(crate::error::config_err(
                &p.path("conv1"),
                format!("{in_dim} -> {out_dim}"),
                "a stride-1 BasicBlock has an identity shortcut and must keep its width",
            ));
        }
        let identity = if stride == 1 {
            None
        } else {
            Some(ConvBlock::new(
                &(p / "identity"),
                in_dim,
                out_dim,
                ConvSpec::k3(stride, dilation),
                true,
                false,
            )?)
        };
        Ok(Self {
            conv1: ConvBlock::new(
                &(p / "conv1"),
                in_dim,
                out_dim,
                ConvSpec::k3(stride, dilation),
                true,
                true,
            )?,
            conv2: ConvBlock::new(
                &(p / "conv2"),
                out_dim,
                out_dim,
                ConvSpec::k3(1, dilation),
                true,
                false,
            )?,
            identity,
        })
    }

    /// `(B, in, H, W)` -> `(B, out, H / stride, W / stride)`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let residual = self.conv2.forward_owned(self.conv1.forward(x));
        let shortcut = match &self.identity {
            Some(identity) => identity.forward(x),
            None => x.shallow_clone(),
        };
        leaky_relu_owned(add_owned(residual, &shortcut))
    }
}
