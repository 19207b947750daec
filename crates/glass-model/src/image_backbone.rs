//! The image backbone: 2D3D-MATR's ResNet-FPN (`image_backbone.py: ImageBackbone`) with
//! GroupNorm and LeakyReLU(0.2). For an `H x W` image and base width `c` (128):
//!
//! | module | output |
//! |---|---|
//! | `encoder1` 7x7 s2 conv - GN - LReLU | `c x H/2 x W/2` (s1) |
//! | `encoder2` 2 x BasicBlock(c) | `c x H/2 x W/2` (s2) |
//! | `encoder3` BasicBlock(c -> 2c, s2), BasicBlock(2c) | `2c x H/4 x W/4` (s3) |
//! | `encoder4` BasicBlock(2c -> 4c, s2), BasicBlock(4c) | `4c x H/8 x W/8` (s4) |
//! | `decoder4_1` 1x1 | `4c x H/8 x W/8`: the coarse map |
//! | `decoder3_1`(s3) + up(coarse) -> `decoder3_2` 3x3-GN-LReLU, 3x3 | `2c x H/4 x W/4` |
//! | `decoder2_1`(s2) + up(.) -> `decoder2_2` | `c x H/2 x W/2` |
//! | `decoder1_1`(s1) + . -> up to H x W -> `decoder1_2` -> `out_proj` 1x1 | `out x H x W`: fine |
//!
//! All upsampling is bilinear with `align_corners = true`.

use tch::nn::Path;
use tch::{Device, Kind, Tensor};

use crate::config::{ImageBackboneConfig, ImageInput};
use crate::error::{input_err, Result};
use crate::layers::conv::{add_owned, BasicBlock, Conv2d, ConvBlock, ConvSpec};

/// The backbone's outputs, finest last as the reference's reversed list reads backwards.
#[derive(Debug)]
pub struct ImageFeatures {
    /// `(1, 4c, H/8, W/8)`: `latent_s4`, the input of the image tokens.
    pub coarse: Tensor,
    /// `(1, 2c, H/4, W/4)`: `latent_s3`.
    pub latent_s3: Tensor,
    /// `(1, c, H/2, W/2)`: `latent_s2`.
    pub latent_s2: Tensor,
    /// The fine features (before L2 normalisation): the `(1, out, H, W)` map, or at inference
    /// the means to compute them at the pixels fine matching reads.
    pub fine: FineMap,
    /// `(1, 3, H/8, W/8)` unit normals predicted from `coarse` by GLASS's Image Normal
    /// Prediction Head (set by the model when LGE is on).
    pub normals: Option<Tensor>,
}

/// The ResNet-FPN image backbone.
#[derive(Debug)]
pub struct ImageBackbone {
    encoder1: ConvBlock,
    encoder2: [BasicBlock; 2],
    encoder3: [BasicBlock; 2],
    encoder4: [BasicBlock; 2],
    decoder4_1: ConvBlock,
    decoder3_1: ConvBlock,
    decoder3_2: [ConvBlock; 2],
    decoder2_1: ConvBlock,
    decoder2_2: [ConvBlock; 2],
    decoder1_1: ConvBlock,
    decoder1_2: [ConvBlock; 2],
    out_proj: ConvBlock,
    in_channels: i64,
}

/// A 1x1 conv without norm or activation.
fn conv1x1(p: &Path, in_dim: i64, out_dim: i64) -> Result<ConvBlock> {
    ConvBlock::new(p, in_dim, out_dim, ConvSpec::k(1), false, false)
}

/// The decoders' `[3x3 - GN - LReLU (in -> in), 3x3 (in -> out)]`.
fn refine(p: &Path, in_dim: i64, out_dim: i64) -> Result<[ConvBlock; 2]> {
    Ok([
        ConvBlock::new(&(p / 0), in_dim, in_dim, ConvSpec::k3(1, 1), true, true)?,
        ConvBlock::new(&(p / 1), in_dim, out_dim, ConvSpec::k3(1, 1), false, false)?,
    ])
}

/// Two BasicBlocks `[in -> out (stride), out -> out]`.
fn stage(
    p: &Path,
    in_dim: i64,
    out_dim: i64,
    stride: i64,
    dilation: i64,
) -> Result<[BasicBlock; 2]> {
    Ok([
        BasicBlock::new(&(p / 0), in_dim, out_dim, stride, dilation)?,
        BasicBlock::new(&(p / 1), out_dim, out_dim, 1, dilation)?,
    ])
}

