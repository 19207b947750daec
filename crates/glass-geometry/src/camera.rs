//! Pinhole camera model and depth maps.
//!
//! Pixel convention at every public boundary: `u` = column, `v` = row, both in pixels, with the
//! centre of the top-left pixel at (0, 0). A depth map is stored row-major, index `v * width + u`.
//! Camera frame: x right, y down, z forward (OpenCV / 7-Scenes).

use std::path::Path;

use crate::error::{GeometryError, Result};

/// Pinhole intrinsics in pixels (no distortion).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// A pixel position: `u` = column, `v` = row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pixel {
    pub u: f64,
    pub v: f64,
}

impl Intrinsics {
    /// The 7-Scenes / Kinect v1 default depth-camera intrinsics (585, 585, 320, 240).
    pub const KINECT_V1: Intrinsics = Intrinsics {
        fx: 585.0,
        fy: 585.0,
        cx: 320.0,
        cy: 240.0,
    };

    /// Builds intrinsics, rejecting zero, negative or non-finite focal lengths and centres.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self> {
        for (name, value) in [("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)] {
            if !value.is_finite() {
                return Err(GeometryError::InvalidIntrinsics {
                    reason: format!("{name} = {value} is not finite"),
                });
            }
        }
        if fx <= 0.0 || fy <= 0.0 {
            return Err(GeometryError::InvalidIntrinsics {
                reason: format!("focal lengths must be positive, got fx = {fx}, fy = {fy}"),
            });
        }
        Ok(Self { fx, fy, cx, cy })
    }

    /// Parses intrinsics text: either a 3x3 matrix (9 numbers, as 7-Scenes'
    /// camera-intrinsics.txt) or the four numbers `fx fy cx cy`. Any whitespace separates numbers.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let numbers = parse_numbers(text)?;
        let intrinsics = match numbers.len() {
            4 => Self::new(numbers[0], numbers[1], numbers[2], numbers[3]),
            9 => {
                let k = &numbers;
                let zero_ok = k[1] == 0.0 && k[3] == 0.0 && k[6] == 0.0 && k[7] == 0.0;
                if !zero_ok || (k[8] - 1.0).abs() > 1e-9 {
                    return Err(format!(
                        "not a pinhole intrinsics matrix [[fx 0 cx] [0 fy cy] [0 0 1]]: {k:?}"
                    ));
                }
                Self::new(k[0], k[4], k[2], k[5])
            }
            n => {
                return Err(format!(
                    "expected 9 numbers (3x3 matrix) or 4 numbers (fx fy cx cy), found {n}"
                ))
            }
        };
        intrinsics.map_err(|e| e.to_string())
    }

    /// Reads an intrinsics file (see [`Intrinsics::parse`]); errors name the file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| GeometryError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text).map_err(|reason| GeometryError::ParseFile {
            path: path.to_owned(),
            reason,
        })
    }

    /// The 3x3 matrix K, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Projects a camera-frame point. Points with z <= `min_depth_m` give `None`.
    #[inline]
    pub fn project(&self, point_camera: [f64; 3], min_depth_m: f64) -> Option<Pixel> {
        let [x, y, z] = point_camera;
        // NaN depth must fail too, hence no `z <= min_depth_m` alone.
        if z.is_nan() || z <= min_depth_m {
            return None;
        }
        Some(Pixel {
            u: self.fx * x / z + self.cx,
            v: self.fy * y / z + self.cy,
        })
    }

    /// Back-projects pixel (u, v) at depth `depth_m` (along the optical axis) to the camera frame.
    #[inline]
    pub fn back_project(&self, pixel: Pixel, depth_m: f64) -> [f64; 3] {
        [
            (pixel.u - self.cx) * depth_m / self.fx,
            (pixel.v - self.cy) * depth_m / self.fy,
            depth_m,
        ]
    }
}

/// Parses whitespace-separated numbers (tabs, CRLF, exponents, trailing separators allowed).
pub(crate) fn parse_numbers(text: &str) -> std::result::Result<Vec<f64>, String> {
    text.split_whitespace()
        .map(|token| {
            token
                .parse::<f64>()
                .map_err(|_| format!("'{token}' is not a number"))
        })
        .collect()
}

/// How raw 16-bit depth is decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthDecoding {
    /// Raw units per metre (1000 for millimetres).
    pub units_per_m: f64,
    /// Depths beyond this range are invalid (2D3D-MATR uses 6 m).
    pub max_depth_m: f64,
}

impl Default for DepthDecoding {
    fn default() -> Self {
        Self {
            units_per_m: 1000.0,
            max_depth_m: 6.0,
        }
    }
}

/// A metric depth map, row-major `[height][width]`; invalid pixels hold 0.0 (never NaN).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    /// Depth along the optical axis in metres, `v * width + u`; 0.0 = invalid.
    pub depth_m: Vec<f32>,
}

impl DepthMap {
    /// Wraps metric depth; non-finite and negative values become invalid (0.0).
    pub fn from_metres(width: usize, height: usize, mut depth_m: Vec<f32>) -> Result<Self> {
        check_len(width, height, depth_m.len(), "depth map")?;
        for d in &mut depth_m {
            if !(d.is_finite() && *d > 0.0) {
                *d = 0.0;
            }
        }
        Ok(Self {
            width,
            height,
            depth_m,
        })
    }

