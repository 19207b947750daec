//! Small f32 vector and matrix types for the ray caster (f32 keeps the inner loop fast; depth
//! errors stay below a micrometre at room scale).

use std::ops::{Add, Mul, Neg, Sub};

use glass_geometry::Se3;

/// A 3-vector (metres for points, unitless for directions).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct V3 {
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl V3 {
    pub const ZERO: V3 = V3::new(0.0, 0.0, 0.0);
    pub const Z: V3 = V3::new(0.0, 0.0, 1.0);

    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        Self { x, y, z }
    }

    pub fn from_f64(p: [f64; 3]) -> Self {
        Self::new(p[0] as f32, p[1] as f32, p[2] as f32)
    }

    pub fn to_f64(self) -> [f64; 3] {
        [self.x as f64, self.y as f64, self.z as f64]
    }

    #[inline]
    pub fn dot(self, o: V3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    #[inline]
    pub fn cross(self, o: V3) -> V3 {
        V3::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }

    #[inline]
    pub fn norm(self) -> f32 {
        self.dot(self).sqrt()
    }

    /// The unit vector along `self` (zero stays zero).
    #[inline]
    pub fn normalized(self) -> V3 {
        let n = self.norm();
        if n > 0.0 {
            self * (1.0 / n)
        } else {
            self
        }
    }

    #[inline]
    pub fn get(self, axis: usize) -> f32 {
        match axis {
            0 => self.x,
            1 => self.y,
            _ => self.z,
        }
    }

    #[inline]
    pub fn min(self, o: V3) -> V3 {
        V3::new(self.x.min(o.x), self.y.min(o.y), self.z.min(o.z))
    }

    #[inline]
    pub fn max(self, o: V3) -> V3 {
        V3::new(self.x.max(o.x), self.y.max(o.y), self.z.max(o.z))
    }

    /// Component-wise product.
    #[inline]
    pub fn mul_elem(self, o: V3) -> V3 {
        V3::new(self.x * o.x, self.y * o.y, self.z * o.z)
    }
}

impl Add for V3 {
    type Output = V3;
    #[inline]
    fn add(self, o: V3) -> V3 {
        V3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        V3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Mul<f32> for V3 {
    type Output = V3;
    #[inline]
    fn mul(self, s: f32) -> V3 {
        V3::new(self.x * s, self.y * s, self.z * s)
    }
}

impl Neg for V3 {
    type Output = V3;
    #[inline]
    fn neg(self) -> V3 {
        V3::new(-self.x, -self.y, -self.z)
    }
}

/// A 3x3 matrix stored as rows (rotations: `local_to_world`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct M3 {
    pub rows: [V3; 3],
}

impl M3 {
    pub const IDENTITY: M3 = M3 {
        rows: [
            V3::new(1.0, 0.0, 0.0),
            V3::new(0.0, 1.0, 0.0),
            V3::new(0.0, 0.0, 1.0),
        ],
    };

    /// The rotation by `yaw_rad` about the world z axis (up).
    pub fn yaw(yaw_rad: f32) -> M3 {
        let (s, c) = yaw_rad.sin_cos();
        M3 {
            rows: [V3::new(c, -s, 0.0), V3::new(s, c, 0.0), V3::Z],
        }
    }

    /// The rotation by `angle_rad` about the x axis.
    pub fn roll_x(angle_rad: f32) -> M3 {
        let (s, c) = angle_rad.sin_cos();
        M3 {
            rows: [
                V3::new(1.0, 0.0, 0.0),
                V3::new(0.0, c, -s),
                V3::new(0.0, s, c),
            ],
        }
    }

    /// The matrix whose columns are `a`, `b`, `c`.
    pub fn from_columns(a: V3, b: V3, c: V3) -> M3 {
        M3 {
            rows: [
                V3::new(a.x, b.x, c.x),
                V3::new(a.y, b.y, c.y),
                V3::new(a.z, b.z, c.z),
            ],
        }
    }

    /// The rotation block of a rigid transform, in f32.
    pub fn from_se3(pose: &Se3) -> M3 {
        let r = pose.rotation.matrix();
        let row = |i: usize| V3::new(r[(i, 0)] as f32, r[(i, 1)] as f32, r[(i, 2)] as f32);
        M3 {
            rows: [row(0), row(1), row(2)],
        }
    }