fn seq2<T>(blocks: &[T; 2], x: &Tensor, f: impl Fn(&T, &Tensor) -> Tensor) -> Tensor {
    f(&blocks[1], &f(&blocks[0], x))
}

/// Bilinear resize with `align_corners = true` to `(h, w)`.
pub fn resize_bilinear(x: &Tensor, h: i64, w: i64) -> Tensor {
    x.upsample_bilinear2d([h, w], true, None, None)
}

impl ImageBackbone {
    /// Weights under `p` (`img_backbone` in the model).
    pub fn new(p: &Path, config: &ImageBackboneConfig) -> Result<Self> {
        let c = config.init_dim;
        let d = config.dilation;
        let in_channels = config.input.channels();
        let spec7 = ConvSpec {
            kernel: 7,
            stride: 2,
            padding: 3,
            dilation: 1,
        };
        Ok(Self {
            encoder1: ConvBlock::new(&(p / "encoder1"), in_channels, c, spec7, true, true)?,
            encoder2: stage(&(p / "encoder2"), c, c, 1, d)?,
            encoder3: stage(&(p / "encoder3"), c, 2 * c, 2, d)?,
            encoder4: stage(&(p / "encoder4"), 2 * c, 4 * c, 2, d)?,
            decoder4_1: conv1x1(&(p / "decoder4_1"), 4 * c, 4 * c)?,
            decoder3_1: conv1x1(&(p / "decoder3_1"), 2 * c, 4 * c)?,
            decoder3_2: refine(&(p / "decoder3_2"), 4 * c, 2 * c)?,
            decoder2_1: conv1x1(&(p / "decoder2_1"), c, 2 * c)?,
            decoder2_2: refine(&(p / "decoder2_2"), 2 * c, c)?,
            decoder1_1: conv1x1(&(p / "decoder1_1"), c, c)?,
            decoder1_2: refine(&(p / "decoder1_2"), c, c)?,
            out_proj: conv1x1(&(p / "out_proj"), c, config.output_dim)?,
            in_channels,
        })
    }

    /// `image (1, C_in, H, W)` -> the four maps. Errors on a wrong channel count or batch.
    pub fn forward(&self, image: &Tensor) -> Result<ImageFeatures> {
        self.forward_with(image, false)
    }

    /// [`ImageBackbone::forward`]; with `deferred_fine` the full-resolution map stops at the
    /// input of `decoder1_2`'s last conv (whose GroupNorm statistics need every pixel) and
    /// [`FineMap::Deferred`] computes that conv and `out_proj` only at the pixels asked for.
    pub fn forward_with(&self, image: &Tensor, deferred_fine: bool) -> Result<ImageFeatures> {
        let size = image.size();
        if size.len() != 4 || size[0] != 1 || size[1] != self.in_channels {
            return Err(input_err(format!(
                "image tensor must be (1, {}, H, W), found {size:?}",
                self.in_channels
            )));
        }
        let basic = |b: &BasicBlock, x: &Tensor| b.forward(x);
        let conv = |b: &ConvBlock, x: &Tensor| b.forward(x);

        // Encoder. Each map is dropped once the decoder has read it (in inference nothing else
        // holds it), and the decoder's sums go into their first term there: the peak memory
        // is then the full-resolution maps, not the whole pyramid besides them. From `s1` on
        // the maps are channels-last (NHWC strides, the same logical NCHW shape), which
        // oneDNN convolves without reordering each layer's input and output (15-30 % faster
        // per 3x3 conv here); a conv of a channels-last input stays channels-last, and the
        // outputs are made NCHW-contiguous again.
        let s1 = channels_last(&self.encoder1.forward(image)); // (1, c, H/2, W/2)
        let s2 = seq2(&self.encoder2, &s1, basic); // (1, c, H/2, W/2)
        let s3 = seq2(&self.encoder3, &s2, basic); // (1, 2c, H/4, W/4)
        let s4 = seq2(&self.encoder4, &s3, basic); // (1, 4c, H/8, W/8)

        // Decoder.
        let latent_s4 = self.decoder4_1.forward(&s4);
        drop(s4);
        let (h3, w3) = (s3.size()[2], s3.size()[3]);
        let up = resize_bilinear(&latent_s4, h3, w3);
        let sum = add_owned(self.decoder3_1.forward(&s3), &up);
        drop((s3, up));
        let latent_s3 = seq2(&self.decoder3_2, &sum, conv);
        drop(sum);
        let (h2, w2) = (s2.size()[2], s2.size()[3]);
        let up = resize_bilinear(&latent_s3, h2, w2);
        let sum = add_owned(self.decoder2_1.forward(&s2), &up);
        drop((s2, up));
        let latent_s2 = seq2(&self.decoder2_2, &sum, conv);
        drop(sum);
        let latent_s1 = add_owned(self.decoder1_1.forward(&s1), &latent_s2);
        drop(s1);
        let up = resize_bilinear(&latent_s1, size[2], size[3]);
        drop(latent_s1);
        let head_input = self.decoder1_2[0].forward_owned(up);
        let fine = if deferred_fine {
            FineMap::Deferred(self.fine_head(head_input)?)
        } else {
            FineMap::Full(
                self.out_proj
                    .forward(&self.decoder1_2[1].forward(&head_input))
                    .contiguous(),
            )
        };
        Ok(ImageFeatures {
            coarse: latent_s4.contiguous(),
            latent_s3: latent_s3.contiguous(),
            latent_s2: latent_s2.contiguous(),
            fine,
            normals: None,
        })
    }
}