    /// Decodes raw 16-bit depth (7-Scenes / Kinect: u16 millimetres). 0 and 65535 are invalid,
    /// as is anything beyond `decoding.max_depth_m`.
    pub fn from_u16(
        width: usize,
        height: usize,
        raw: &[u16],
        decoding: DepthDecoding,
    ) -> Result<Self> {
        check_len(width, height, raw.len(), "raw depth")?;
        let depth_m = raw
            .iter()
            .map(|&r| {
                if r == 0 || r == u16::MAX {
                    return 0.0;
                }
                let d = r as f64 / decoding.units_per_m;
                if d > decoding.max_depth_m {
                    0.0
                } else {
                    d as f32
                }
            })
            .collect();
        Ok(Self {
            width,
            height,
            depth_m,
        })
    }

    /// Depth at (u, v) in metres, `None` when invalid or outside the image.
    #[inline]
    pub fn get(&self, u: usize, v: usize) -> Option<f32> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let d = self.depth_m[v * self.width + u];
        (d > 0.0).then_some(d)
    }

    /// Number of valid pixels.
    pub fn valid_count(&self) -> usize {
        self.depth_m.iter().filter(|&&d| d > 0.0).count()
    }

    /// Back-projects every `stride`-th valid pixel into the camera frame.
    /// Returns (points in the camera frame, the flat pixel index `v * width + u` of each).
    pub fn back_project(
        &self,
        intrinsics: &Intrinsics,
        stride: usize,
    ) -> (Vec<[f32; 3]>, Vec<u32>) {
        let stride = stride.max(1);
        let mut points = Vec::new();
        let mut pixels = Vec::new();
        for v in (0..self.height).step_by(stride) {
            for u in (0..self.width).step_by(stride) {
                let d = self.depth_m[v * self.width + u];
                if d > 0.0 {
                    let p = intrinsics.back_project(
                        Pixel {
                            u: u as f64,
                            v: v as f64,
                        },
                        d as f64,
                    );
                    points.push([p[0] as f32, p[1] as f32, p[2] as f32]);
                    pixels.push((v * self.width + u) as u32);
                }
            }
        }
        (points, pixels)
    }
}

fn check_len(width: usize, height: usize, len: usize, what: &str) -> Result<()> {
    if width == 0 || height == 0 || width * height != len {
        return Err(GeometryError::SizeMismatch {
            what: what.to_owned(),
            expected_width: width,
            expected_height: height,
            width: len,
            height: 1,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_seven_scenes_matrix_with_tabs_and_crlf() {
        let k = Intrinsics::parse("5.85e+02\t0\t320\r\n0\t585\t240\t\r\n0 0 1\r\n").unwrap();
        assert_eq!(k, Intrinsics::KINECT_V1);
    }

    #[test]
    fn parses_four_numbers() {
        let k = Intrinsics::parse("500 510 319.5 239.5").unwrap();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (500.0, 510.0, 319.5, 239.5));
    }

    #[test]
    fn rejects_malformed_intrinsics() {
        assert!(Intrinsics::parse("").unwrap_err().contains("found 0"));
        assert!(Intrinsics::parse("1 2 3").unwrap_err().contains("found 3"));
        assert!(Intrinsics::parse("585 0 320 0 585 x 0 0 1")
            .unwrap_err()
            .contains("'x'"));
        assert!(Intrinsics::parse("0 585 320 240")
            .unwrap_err()
            .contains("positive"));
        assert!(Intrinsics::parse("585 1 320 0 585 240 0 0 1")
            .unwrap_err()
            .contains("pinhole"));
        assert!(Intrinsics::parse("nan 585 320 240")
            .unwrap_err()
            .contains("not finite"));
    }

    #[test]
    fn read_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("camera-intrinsics.txt");
        std::fs::write(&path, "1 2").unwrap();
        let msg = Intrinsics::read(&path).unwrap_err().to_string();
        assert!(
            msg.contains("camera-intrinsics.txt") && msg.contains("found 2"),
            "{msg}"
        );
        let msg = Intrinsics::read(dir.path().join("missing.txt"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("missing.txt") && msg.contains("cannot read"),
            "{msg}"
        );
    }

    #[test]
    fn project_inverts_back_project() {
        let k = Intrinsics::KINECT_V1;
        let p = k.back_project(Pixel { u: 100.5, v: 37.25 }, 2.5);
        let q = k.project(p, 1e-6).unwrap();
        assert!((q.u - 100.5).abs() < 1e-9 && (q.v - 37.25).abs() < 1e-9);
        assert!(k.project([0.0, 0.0, -1.0], 1e-6).is_none());
        assert!(k.project([0.0, 0.0, 0.0], 1e-6).is_none());
    }

    #[test]
    fn depth_decoding_marks_invalid() {
        let raw = [0u16, 1000, 65535, 7000, 2500, 6000];
        let d = DepthMap::from_u16(3, 2, &raw, DepthDecoding::default()).unwrap();
        assert_eq!(d.depth_m, vec![0.0, 1.0, 0.0, 0.0, 2.5, 6.0]);
        assert_eq!(d.valid_count(), 3);
        assert_eq!(d.get(1, 0), Some(1.0));
        assert_eq!(d.get(0, 1), None);
        assert!(DepthMap::from_u16(4, 2, &raw, DepthDecoding::default()).is_err());
        let m = DepthMap::from_metres(2, 1, vec![f32::NAN, -1.0]).unwrap();
        assert_eq!(m.depth_m, vec![0.0, 0.0]);
    }
}