    #[inline]
    pub fn column(&self, j: usize) -> V3 {
        V3::new(
            self.rows[0].get(j),
            self.rows[1].get(j),
            self.rows[2].get(j),
        )
    }

    #[inline]
    pub fn transpose(&self) -> M3 {
        M3::from_columns(self.rows[0], self.rows[1], self.rows[2])
    }

    /// `self * v`.
    #[inline]
    pub fn apply(&self, v: V3) -> V3 {
        V3::new(
            self.rows[0].dot(v),
            self.rows[1].dot(v),
            self.rows[2].dot(v),
        )
    }

    /// `self^T * v` (the inverse of a rotation, without forming it).
    #[inline]
    pub fn apply_transpose(&self, v: V3) -> V3 {
        self.rows[0] * v.x + self.rows[1] * v.y + self.rows[2] * v.z
    }

    /// `self * other`.
    pub fn mul(&self, other: &M3) -> M3 {
        let t = other.transpose();
        let row = |i: usize| {
            V3::new(
                self.rows[i].dot(t.rows[0]),
                self.rows[i].dot(t.rows[1]),
                self.rows[i].dot(t.rows[2]),
            )
        };
        M3 {
            rows: [row(0), row(1), row(2)],
        }
    }
}

/// floor(x) for |x| < 2^31, inlined (without SSE4.1, `f32::floor` is a libm call, which
/// dominated texture sampling).
#[inline]
pub fn floor_fast(x: f32) -> f32 {
    let i = x as i32 as f32;
    if i > x {
        i - 1.0
    } else {
        i
    }
}

/// log2(x) for positive normal x, within 0.09 (exponent plus a linear mantissa term): enough
/// to pick a mip level, without a libm call.
#[inline]
pub fn log2_approx(x: f32) -> f32 {
    let bits = x.to_bits();
    let exponent = ((bits >> 23) & 0xff) as i32 - 127;
    let mantissa = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    exponent as f32 + (mantissa - 1.0)
}

/// Index of texel (x, y) of an `n`-wide image stored in 4x4 blocks (row-major blocks, each
/// block row-major): the 2x2 neighbourhood a bilinear fetch reads is then one or two cache
/// lines instead of two rows a whole image width apart. `n` must be a multiple of 4 (smaller
/// images are row-major).
#[inline]
pub fn block_index(x: usize, y: usize, n: usize) -> usize {
    if n < 4 {
        return y * n + x;
    }
    ((y >> 2) * (n >> 2) + (x >> 2)) * 16 + ((y & 3) << 2) + (x & 3)
}

/// Linear interpolation `a + (b - a) t`.
#[inline]
pub fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

/// Hermite smoothstep of `t` clamped to [0, 1].
#[inline]
pub fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Points of the linear-to-sRGB table, indexed by sqrt(linear).
const SRGB_TABLE_SIZE: usize = 4096;

/// sRGB (gamma 2.2) of linear light clamped to [0, 1], from a table over sqrt(x), where the
/// curve x^(1/2.2) = sqrt(x)^(2/2.2) is nearly straight (error < 1e-4): a powf per channel
/// was a fifth of the frame time.
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    linear_to_srgb_in(srgb_table(), x)
}

/// The table of [`linear_to_srgb`] (fetch it once per row in hot loops: each fetch is an
/// atomic load).
pub fn srgb_table() -> &'static [f32] {
    static TABLE: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        (0..=SRGB_TABLE_SIZE + 1)
            .map(|i| (i as f32 / SRGB_TABLE_SIZE as f32).min(1.0).powf(2.0 / 2.2))
            .collect()
    })
}

/// [`linear_to_srgb`] with its table at hand.
#[inline]
pub fn linear_to_srgb_in(table: &[f32], x: f32) -> f32 {
    let s = x.clamp(0.0, 1.0).sqrt() * SRGB_TABLE_SIZE as f32;
    let i = s as usize;
    let f = s - i as f32;
    table[i] + (table[i + 1] - table[i]) * f
}