impl ImageBackbone {
    fn fine_head(&self, input: Tensor) -> Result<FineHead> {
        fn bare<'a>(b: &'a ConvBlock, name: &str) -> Result<(&'a Tensor, &'a Tensor, ConvSpec)> {
            b.bare_conv()
                .map(Conv2d::parts)
                .ok_or_else(|| input_err(format!("{name} is not a bare convolution")))
        }
        let (conv_w, conv_b, spec) = bare(&self.decoder1_2[1], "decoder1_2.1")?;
        let (proj_w, proj_b, _) = bare(&self.out_proj, "out_proj")?;
        if spec != ConvSpec::k3(1, 1) {
            return Err(input_err(format!(
                "decoder1_2.1 is {spec:?}, not a 3x3 conv"
            )));
        }
        let (c_out, c_in) = (conv_w.size()[0], conv_w.size()[1]);
        let out = proj_w.size()[0];
        let size = input.size();
        Ok(FineHead {
            // (H, W, c) contiguous: a view of a channels-last map, a copy of an NCHW one.
            pixels: input.squeeze_dim(0).permute([1, 2, 0]).contiguous(),
            height: size[2],
            width: size[3],
            conv_w: conv_w.reshape([c_out, c_in * 9]),
            conv_b: conv_b.view([c_out, 1]),
            proj_w: proj_w.reshape([out, c_out]),
            proj_b: proj_b.view([out, 1]),
        })
    }
}

/// The fine features of [`ImageFeatures`].
#[derive(Debug)]
pub enum FineMap {
    /// `(1, out, H, W)`: every pixel (training, [`ImageBackbone::forward`]).
    Full(Tensor),
    /// Computed at the pixels asked for (inference).
    Deferred(FineHead),
}

impl FineMap {
    /// The full map; an error for a deferred one.
    pub fn full(&self) -> Result<&Tensor> {
        match self {
            Self::Full(map) => Ok(map),
            Self::Deferred(_) => Err(input_err(
                "the fine image features were computed on demand (inference), not as a map",
            )),
        }
    }
}

/// The image backbone's last two layers (`decoder1_2.1`, 3x3 with zero padding, then
/// `out_proj`, 1x1), both linear, evaluated at chosen pixels of their `(c, H, W)` input: a
/// fraction of the full-resolution work when fine matching reads a few patches.
#[derive(Debug)]
pub struct FineHead {
    /// `(H, W, c)`: `decoder1_2.0`'s output, a row of channels per pixel.
    pixels: Tensor,
    height: i64,
    width: i64,
    /// `(c', c * 9)`, columns ordered `(c_in, ky, kx)` like the conv weight.
    conv_w: Tensor,
    /// `(c', 1)`.
    conv_b: Tensor,
    /// `(out, c')`.
    proj_w: Tensor,
    /// `(out, 1)`.
    proj_b: Tensor,
}

impl FineHead {
    /// The same head sharing its tensors.
    pub fn shallow_clone(&self) -> Self {
        Self {
            pixels: self.pixels.shallow_clone(),
            height: self.height,
            width: self.width,
            conv_w: self.conv_w.shallow_clone(),
            conv_b: self.conv_b.shallow_clone(),
            proj_w: self.proj_w.shallow_clone(),
            proj_b: self.proj_b.shallow_clone(),
        }
    }

    /// `pixels (N)` int64 row-major indices `y * W + x` -> `(N, out)`: the values of the full
    /// map at those pixels (up to the summation order of the product).
    pub fn rows(&self, pixels: &Tensor) -> Tensor {
        let (h, w) = (self.height, self.width);
        let c = self.pixels.size()[2];
        let flat = self.pixels.view([h * w, c]);
        let (y, x) = (pixels.divide_scalar_mode(w, "floor"), pixels.remainder(w));
        let mut taps = Vec::with_capacity(9);
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (yy, xx) = (&y + dy, &x + dx);
                let inside = yy
                    .ge(0)
                    .logical_and(&yy.lt(h))
                    .logical_and(&xx.ge(0))
                    .logical_and(&xx.lt(w));
                let at = yy.clamp(0, h - 1) * w + xx.clamp(0, w - 1);
                // Zero padding: taps outside the image read a clamped pixel, then count 0.
                taps.push(flat.index_select(0, &at) * inside.to_kind(Kind::Float).unsqueeze(1));
                // (N, c)
            }
        }
        let n = pixels.size()[0];
        let columns = Tensor::stack(&taps, 2).view([n, c * 9]); // (N, c, 9): (c_in, ky, kx)
        let hidden = columns.matmul(&self.conv_w.transpose(0, 1)) + self.conv_b.view([1, -1]); // (N, c')
        hidden.matmul(&self.proj_w.transpose(0, 1)) + self.proj_b.view([1, -1]) // (N, out)
    }

    /// `H * W`, the pixels of the map.
    pub fn num_pixels(&self) -> i64 {
        self.height * self.width
    }

    /// `(H * W, out)`: every pixel, as one convolution (cheaper than [`FineHead::rows`] once
    /// most pixels are asked for).
    pub fn all_rows(&self) -> Tensor {
        let c = self.pixels.size()[2];
        let c_mid = self.conv_w.size()[0];
        let weight = self.conv_w.view([c_mid, c, 3, 3]);
        let bias = self.conv_b.view([c_mid]);
        let map = self.pixels.permute([2, 0, 1]).unsqueeze(0); // (1, c, H, W), channels-last
        let hidden = map.conv2d(&weight, Some(&bias), [1, 1], [1, 1], [1, 1], 1);
        // (1, c', H, W) channels-last: (H * W, c') rows as a view.
        let rows = hidden
            .squeeze_dim(0)
            .permute([1, 2, 0])
            .reshape([-1, c_mid]);
        rows.matmul(&self.proj_w.transpose(0, 1)) + self.proj_b.view([1, -1])
    }
}

/// `x (B, C, H, W)` with channels-last strides (a copy unless it has them).
fn channels_last(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 1]).contiguous().permute([0, 3, 1, 2])
}

/// ImageNet mean and std of the RGB input.
const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// skimage `rgb2gray` weights (ITU-R 709 luma), which 2D3D-MATR's `read_image(as_gray=True)` uses.
const GRAY_WEIGHTS: [f32; 3] = [0.2125, 0.7154, 0.0721];

/// The backbone input from an 8-bit RGB image (`rgb` row-major `(height, width, 3)`):
/// `(1, 1, H, W)` grey in [0, 1] minus its mean for [`ImageInput::Gray`], `(1, 3, H, W)` ImageNet-
/// normalised RGB for [`ImageInput::Rgb`].
pub fn image_tensor(
    rgb: &[u8],
    width: usize,
    height: usize,
    input: ImageInput,
    device: Device,
) -> Result<Tensor> {
    if rgb.len() != width * height * 3 || width == 0 || height == 0 {
        return Err(input_err(format!(
            "RGB buffer of {} bytes does not hold a {width}x{height}x3 image",
            rgb.len()
        )));
    }
    let hwc = Tensor::from_slice(rgb)
        .to_kind(Kind::Float)
        .view([height as i64, width as i64, 3])
        / 255.0;
    let chw = hwc.permute([2, 0, 1]); // (3, H, W)
    let out = match input {
        ImageInput::Gray => {
            let w = Tensor::from_slice(&GRAY_WEIGHTS).view([3, 1, 1]);
            let gray = (chw * w).sum_dim_intlist(0, true, None); // (1, H, W)
            &gray - gray.mean(Kind::Float)
        }
        ImageInput::Rgb => {
            let mean = Tensor::from_slice(&IMAGENET_MEAN).view([3, 1, 1]);
            let std = Tensor::from_slice(&IMAGENET_STD).view([3, 1, 1]);
            (chw - mean) / std
        }
    };
    Ok(out.unsqueeze(0).contiguous().to_device(device))
}
